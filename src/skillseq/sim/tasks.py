"""Task-1 and Task-2 of the paper, scripted end to end (the reference for the learned pipeline).

Task-1 (good cap → on the peg in the station): ``a1 = pick insert grasp attach`` for a standing cap,
``a1' = pick insert grasp re_orient grasp attach`` for a cap lying flat. Task-2 (defective cap → into
the container): ``a2 = grasp translate grasp drop`` for a standing cap, ``a2' = grasp drop`` for a
cap lying flat. The sequence names of :data:`skillseq.sim.skills.TASK_SEQUENCES` fix the instances
(``a1_flat_left`` is a1' for a cap lying flat-left, …); :func:`sequence_for` picks one from the
inspection, as the paper's task logic does.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from skillseq.errors import SimError
from skillseq.goal import Goal, ObjectGoal
from skillseq.sim import skills as sk
from skillseq.sim.controller import StepHook
from skillseq.sim.demonstrator import ScriptedDemonstrator, random_start_pose
from skillseq.sim.predicates import Verdict, task_succeeded
from skillseq.sim.scene import DEFAULT_LAYOUT, CapState, CellLayout, sample_initial_state


def task_for(defective: bool) -> str:
    """The task a cap calls for: Task-1 ('task1': onto the peg) for a good cap, Task-2 ('task2': into the
    container) for a defective one."""
    return "task2" if defective else "task1"


def sequence_for(cap_state: CapState, defective: bool) -> str:
    """Name of the skill sequence (key of ``TASK_SEQUENCES``) for an inspected cap: Task-1's a1 or Task-2's
    a2 (:func:`task_for`) for a standing cap, their ``_flat_left``/``_flat_right`` variants for a lying one."""
    state = CapState(cap_state)
    base = "a2" if task_for(defective) == "task2" else "a1"
    return base if state == CapState.STANDING else f"{base}_{state.value}"


def task_goal(task: str, layout: CellLayout = DEFAULT_LAYOUT) -> Goal:
    """The goal of Task-1 ('task1': the cap seated on the peg in the station) or Task-2 ('task2': the cap in
    the container) as a desired cap pose, whatever the cap's state (for :func:`skillseq.select_sequence`).

    Positions only (orientation free: the cap's yaw on the peg and its tilt in the container do not matter);
    tolerances (σ per axis): the success predicate's 6 mm on the peg, a third of the container's inner half
    width. Task-1's peg preparation (pick·insert) cannot be chosen from a goal: insert's frames {r, g} give
    it no effect model of the peg, so no model predicts the peg in the station (docs/selection.md)."""
    if task == "task1":
        sx, sy = layout.station_center
        seated = sk.peg_top_in_station(layout) + layout.cap_top - layout.cap_height / 2
        return Goal(objects={"cap": ObjectGoal(np.array([sx, sy, seated, 1.0, 0.0, 0.0, 0.0]), 0.006)})
    if task == "task2":
        cx, cy = layout.container_center
        resting = layout.container_wall + layout.cap_apothem     # lying on the container floor
        return Goal(objects={"cap": ObjectGoal(np.array([cx, cy, resting, 1.0, 0.0, 0.0, 0.0]),
                                               layout.container_inner_half / 3)})
    raise SimError(f"task must be 'task1' or 'task2', got {task!r}")


def task_of(sequence: str) -> str:
    """'task1' for the a1 sequences, 'task2' for the a2 ones."""
    return "task1" if sequence.startswith("a1") else "task2"


def sequence_cap_state(sequence: str) -> CapState:
    """The cap state a sequence is for."""
    for state in (CapState.FLAT_LEFT, CapState.FLAT_RIGHT):
        if sequence.endswith(state.value):
            return state
    return CapState.STANDING


@dataclass
class TaskRun:
    """Outcome of a scripted task: the task verdict and one verdict per executed skill."""

    sequence: str
    verdict: Verdict
    skills: list[tuple[str, str, Verdict]] = field(default_factory=list)


def run_scripted_task(sequence: str, seed: int, hook: StepHook | None = None,
                      demonstrator: ScriptedDemonstrator | None = None) -> TaskRun:
    """Run the scripted skills of ``sequence`` from a random initial state drawn from ``seed``.

    The initial state has the cap in the sequence's state (good for a1, defective for a2) at a
    random place on the platform; the robot first moves to a random start pose. Stops at the first
    skill whose predicate fails."""
    if sequence not in sk.TASK_SEQUENCES:
        raise SimError(f"sequence must be one of {sorted(sk.TASK_SEQUENCES)}, got {sequence!r}")
    rng = np.random.default_rng(seed)
    demonstrator = demonstrator or ScriptedDemonstrator(hook=hook)
    demonstrator.hook = hook
    steps = sk.TASK_SEQUENCES[sequence]
    initial = sample_initial_state(rng, demonstrator.cell.layout, cap_state=sequence_cap_state(sequence),
                                   defective=task_of(sequence) == "task2")
    demonstrator.cell.reset(initial)
    demonstrator.move_to(random_start_pose(rng, steps[0][0]))
    run = TaskRun(sequence, Verdict(False, "not run"))
    for skill, instance in steps:
        verdict = demonstrator.run_skill(skill, instance, rng).verdict
        run.skills.append((skill, instance, verdict))
        if not verdict:
            run.verdict = Verdict(False, f"{skill}/{instance} failed: {verdict.reason}")
            return run
    run.verdict = task_succeeded(demonstrator.cell, task_of(sequence))
    return run
