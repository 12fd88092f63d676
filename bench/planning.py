"""Timing of the planning step at the paper's model sizes (Table II single skills, Table III composed):
the modified Viterbi (s*) and the Riemannian LQT (u*), side by side as in Table II.

Prints a markdown table; never asserts. Every timed quantity is one function ``time_<thing>(case) -> ms``
listed in ``COLUMNS``.

LQT problems are shaped like a decoded s* of the row's size: K component means along a smooth 0.3 m
path that turns the gripper by 1.5 rad, one component after the other with random durations (the last
held twice as long), covariances with position std 1 cm, orientation std 0.05 S³-rad, gripper std 2 mm
and random correlations, tracked with the library defaults.

The models are synthetic but have the paper's structure: left-right chains and branches (one chain per
branch), emissions only at the first and last step, Gaussian durations with μ_D = T / (components along
one branch) and σ_D ≈ 2–3 steps, truncated as in docs/theory.md §6.6. The composed model copies each next
skill once per final component of the sequence so far, like Alg. 1 (docs/theory.md §11), which reproduces
Table III's last row (K = 492, 4 initial and 80 final components, ≈ 487 edges).

Run: ``.venv/bin/python bench/planning.py``
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from skillseq.models.durations import duration_log_pmf
from timing import median_seconds

from skillseq.geometry import manifold, quaternion
from skillseq.planning import hsmm_viterbi, lqt

N_RUNS = 25


@dataclass(frozen=True)
class Structure:
    """Graph of an HSMM: component count, (source, destination) edges, initial and final components."""

    n_components: int
    edges: tuple[tuple[int, int], ...]
    initial: tuple[int, ...]
    final: tuple[int, ...]
    path_length: int  # number of components along one initial-to-final path


@dataclass(frozen=True)
class Case:
    """One timed planning problem: inputs of hsmm_viterbi plus a label."""

    name: str
    structure: Structure
    log_emission: np.ndarray
    log_init: np.ndarray
    log_trans: np.ndarray
    log_exit: np.ndarray
    log_duration: np.ndarray


def chains(n_chains: int, length: int) -> Structure:
    """``n_chains`` disjoint left-right chains (one per branch, each with its own initial component)."""
    edges = tuple((c * length + k, c * length + k + 1) for c in range(n_chains) for k in range(length - 1))
    return Structure(n_chains * length, edges, tuple(c * length for c in range(n_chains)),
                     tuple(c * length + length - 1 for c in range(n_chains)), length)


def fork(prefix: int, n_branches: int, branch_length: int) -> Structure:
    """A shared chain of ``prefix`` components that splits into ``n_branches`` chains (Fig. 3 style)."""
    edges = [(k, k + 1) for k in range(prefix - 1)]
    final = []
    for b in range(n_branches):
        first = prefix + b * branch_length
        edges.append((prefix - 1, first))
        edges += [(first + k, first + k + 1) for k in range(branch_length - 1)]
        final.append(first + branch_length - 1)
    return Structure(prefix + n_branches * branch_length, tuple(edges), (0,), tuple(final), prefix + branch_length)


def cascade(first: Structure, second: Structure) -> Structure:
    """Structure of Alg. 1: one copy of ``second`` per final component of ``first``, entered from it."""
    edges = list(first.edges)
    final = []
    offset = first.n_components
    for f in first.final:
        edges += [(offset + s, offset + d) for s, d in second.edges]
        edges += [(f, offset + i) for i in second.initial]
        final += [offset + k for k in second.final]
        offset += second.n_components
    return Structure(offset, tuple(edges), first.initial, tuple(final), first.path_length + second.path_length)


def make_case(name: str, structure: Structure, n_steps: int, duration_std: float, rng: np.random.Generator) -> Case:
    """Random transition weights on the structure's edges, exits at its final components, durations
    μ_D = T / path length, emissions (log-densities) only at the first and last step."""
    n = structure.n_components
    trans = np.zeros((n, n))
    for s, d in structure.edges:
        trans[s, d] = rng.uniform(0.2, 1.0)
    exit_ = np.zeros(n)
    exit_[list(structure.final)] = 1.0
    row_total = trans.sum(axis=1) + exit_                    # rows of [a | ε] are stochastic
    trans /= row_total[:, None]
    exit_ /= row_total
    init = np.zeros(n)
    init[list(structure.initial)] = 1.0 / len(structure.initial)
    mean = n_steps / structure.path_length
    log_duration = duration_log_pmf(rng.uniform(0.8, 1.2, n) * mean, np.full(n, duration_std), n_steps)
    log_emission = np.zeros((n_steps, n))
    log_emission[0] = -0.5 * rng.chisquare(7, n) - 6.43    # like log N of a 7-D tangent vector
    log_emission[-1] = -0.5 * rng.chisquare(7, n) - 6.43
    with np.errstate(divide="ignore"):
        return Case(name, structure, log_emission, np.log(init), np.log(trans), np.log(exit_), log_duration)


def cases() -> list[Case]:
    """The paper's sizes: Table II single skills and Table III's largest composed model."""
    rng = np.random.default_rng(2020)
    grasp = chains(4, 7)                 # 28 components, 4 branches (4 initial, 4 final)
    rotate = chains(1, 12)               # 12 components, one branch
    drop = fork(3, 3, 5)                 # 18 components, 3 final
    attach = fork(4, 5, 3)               # 19 components, 5 final
    composed = cascade(cascade(cascade(grasp, rotate), grasp), attach)   # 492 components, 80 final
    return [
        make_case("grasp-like, 4 chains", grasp, 105, 2.5, rng),
        make_case("rotate-like, 1 chain", rotate, 175, 2.5, rng),
        make_case("drop-like, 3-way fork", drop, 132, 2.5, rng),
        make_case("composed gr·ro·gr·at", composed, 521, 2.5, rng),
    ]


def median_ms(function: Callable[[], object], n_runs: int = N_RUNS) -> float:
    """Median wall time of ``function()`` in ms (see :func:`timing.median_seconds`)."""
    return 1e3 * median_seconds(function, n_runs)


def time_viterbi(case: Case) -> float:
    """Median time of hsmm_viterbi (docs/theory.md §9) on the case, in ms."""
    return median_ms(lambda: hsmm_viterbi(case.log_emission, case.log_init, case.log_trans, case.log_exit,
                                          case.log_duration))


def component_sequence(n_components: int, n_steps: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Means ``(T, 8)``, covariances ``(T, 7, 7)`` of a synthetic decoded sequence, and a start ``(8,)``."""
    rng = np.random.default_rng(seed)
    start = np.concatenate([[0.45, 0.0, 0.35],
                            quaternion.normalize(np.array([0.0, 1.0, 0.0, 0.0]) + 0.1 * rng.normal(size=4)), [0.04]])
    direction = rng.normal(size=3)
    direction *= 0.3 / np.linalg.norm(direction)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    bend = 0.05 * rng.normal(size=3)
    s = (np.arange(n_components) + 1) / n_components
    progress = 10 * s**3 - 15 * s**4 + 6 * s**5
    means = np.empty((n_components, 8))
    means[:, :3] = (start[:3] + progress[:, None] * direction + np.sin(np.pi * progress)[:, None] * bend
                    + 0.002 * rng.normal(size=(n_components, 3)))
    means[:, 3:7] = quaternion.multiply(start[3:7], manifold.quat_exp(0.5 * 1.5 * progress[:, None] * axis))
    means[:, 7] = 0.04 * (1.0 - progress)
    std = np.array([0.01] * 3 + [0.05] * 3 + [0.002])
    covariances = np.empty((n_components, 7, 7))
    for k in range(n_components):
        mixing = 0.3 * rng.normal(size=(7, 7)) + np.eye(7)
        raw = mixing @ mixing.T
        scale = np.sqrt(np.diag(raw))
        covariances[k] = raw / np.outer(scale, scale) * np.outer(std, std)
    durations = rng.uniform(0.7, 1.3, n_components)
    durations[-1] *= 2.0
    ends = np.round(np.cumsum(durations) / durations.sum() * n_steps).astype(int)
    sequence = np.minimum(np.searchsorted(ends, np.arange(n_steps), side="right"), n_components - 1)
    return means[sequence], covariances[sequence], start


def time_lqt(case: Case) -> float:
    """Median time of lqt.track (docs/theory.md §12.1) on a sequence of the case's size, in ms."""
    means, covariances, start = component_sequence(case.structure.n_components, case.log_emission.shape[0], seed=0)
    return median_ms(lambda: lqt.track(means, covariances, start), n_runs=max(N_RUNS // 5, 3))


#: (column header, timing function).
COLUMNS: list[tuple[str, Callable[[Case], float]]] = [
    ("s* hsmm_viterbi [ms]", time_viterbi),
    ("u* lqt.track [ms]", time_lqt),
]


def main() -> None:
    """Print one markdown row per case: sizes, then the median time of every column."""
    header = ["model", "K", "edges", "K_i", "K_f", "T", "D_max"] + [title for title, _ in COLUMNS]
    print(f"median of {N_RUNS} runs\n")
    print("| " + " | ".join(header) + " |")
    print("|" + "|".join("---" for _ in header) + "|")
    for case in cases():
        s = case.structure
        sizes = [case.name, s.n_components, len(s.edges), len(s.initial), len(s.final), case.log_emission.shape[0],
                 case.log_duration.shape[1]]
        timings = [f"{timer(case):.2f}" for _, timer in COLUMNS]
        print("| " + " | ".join(str(v) for v in sizes + timings) + " |")


if __name__ == "__main__":
    main()
