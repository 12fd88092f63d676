"""An object pushed while the robot approaches it, in the simulated cell: closed-loop execution against the
paper's re-observation between skills (docs/realtime.md).

For every seeded trial and both skills (``grasp``: the cap is pushed; ``pick``: the peg is pushed), the cell
is brought into a random precondition state of the skill (as for the single-skill statistics of the
demo), the skill is planned to the final component of the instance and executed twice from the same state:
with ``replan=None`` (Alg. 2: the world is observed before the skill only) and with
``replan=ReplanOptions(hz)``. After ``PUSH_AT`` of the planned duration — the robot still approaching — the
object is moved by 3–5 cm in a random horizontal direction (a scripted push: its pose is set, its velocity
zeroed). Success is the skill's predicate (grasped and lifted, the arm touching nothing else and no joint at
its limit during the skill). The perception noise is the cell's default
(``PerceptionNoise()``: 1 cm, 3° per observation, 3 mm, 1° per placement) with ``--noise`` as the
per-observation position RMS, or none with ``--noise 0``.

Run: ``python bench/disturbance.py REPORT [--trials 20] [--hz 10] [--noise 0.01] [--video DIR]`` with a
report of ``skillseq demo`` (skills and trial_inputs.json). Prints a markdown table; never asserts.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

import mujoco
import numpy as np

from skillseq import ReplanOptions, Skill, Task, execute
from skillseq.sim.demonstrator import ScriptedDemonstrator
from skillseq.sim.environment import SimEnvironment
from skillseq.sim.perception import PerceptionNoise
from skillseq.sim.predicates import skill_succeeded

PUSH_AT = 0.35          # fraction of the planned skill after which the object is pushed
PUSH_RANGE = (0.03, 0.05)
SETTLE = 0.3
CASES = (("grasp", "cap", ("top", "side", "flat_left", "flat_right")), ("pick", "peg", ("peg",)))


class Pusher:
    """A physics-step hook that moves ``name`` by ``offset`` once the cell's clock reaches ``at``."""

    def __init__(self, cell, name: str, offset: np.ndarray, at: float, then=None):
        self.cell, self.name, self.offset, self.at, self.then = cell, name, offset, at, then
        self.done = False
        self.height = self.lowest = None      # the object's height right after the push, and its lowest since

    def __call__(self, cell) -> None:
        if not self.done and cell.time >= self.at:
            address, dof = cell.object_qpos[self.name], cell.object_dof[self.name]
            cell.data.qpos[address:address + 3] += self.offset
            cell.data.qvel[dof:dof + 6] = 0.0
            mujoco.mj_forward(cell.model, cell.data)
            self.done = True
            self.height = self.lowest = float(cell.object_pose(self.name)[2])
        elif self.done:
            self.lowest = min(self.lowest, float(cell.object_pose(self.name)[2]))
        if self.then is not None:
            self.then(cell)


def trial(skill: Skill, name: str, obj: str, instance: str, final: int, seed: int, replan: ReplanOptions | None,
          noise: float, video: Path | None = None, push: bool = True) -> dict:
    rng = np.random.default_rng(seed)
    demonstrator = ScriptedDemonstrator()
    ready = demonstrator.prepare(name, instance, np.random.default_rng(seed))
    if not ready:
        return {"success": False, "reason": ready.reason, "latencies": []}
    start_objects = {o: demonstrator.cell.object_pose(o) for o in ("cap", "peg")}
    perception = PerceptionNoise(position=noise) if noise > 0 else PerceptionNoise.none()
    env = SimEnvironment.wrap(demonstrator.cell, demonstrator.controller, seed=seed, noise=perception)
    state = env.observe()
    means, _ = skill.global_gaussians(state)
    goal = means[final]
    task = Task.compose([skill])
    horizon = task.plan(state, goal).horizon
    angle, size = rng.uniform(0, 2 * np.pi), rng.uniform(*PUSH_RANGE)
    offset = size * np.array([np.cos(angle), np.sin(angle), 0.0]) * push
    recorder = None
    if video is not None:
        from skillseq.sim.render import VideoRecorder

        recorder = VideoRecorder(env.cell, fps=12, width=320, height=240, shadows=False)
    env.hook = Pusher(env.cell, obj, offset, env.cell.time + PUSH_AT * horizon * skill.dt,
                      then=None if recorder is None else recorder.callback)
    started_at = env.cell.time
    pusher = env.hook
    try:
        result = execute(task, env, goal=goal, replan=replan)
    except Exception as exc:                      # a planner or controller error counts as a failure
        return {"success": False, "reason": f"{type(exc).__name__}: {exc}{fell(pusher, obj)}", "latencies": [],
                "push": size}
    env.track(np.repeat(env.cell.robot_state()[None], 2, axis=0), settle=SETTLE)
    verdict = skill_succeeded(env.cell, name, instance, start_objects, started_at)
    if recorder is not None:
        recorder.hold(0.5)
        recorder.save(video)
    cycles = result.steps[0].cycles
    return {"success": bool(verdict), "reason": verdict.reason + ("" if verdict else fell(pusher, obj)), "push": size,
            "latencies": [c.latency for c in cycles], "followed": sum(bool(c.moved) for c in cycles)}


def fell(pusher: Pusher, obj: str) -> str:
    """A note for a failure's reason when the pushed object dropped more than 2 cm after the push: pushed off
    the platform's edge (a cap standing 3 cm from it for the side grasp), or knocked over."""
    if pusher.height is None or pusher.lowest > pusher.height - 0.02:
        return ""
    return f" (the {obj} fell {100 * (pusher.height - pusher.lowest):.1f} cm after the push)"


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("report", type=Path)
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--hz", type=float, default=10.0)
    parser.add_argument("--noise", type=float, default=0.01, help="perception position noise (m); 0: exact")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--video", type=Path, default=None, help="folder for one disturbed run each way")
    parser.add_argument("--no-push", action="store_true", help="the same trials without the push (a baseline)")
    args = parser.parse_args()
    inputs = json.loads((args.report / "trial_inputs.json").read_text())
    rows = []
    for name, obj, instances in CASES:
        skill = Skill.load(args.report / "skills" / f"{name}.skill")
        finals = {label: int(k) for k, label in inputs["labels"][name].items()}
        outcomes = {"between skills (Alg. 2)": [], f"closed loop {args.hz:g} Hz": []}
        for n in range(args.trials):
            seed = 10_000 * (args.seed + 1) + n
            instance = instances[n % len(instances)]
            for (mode, results), replan in zip(outcomes.items(), (None, ReplanOptions(hz=args.hz))):
                video = None
                if args.video is not None and n == 0:
                    args.video.mkdir(parents=True, exist_ok=True)
                    video = args.video / f"{name}_{'closed' if replan else 'between'}.mp4"
                results.append(trial(skill, name, obj, instance, finals[instance], seed, replan, args.noise, video,
                                     push=not args.no_push))
        for mode, results in outcomes.items():
            latencies = [1e3 * t for r in results for t in r["latencies"]]
            failures = sorted({r["reason"] for r in results if not r["success"]})
            rows.append((f"{name} ({obj} pushed)", mode, sum(r["success"] for r in results), len(results),
                         statistics.median(latencies) if latencies else float("nan"), percentile(latencies, 95),
                         len(latencies), "; ".join(failures)[:160]))
    what = "no push" if args.no_push else f"push of 3–5 cm after {PUSH_AT:.0%} of the planned skill"
    print(f"{what}, perception noise {args.noise:g} m, "
          f"seeds {10_000 * (args.seed + 1)}..{10_000 * (args.seed + 1) + args.trials - 1}\n")
    print("| skill | execution | success | replanning latency median [ms] | 95th pct [ms] | cycles | failures |")
    print("|---|---|---|---|---|---|---|")
    for skill_name, mode, wins, total, median, p95, count, failures in rows:
        latency = f"{median:.1f} | {p95:.1f}" if count else "– | –"
        print(f"| {skill_name} | {mode} | {wins}/{total} | {latency} | {count} | {failures} |")


if __name__ == "__main__":
    main()
