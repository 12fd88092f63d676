"""``skillseq plan`` and ``select``: a task's plan from a state to a goal, and the choice of a skill sequence."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from skillseq.cli.inputs import read_goal, read_json, read_state
from skillseq.cli.tracking import goal_conditioning, tracking_arguments, tracking_options
from skillseq.errors import InvalidInput


def add_plan(commands) -> None:
    """The ``plan`` command: the most likely state sequence of a task (and its reference)."""
    plan = commands.add_parser("plan", help="plan the most likely state sequence of a task from a state to a goal")
    plan.add_argument("task", type=Path, help="a .task file")
    plan.add_argument("--state", type=Path, required=True, help="JSON file of the initial system state")
    plan.add_argument("--goal", type=Path, help="JSON file of the goal robot state (default: none)")
    plan.add_argument("--horizon", type=int, help="time steps (default: sum of the skills' mean lengths)")
    plan.add_argument("--unrestricted-end", action="store_true",
                      help="let s* end in any component, not only a final one of the last skill")
    plan.add_argument("--out", type=Path, metavar="REFERENCE", help="also write the reference trajectory (the LQT "
                      "through the plan, no re-observation) to this .csv or .npz file")
    tracking_arguments(plan)
    plan.set_defaults(run=_plan)


def add_select(commands) -> None:
    """The ``select`` command: ranked skill sequences from a state to a goal."""
    select = commands.add_parser("select", help="choose the skill sequence that takes a state to a goal (ranked "
                                 "candidates, best first)")
    select.add_argument("skills", type=Path, nargs="+", help="the library: .skill files (a skill may be used repeatedly)")
    select.add_argument("--state", type=Path, required=True, help="JSON file of the observed system state")
    select.add_argument("--goal", type=Path, required=True, help="JSON file of the goal: {\"robot\": [8]} and/or "
                        "{\"objects\": {name: {\"pose\": [7], \"position_tolerance\": m, \"orientation_tolerance\": "
                        "rad or null}}}")
    select.add_argument("--max-length", type=int, default=4, help="longest sequence considered (default 4)")
    select.add_argument("--show", type=int, default=5, help="candidates to print (default 5)")
    select.set_defaults(run=_select)


def _plan(arguments: argparse.Namespace) -> int:
    from skillseq.export import FORMATS, plan_reference, write_reference
    from skillseq.task import Task
    if arguments.out is not None and arguments.out.suffix.lower() not in FORMATS:
        raise InvalidInput(f"--out: {arguments.out} must end in .csv or .npz")
    task = Task.load(arguments.task)
    state = read_state(arguments.state)
    goal = read_goal(arguments.goal) if arguments.goal is not None else None
    tracking = tracking_options(arguments)
    start = time.perf_counter()
    plan = task.plan(state, goal=goal, horizon=arguments.horizon, restrict_final=not arguments.unrestricted_end,
                     condition_on_goal=goal_conditioning(arguments))
    elapsed = time.perf_counter() - start
    print(f"planned {plan.horizon} steps in {elapsed:.3f} s, log-likelihood {plan.log_likelihood:.2f}")
    print("| skill | steps | components (own indices) |")
    print("|---|---|---|")
    for segment in plan.segments:
        runs = [int(k) for i, k in enumerate(segment.original) if i == 0 or segment.original[i - 1] != k]
        print(f"| {segment.position}: {segment.skill} | {segment.start}–{segment.stop} | {runs} |")
    if arguments.out is not None:
        reference = plan_reference(task, plan, tracking)
        write_reference(arguments.out, reference, plan)
        print(f"reference: {plan.horizon} states every {task.dt:g} s ({(plan.horizon - 1) * task.dt:.2f} s) "
              f"-> {arguments.out}")
    return 0


def _select(arguments: argparse.Namespace) -> int:
    from skillseq.goal import Goal
    from skillseq.selection import select_sequence
    from skillseq.skill import Skill
    skills = [Skill.load(path) for path in dict.fromkeys(arguments.skills)]
    state = read_state(arguments.state)
    goal = Goal.from_record(read_json(arguments.goal), f"{arguments.goal}")
    start = time.perf_counter()
    selection = select_sequence(skills, state, goal, max_length=arguments.max_length)
    elapsed = time.perf_counter() - start
    counts = selection.counts
    print(f"{len(selection)} candidate(s) of at most {arguments.max_length} skills in {elapsed:.3f} s "
          f"({counts.considered} extensions considered, {counts.precondition} pruned by preconditions, "
          f"{counts.junction} by eq. (4), {counts.goal_unreached} not reaching the goal, {counts.bounded} bounded)")
    if not len(selection):
        raise InvalidInput(f"{arguments.goal}: no sequence of at most {arguments.max_length} of the skills "
                           f"{[skill.name for skill in skills]} reaches this goal from {arguments.state}")
    print("| rank | sequence | score | goal log-likelihood | K |")
    print("|---|---|---|---|---|")
    for rank, candidate in enumerate(selection[:arguments.show], start=1):
        print(f"| {rank} | {' '.join(candidate.names)} | {candidate.log_likelihood:.2f} | {candidate.goal_log_likelihood:.2f} "
              f"| {candidate.task.model.n_components} |")
    return 0
