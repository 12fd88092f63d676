"""Physics + controller step rate of the simulated cell, as a multiple of real time (one core).

    .venv/bin/python bench/sim.py

Prints a markdown table: wall time per physics step (1 ms of simulated time, impedance controller
included) and the real-time factor, in free space (tracking a moving reference) and during a scripted
top grasp of the cap (contacts between pads, cap and platform). The project's floor is 2× real time.
Never asserts; timings depend on the machine and its load.
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from skillseq.sim import scene  # noqa: E402
from skillseq.sim.cell import Cell  # noqa: E402
from skillseq.sim.controller import ImpedanceController, track  # noqa: E402
from skillseq.sim.demonstrator import ScriptedDemonstrator  # noqa: E402


def free_space(seconds: float = 4.0) -> tuple[float, float]:
    """Track a circle of radius 10 cm at 0.25 Hz; returns (simulated s, wall s)."""
    cell = Cell()
    cell.reset(scene.sample_initial_state(np.random.default_rng(0), cap_state="standing"))
    controller = ImpedanceController(cell)
    start = cell.robot_state()
    t = np.arange(0.0, seconds, 0.02)
    reference = np.repeat(start[None], len(t), axis=0)
    reference[:, 0] += 0.1 * (np.cos(2 * np.pi * 0.25 * t) - 1.0)
    reference[:, 1] += 0.1 * np.sin(2 * np.pi * 0.25 * t)
    wall = time.perf_counter()
    track(cell, controller, reference)
    return len(t) * 0.02, time.perf_counter() - wall


def scripted_grasp(seed: int = 0) -> tuple[float, float]:
    """A scripted top grasp from a random start (contacts); returns (simulated s, wall s)."""
    demonstrator = ScriptedDemonstrator()
    rng = np.random.default_rng(seed)
    demonstrator.prepare("grasp", "top", rng)
    sim0 = demonstrator.cell.time
    wall = time.perf_counter()
    demonstrator.run_skill("grasp", "top", rng)
    return demonstrator.cell.time - sim0, time.perf_counter() - wall


def main() -> None:
    timestep = scene.build_model().opt.timestep
    rows = []
    for name, fn in (("free-space tracking", free_space), ("scripted top grasp (contacts)", scripted_grasp)):
        fn()  # warm up
        sim, wall = fn()
        steps = sim / timestep
        rows.append((name, 1e6 * wall / steps, sim / wall))
    print(f"physics step {timestep * 1e3:.0f} ms, controller every step, references at 50 Hz\n")
    print("| scenario | µs per step (physics + controller) | × real time |")
    print("|---|---:|---:|")
    for name, us, factor in rows:
        print(f"| {name} | {us:.0f} | {factor:.1f} |")


if __name__ == "__main__":
    main()
