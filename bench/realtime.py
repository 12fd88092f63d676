"""Real-time planning (docs/realtime.md): every timed quantity beside a peer measured in the same run.

Rows (median wall and CPU time of N runs after a warm-up call, one BLAS thread; the ratios use CPU time,
which a shared machine inflates less):

* compose + plan of the largest e-bike task, grasp·re_orient·grasp·attach (K ≈ 492, T = 1063): a fresh
  ``Task.compose`` (so nothing is cached) and ``Task.plan``; peer: hmmlearn's C Viterbi (``_hmmc.viterbi``)
  on a dense (T, K) table with the composed model's π and a; target ratio ≤ 0.1.
* plan of a single skill (grasp, K = 28, T = 250), the cap at a different pose every call (the global
  Gaussians are recomputed); peer: hmmlearn at K = 28, T = 250; target ≤ 2 ms.
* the LQT for T = 105 and T = 1000 (the synthetic sequences of bench/planning.py); peer: the same solver
  with the plain numpy references of its two loops (``riccati.backward_reference``,
  ``rollout.rollout_reference``); targets ≤ 3 ms and ≤ 20 ms.
* a replanning cycle of the composed task 60 steps into its first skill (new first observation, same goal,
  the old reference as warm start: :func:`skillseq.execution.replan_cycle`), with the cap where it was and
  with the cap moved by 4 cm at every cycle; peer: hmmlearn at the same K and remaining T; target ≤ 20 ms.

The e-bike models come from a demo report: ``skillseq demo --quick --out DIR`` (about two minutes), then
``python bench/realtime.py DIR``. The states are sampled in the simulated cell (``skillseq[sim]``).
Prints a markdown table; never asserts.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np

from planning import component_sequence
from timing import median_wall_and_cpu

from skillseq import State, Task
from skillseq.execution import Reference, replan_cycle
from skillseq.planning import lqt
from skillseq.planning.lqt import riccati, rollout, tracker

N_RUNS = 15
TASK = "grasp-re_orient-grasp-attach"
HORIZON = 1063
REPLAN_AT = 60


def hmmlearn_viterbi(model, n_steps: int, rng: np.random.Generator):
    """hmmlearn's C Viterbi on the model's π and a (a dense table, as hmmlearn needs), random log-densities."""
    from hmmlearn import _hmmc

    table = rng.normal(-20.0, 5.0, (n_steps, model.n_components))
    init, trans = model.init.copy(), model.trans.copy()
    return lambda: _hmmc.viterbi(init, trans, table)


def cell_state(seed: int) -> State:
    """An observed state of a sampled cell: a standing cap, the robot above the work area."""
    from skillseq.sim.demonstrator import ScriptedDemonstrator, random_start_pose
    from skillseq.sim.environment import SimEnvironment
    from skillseq.sim.scene import sample_initial_state

    rng = np.random.default_rng(seed)
    env = SimEnvironment(seed=seed, initial=sample_initial_state(rng, cap_state="standing"))
    ScriptedDemonstrator(env.cell, env.controller).move_to(random_start_pose(rng, "grasp"))
    return env.observe()


def moved(state: State, offset: np.ndarray) -> State:
    objects = dict(state.objects)
    objects["cap"] = objects["cap"] + np.r_[offset, np.zeros(4)]
    return State(robot=state.robot, objects=objects)


def reference_lqt(*args, **kwargs):
    """lqt.track with the numpy references of the backward pass and the rollout."""
    fast_backward, fast_rollout = riccati.backward, tracker.rollout
    riccati.backward, tracker.rollout = riccati.backward_reference, rollout.rollout_reference
    try:
        return lqt.track(*args, **kwargs)
    finally:
        riccati.backward, tracker.rollout = fast_backward, fast_rollout


def main(report: Path) -> None:
    rng = np.random.default_rng(0)
    inputs = json.loads((report / "trial_inputs.json").read_text())
    task = Task.load(report / "tasks" / f"{TASK}.task")
    goal = np.asarray(inputs["goals"]["attach"]["top"])
    state = cell_state(3)
    rows = []

    def compose_and_plan():
        Task.compose(task.skills, task.options).plan(state, goal, HORIZON)
    rows.append((f"compose + plan {TASK.replace('-', '·')} (K={task.model.n_components}, T={HORIZON})",
                 median_wall_and_cpu(compose_and_plan, N_RUNS),
                 median_wall_and_cpu(hmmlearn_viterbi(task.model, HORIZON, rng), 5), "hmmlearn Viterbi", "≤ 0.1×"))

    grasp = task.skills[0]
    grasp_goal = np.asarray(inputs["goals"]["grasp"]["top"])
    offsets = iter(np.tile(rng.normal(scale=0.01, size=(8, 3)), (N_RUNS + 1, 1)))
    rows.append((f"plan one skill (grasp, K={grasp.model.n_components}, T=250)",
                 median_wall_and_cpu(lambda: grasp.plan(moved(state, next(offsets)), grasp_goal, 250), N_RUNS),
                 median_wall_and_cpu(hmmlearn_viterbi(grasp.model, 250, rng), N_RUNS), "hmmlearn Viterbi", "≤ 2 ms"))

    for n_steps, target in ((105, "≤ 3 ms"), (1000, "≤ 20 ms")):
        means, covariances, start = component_sequence(max(8, n_steps // 10), n_steps, seed=0)
        rows.append((f"LQT, T={n_steps}", median_wall_and_cpu(lambda: lqt.track(means, covariances, start), N_RUNS),
                     median_wall_and_cpu(lambda: reference_lqt(means, covariances, start), 3), "numpy reference loops",
                     target))

    plan = task.plan(state, goal, HORIZON)
    first = plan.segments[0]
    means, covariances = grasp.model.global_gaussians(state.frame_poses(grasp.frames))
    solution = lqt.track(means[first.original], covariances[first.original], state.robot, dt=task.dt)
    reference = Reference(states=solution.states, velocities=solution.velocities, dt=task.dt, skill="grasp",
                          position=0)
    component = int(first.original[REPLAN_AT])
    elapsed = 0                                # steps already spent in the current component
    while elapsed < REPLAN_AT and first.original[REPLAN_AT - 1 - elapsed] == component:
        elapsed += 1
    remaining = HORIZON - REPLAN_AT
    robot = reference.states[REPLAN_AT]

    def cycle(frames: State):
        return lambda: replan_cycle(task, frames, robot, goal, remaining, (component, elapsed), reference, REPLAN_AT)
    peer = median_wall_and_cpu(hmmlearn_viterbi(task.model, remaining, rng), 5)
    rows.append((f"replanning cycle at step {REPLAN_AT} (K={task.model.n_components}, T={remaining}), cap still",
                 median_wall_and_cpu(cycle(state), N_RUNS), peer, "hmmlearn Viterbi", "≤ 20 ms"))
    pushed = [moved(state, np.array([0.0, 0.04 * (i % 2), 0.0])) for i in range(2)]
    flip = iter(range(10 * N_RUNS))
    rows.append((f"replanning cycle at step {REPLAN_AT}, cap moved 4 cm every cycle",
                 median_wall_and_cpu(lambda: cycle(pushed[next(flip) % 2])(), N_RUNS), peer, "hmmlearn Viterbi",
                 "≤ 20 ms"))

    print(f"median of {N_RUNS} runs (peers: 5 or 3 for the slow ones), one BLAS thread, load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; wall / CPU time\n")
    print("| what | ours wall [ms] | ours CPU [ms] | peer | peer wall [ms] | peer CPU [ms] | ratio (CPU) | target |")
    print("|---|---|---|---|---|---|---|---|")
    for name, (ours, ours_cpu), (theirs, theirs_cpu), peer_name, target in rows:
        print(f"| {name} | {1e3 * ours:.2f} | {1e3 * ours_cpu:.2f} | {peer_name} | {1e3 * theirs:.1f} | "
              f"{1e3 * theirs_cpu:.1f} | {ours_cpu / theirs_cpu:.3f} | {target} |")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "report"))
