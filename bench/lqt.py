"""Timing of the Riemannian LQT (math.md §12.1, :func:`skillseq.planning.lqt.track`) at Table II's sizes.

Prints a markdown table; never asserts. For each single skill of the paper's Table II the horizon T and
the model size K are the paper's; the component sequence is synthetic but shaped like a decoded s*:
K component means along a smooth 0.3 m path (minimum-jerk progress, a slight bend, 2 mm scatter) that
turns the gripper by 1.5 rad, one component after the other with random durations (the last one held
twice as long), covariances with position std 1 cm, orientation std 0.05 S³-rad, gripper std 2 mm and
random correlations. Timing is the median (and minimum) wall-clock time over N_RUNS calls of ``track``
with the library defaults, for several random problems per size; the number of Riccati passes and
whether the iteration converged are reported too.

Run: ``.venv/bin/python bench/lqt.py``
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from skillseq.geometry import manifold, quaternion
from skillseq.planning import lqt

N_RUNS = 15
N_PROBLEMS = 3

#: (skill, K components, T steps) as in the paper's Table II.
SIZES = (("grasp", 28, 105), ("pick", 12, 175), ("insert", 18, 132))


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


def time_track(means: np.ndarray, covariances: np.ndarray, start: np.ndarray) -> tuple[list[float], lqt.LQTResult]:
    """Wall-clock times in ms of N_RUNS calls, and the result of the last one."""
    times = []
    result = lqt.track(means, covariances, start)  # warm-up
    for _ in range(N_RUNS):
        began = time.perf_counter()
        result = lqt.track(means, covariances, start)
        times.append(1e3 * (time.perf_counter() - began))
    return times, result


def main() -> None:
    print(f"Riemannian LQT (`skillseq.planning.lqt.track`, defaults r = {lqt.DEFAULT_CONTROL_WEIGHT:g}, "
          f"Δt = {lqt.DEFAULT_DT:g} s, tol = {lqt.DEFAULT_TOL:g}); {N_PROBLEMS} problems × {N_RUNS} runs per size\n")
    print("| skill | K | T | median [ms] | min [ms] | passes | converged | per pass [ms] |")
    print("|---|---|---|---|---|---|---|---|")
    for name, n_components, n_steps in SIZES:
        times: list[float] = []
        passes: list[int] = []
        per_pass: list[float] = []
        converged = 0
        for seed in range(N_PROBLEMS):
            problem_times, result = time_track(*component_sequence(n_components, n_steps, seed))
            times += problem_times
            passes.append(result.n_passes)
            per_pass.append(statistics.median(problem_times) / result.n_passes)
            converged += result.converged
        pass_range = f"{min(passes)}" if min(passes) == max(passes) else f"{min(passes)}–{max(passes)}"
        print(f"| {name} | {n_components} | {n_steps} | {statistics.median(times):.1f} | {min(times):.1f} | "
              f"{pass_range} | {converged}/{N_PROBLEMS} | {statistics.median(per_pass):.2f} |")


if __name__ == "__main__":
    main()
