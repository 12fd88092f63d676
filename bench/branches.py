"""Learning without hand-tuning on synthetic skills: instances found, and every branch accurate.

For 2, 3 and 4 instances (synthetic.INSTANCES: top, side, flat-left, flat-right), seeds 0..N−1: six
demonstrations per instance with the object turned by up to ±180° (frame {cap}, as the paper's grasp),
learned with
``Skill.learn(name, demos, frames)`` (B and K chosen). Then, for new object poses (yaw up to ±180°)
and new starts, every branch is reproduced as the paper does without a task goal: the plan ends in the
branch's final component and the LQT tracks it (goal = that component's predicted mean). The end of the
reproduction is compared with the instance's true final pose in the new frame.

Prints a markdown table; never asserts. Run: ``.venv/bin/python bench/branches.py [n_seeds]``
(``make bench`` runs 20 seeds, as docs/model-selection.md reports).
"""

from __future__ import annotations

import sys
import time
import warnings

import numpy as np

import skillseq as ss
from skillseq import synthetic
from skillseq.geometry import frames as frame_ops
from skillseq.geometry import manifold
from skillseq.models.model_selection import find_branches
from skillseq.skill import local_trajectories

FRAMES = ("cap",)
MORE_FRAMES = (("cap", "r"), ("cap", "r", "g"))
"""Frame sets on which only the number of instances is checked (find_branches alone)."""
DEMOS_PER_INSTANCE = 6
NEW_FRAMES = 10
POSITION_TOLERANCE, ORIENTATION_TOLERANCE = 0.01, 0.05


def final_of_instance(skill: ss.Skill, demos) -> dict[str, int]:
    """The final component most of an instance's demonstrations end in."""
    ends: dict[str, list[int]] = {}
    for demo, sequence in zip(demos, skill.training.sequences):
        ends.setdefault(demo.label, []).append(int(sequence[-1]))
    return {label: int(np.bincount(values).argmax()) for label, values in ends.items()}


def branch_errors(skill: ss.Skill, demos, instances, seed: int) -> np.ndarray:
    """``(NEW_FRAMES, B, 2)`` position [m] and orientation [rad] errors of every branch's reproduction end."""
    finals = final_of_instance(skill, demos)
    rng = np.random.default_rng(10_000 + seed)
    errors = np.full((NEW_FRAMES, len(instances), 2), np.inf)
    for trial in range(NEW_FRAMES):
        cap = synthetic.random_object_pose(rng, max_yaw=np.pi)
        state = ss.State(robot=synthetic.random_start_state(rng), objects={"cap": cap})
        means, _ = skill.global_gaussians(state)
        for b, instance in enumerate(instances):
            if instance.name not in finals:
                continue
            reproduction = skill.reproduce(state, goal=means[finals[instance.name]])
            truth = frame_ops.to_world(cap, instance.grasp)
            end = reproduction.states[-1, :7]
            errors[trial, b] = (np.linalg.norm(end[:3] - truth[:3]), manifold.orientation_angle(end, truth))
    return errors


def evaluate(n_instances: int, seed: int) -> dict:
    instances = synthetic.INSTANCES[:n_instances]
    demos = synthetic.approach_demonstrations(DEMOS_PER_INSTANCE * n_instances, instances, seed=seed, max_yaw=np.pi)
    start = time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        skill = ss.Skill.learn("grasp", demos, FRAMES, seed=seed)
    seconds = time.process_time() - start
    errors = branch_errors(skill, demos, instances, seed) if skill.info["branches"] == n_instances else None
    more = [find_branches([local_trajectories(d, frames) for d in demos], seed=seed).n_branches
            for frames in MORE_FRAMES]
    return {"B": skill.info["branches"], "K": skill.model.n_components, "seconds": seconds, "errors": errors,
            "B_more": more}


def main(n_seeds: int = 20) -> None:
    print("| instances | seeds | B right | K (median, range) | (frame, branch) pairs within 1 cm and 0.05 rad | "
          "worst branch | end error median / max [mm] | [rad] | learning CPU median [s] | "
          + " | ".join(f"B right, {{{', '.join(f)}}}" for f in MORE_FRAMES) + " |")
    print("|---|---|---|---|---|---|---|---|---|" + "---|" * len(MORE_FRAMES))
    for n_instances in (2, 3, 4):
        runs = [evaluate(n_instances, seed) for seed in range(n_seeds)]
        right = [r for r in runs if r["B"] == n_instances]
        ks = [r["K"] for r in runs]
        if right:
            errors = np.stack([r["errors"] for r in right])                          # (S, F, B, 2)
            within = (errors[..., 0] < POSITION_TOLERANCE) & (errors[..., 1] < ORIENTATION_TOLERANCE)
            per_branch = within.mean(axis=(0, 1))
            pairs = f"{within.mean():.1%}"
            worst = f"{per_branch.min():.1%}"
            position = f"{1e3 * np.median(errors[..., 0]):.1f} / {1e3 * errors[..., 0].max():.1f}"
            orientation = f"{np.median(errors[..., 1]):.3f} / {errors[..., 1].max():.3f}"
        else:
            pairs = worst = position = orientation = "–"
        print(f"| {n_instances} | {n_seeds} | {len(right)}/{n_seeds} | {int(np.median(ks))} ({min(ks)}–{max(ks)}) | "
              f"{pairs} | {worst} | {position} | {orientation} | {np.median([r['seconds'] for r in runs]):.2f} | "
              + " | ".join(f"{sum(r['B_more'][i] == n_instances for r in runs)}/{n_seeds}" for i in range(len(MORE_FRAMES)))
              + " |")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20)
