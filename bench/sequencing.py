"""Composition (Alg. 1) and task planning (eq. (3)) at the paper's model sizes, in the layout of Table III.

Prints a markdown table; never asserts. Each skill has the size of the paper's Table I (components K,
branches B, frames TP) as B disjoint left-right chains of K/B components (grasp: four 7-chains, so
E = 24 and 4 initial / 4 final components, as docs/theory.md §11 reads Table III), with random but coherent
factors and random condition models Γ on the frame sets of docs/theory.md §7. Mean lengths are chosen so that
the horizons T = Σ T̄ come out near Table III's T column (grasp 105, attach 134, re_orient 177,
translate 116, drop 109 steps; pick and insert 108 each).

Columns: K, edges E, initial K_i and final K_f components of the composed model, horizon T, the median
time of ``Task.compose`` (the whole sequence, Alg. 1 applied recursively), of ``Task.plan`` (global
Gaussians of all K components, eq. (1), plus the modified Viterbi, eq. (3)) and of the Viterbi alone;
then the paper's figures (Table III: K, E, K_i|K_f, T, t(Θ̂)|t(s*), on their 2020 hardware and C++/Python
pipeline). The paper's K_f of the long rows and its a_pk·a_is K do not follow from Table I (docs/theory.md §11).

Run: ``.venv/bin/python bench/sequencing.py``
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from timing import median_seconds

import skillseq as ss
from skillseq.geometry import frames as frame_ops
from skillseq.geometry import manifold, quaternion
from skillseq.models.conditions import ConditionModels, Gaussian, condition_frames, effect_entities, effect_frames
from skillseq.models.tphsmm import TPHSMM, Provenance
from skillseq.planning import hsmm_viterbi
from skillseq.planning.plan import observation_log_emission

N_RUNS = 7


@dataclass(frozen=True)
class SkillSize:
    """One row of Table I, plus the mean length used here."""

    name: str
    n_components: int
    branches: int
    frames: tuple[str, ...]
    mean_length: int


TABLE_I = {size.name: size for size in [
    SkillSize("grasp", 28, 4, ("cap",), 105),
    SkillSize("re_orient", 12, 2, ("cap", "r", "g"), 177),
    SkillSize("translate", 8, 1, ("cap", "r", "g"), 116),
    SkillSize("attach", 6, 1, ("cap", "g"), 134),
    SkillSize("drop", 18, 3, ("cap", "r", "g"), 109),
    SkillSize("pick", 5, 1, ("peg", "r"), 108),
    SkillSize("insert", 4, 1, ("peg", "r"), 108),
]}

#: (sequence, Table III's K, E, K_i, K_f, T, t(Θ̂) [s], t(s*) [s])
TABLE_III = [
    (("pick", "insert"), 11, 10, 1, 1, 216, 11, 0.1),
    (("grasp", "drop"), 100, 92, 4, 12, 214, 21, 1),
    (("grasp", "translate", "grasp", "drop"), 460, 440, 4, 76, 435, 57, 19),
    (("grasp", "attach"), 52, 48, 4, 4, 239, 10, 0.4),
    (("grasp", "re_orient", "grasp", "attach"), 492, 487, 4, 80, 521, 76, 17),
]

WORLD = {"cap": np.array([0.5, 0.0, 0.02, 1.0, 0.0, 0.0, 0.0]), "peg": np.array([0.4, 0.3, 0.05, 1.0, 0.0, 0.0, 0.0])}
START = np.array([0.35, 0.0, 0.45, 0.0, 1.0, 0.0, 0.0, 0.08])


def _random_state(rng: np.random.Generator, spread: float) -> np.ndarray:
    """A robot state near the workspace: position ± ``spread`` m around (0.45, 0.1, 0.2), random tilt."""
    position = np.array([0.45, 0.1, 0.2]) + rng.uniform(-spread, spread, 3)
    orientation = quaternion.normalize(manifold.quat_exp(0.5 * (np.array([np.pi, 0, 0]) + rng.normal(0, 0.3, 3))))
    return np.r_[position, orientation, rng.uniform(0.0, 0.08)]


def _gaussian(rng: np.random.Generator, mean: np.ndarray, std: float) -> Gaussian:
    d = len(mean) - 1
    a = rng.normal(size=(d, d))
    return Gaussian(mean, std**2 * (a @ a.T / d + 0.2 * np.eye(d)))


def paper_sized_skill(size: SkillSize, seed: int) -> ss.Skill:
    """A skill with Table I's size: chains, coherent factors at :data:`WORLD`, random condition models."""
    rng = np.random.default_rng(seed)
    k, length = size.n_components, size.n_components // size.branches
    trans, exit_, init = np.zeros((k, k)), np.zeros(k), np.zeros(k)
    for b in range(size.branches):
        first = b * length
        init[first] = 1.0 / size.branches
        trans[np.arange(first, first + length - 1), np.arange(first + 1, first + length)] = 1.0
        exit_[first + length - 1] = 1.0
    poses = np.stack([frame_ops.IDENTITY_POSE if p == "g" else START[:7] if p == "r" else WORLD[p] for p in size.frames])
    states = np.stack([_random_state(rng, 0.2) for _ in range(k)])
    # diagonal factor covariances (2 cm, 0.05 S³-rad, 1 cm): the copies' factors disagree after the random
    # frame changes, and correlated covariances would only slow the Gaussian product, not change the timing
    # of composition or of the Viterbi
    variances = np.r_[np.full(3, 0.02**2), np.full(3, 0.05**2), 0.01**2] * rng.uniform(0.5, 2.0, (k * len(size.frames), 1))
    covariances = np.stack([np.diag(v) for v in variances])
    model = TPHSMM(frames=size.frames, factor_frames=np.tile(np.arange(len(size.frames)), (k, 1)),
                   factor_means=frame_ops.to_local(poses[None], states[:, None]),
                   factor_covariances=covariances.reshape(k, len(size.frames), 7, 7),
                   init=init, trans=trans, exit=exit_, duration_mean=np.full(k, size.mean_length / length),
                   duration_std=np.full(k, 2.5), mean_length=size.mean_length,
                   provenance=tuple(Provenance(0, size.name, i) for i in range(k)))

    def entry(entity: str) -> Gaussian:
        mean = _random_state(rng, 0.1) if entity == "r" else np.r_[rng.uniform(-0.1, 0.1, 3), frame_ops.IDENTITY_POSE[3:]]
        return _gaussian(rng, mean, 0.03)

    conditions = ConditionModels(
        precondition={int(i): {p: entry("r") for p in condition_frames(size.frames)} for i in model.initial_components},
        final={int(f): {p: entry("r") for p in condition_frames(size.frames)} for f in model.final_components},
        effect={int(f): {o: {p: entry(o) for p in effect_frames(size.frames)} for o in effect_entities(size.frames)}
                for f in model.final_components})
    return ss.Skill(name=size.name, model=model, conditions=conditions)


def main() -> None:
    """One markdown row per Table III sequence: our sizes and timings next to the paper's."""
    skills = {name: paper_sized_skill(size, seed) for seed, (name, size) in enumerate(TABLE_I.items())}
    state = ss.State(START, WORLD)
    header = ["a*", "K", "E", "K_i", "K_f", "T", "compose [s]", "plan [s]", "Viterbi [s]",
              "paper K", "paper E", "paper K_i / K_f", "paper T", "paper t(Θ̂) / t(s*) [s]"]
    print(f"median of {N_RUNS} runs (after one warm-up)\n")
    print("| " + " | ".join(header) + " |")
    print("|" + "|".join("---" for _ in header) + "|")
    for names, k, e, k_i, k_f, t, t_compose, t_plan in TABLE_III:
        sequence = [skills[name] for name in names]
        task = ss.Task.compose(sequence)
        model = task.model
        means, covariances = model.global_gaussians(state.frame_poses(model.frames))
        horizon = model.mean_length
        log_emission = observation_log_emission(means, covariances, START, None, horizon)
        log_init, log_trans, log_exit = model.log_parameters()
        log_duration = model.duration_log_pmf(horizon)
        compose = median_seconds(lambda: ss.Task.compose(sequence), N_RUNS)
        plan = median_seconds(lambda: task.plan(state), N_RUNS)
        viterbi = median_seconds(lambda: hsmm_viterbi(log_emission, log_init, log_trans, log_exit, log_duration), N_RUNS)
        row = ["·".join(names), model.n_components, model.n_edges, len(model.initial_components),
               len(model.final_components), horizon, f"{compose:.3f}", f"{plan:.3f}", f"{viterbi:.3f}",
               k, e, f"{k_i} / {k_f}", t, f"{t_compose} / {t_plan}"]
        print("| " + " | ".join(str(value) for value in row) + " |")


if __name__ == "__main__":
    main()
