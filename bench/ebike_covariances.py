"""e-bike skills, kinematic leave-one-out: full against block-diagonal factor covariances (position-only).

For every skill of Table I (the experiment's demonstrations, read from the cache or recorded in the
simulator: :func:`skillseq.experiment.learning.demonstrations`), up to 6 folds spread over the
demonstrations learn from the others (the experiment's K, B and frames, seed 0) with
``LearningOptions(covariance_structure="full")`` (the default without velocities) and ``"blocks"``
(docs/theory.md §6.8), and reproduce the held-out demonstration from its first state to its last, over its
own length (``Skill.reproduce`` defaults: goal conditioning, the LQT's first nominal ``"auto"``).

Prints per skill and variant: DTW path error (cm, rad), time-aligned position error (cm), end error (mm),
peak linear speed (m/s). No simulator physics and no success rates: a proxy, not the cell's verdict.
Never asserts. Run: ``.venv/bin/python bench/ebike_covariances.py`` (about 2 min with cached
demonstrations).
"""

from __future__ import annotations

import warnings

import numpy as np

import skillseq as ss
from skillseq.experiment.learning import demonstrations
from skillseq.experiment.specs import SKILL_SPECS, default_cache_dir
from skillseq.geometry import manifold
from skillseq.models.learning import LearningOptions

from baxter_peer import dtw_pairs

FOLDS = 6
STRUCTURES = ("full", "blocks")


def figures(states: np.ndarray, demo: ss.Demonstration) -> tuple[float, float, float, float, float]:
    pairs = dtw_pairs(states[:, :3], demo.robot[:, :3])
    position = 100 * np.linalg.norm(states[pairs[:, 0], :3] - demo.robot[pairs[:, 1], :3], axis=1).mean()
    rotation = manifold.orientation_angle(states[pairs[:, 0], :7], demo.robot[pairs[:, 1], :7]).mean()
    aligned = 100 * np.linalg.norm(states[:, :3] - demo.robot[:, :3], axis=1).mean()
    end = 1e3 * np.linalg.norm(states[-1, :3] - demo.robot[-1, :3])
    peak = (np.linalg.norm(np.diff(states[:, :3], axis=0), axis=1) / demo.dt).max()
    return position, rotation, aligned, end, peak


def main() -> None:
    print("| skill | covariances | DTW position (cm) | DTW rotation (rad) | time-aligned (cm) | end (mm) | peak speed (m/s) |")
    print("|---|---|---|---|---|---|---|")
    for spec in SKILL_SPECS:
        demos, _ = demonstrations(spec, spec.demonstrations, 0, default_cache_dir())
        held_out = np.unique(np.linspace(0, len(demos) - 1, min(FOLDS, len(demos))).round().astype(int))
        for structure in STRUCTURES:
            rows = []
            for held in held_out:
                train = [d for i, d in enumerate(demos) if i != held]
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    skill = ss.Skill.learn(spec.name, train, list(spec.frames), spec.components, seed=0,
                                           branches=spec.branches,
                                           options=LearningOptions(covariance_structure=structure))
                    test = demos[held]
                    states = skill.reproduce(test.state_at(0), goal=test.robot[-1], horizon=test.n_samples).states
                rows.append(figures(states, test))
            mean = np.mean(rows, axis=0)
            print(f"| {spec.name} | {structure} | {mean[0]:.2f} | {mean[1]:.3f} | {mean[2]:.2f} | {mean[3]:.2f} "
                  f"| {mean[4]:.2f} |")


if __name__ == "__main__":
    main()
