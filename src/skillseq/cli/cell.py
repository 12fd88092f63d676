"""``skillseq demo``, ``demos generate`` and ``run``: the simulated cell (the sim extra)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from skillseq.cli.inputs import output_folder, read_goal, read_objects, read_state
from skillseq.cli.tracking import goal_conditioning, tracking_arguments, tracking_options
from skillseq.errors import InvalidInput
from skillseq.execution import ReplanOptions


def add_demo(commands) -> None:
    """The ``demo`` command: the main job."""
    demo = commands.add_parser("demo", help="run the main demonstration job and print its tables")
    demo.add_argument("--seed", type=int, default=0, help="seed of every random choice (default 0)")
    demo.add_argument("--trials", type=int, default=20, help="execution trials per task sequence (default 20)")
    demo.add_argument("--quick", action="store_true", help="a smoke run: two demonstrations per skill instance, "
                      "one trial per sequence, no single-skill trials in the cell (about two minutes)")
    demo.add_argument("--out", type=Path, default=Path("report"), help="report folder (default ./report)")
    demo.add_argument("--cache", type=Path, default=None, help="demonstration cache (default $SKILLSEQ_CACHE or "
                      "~/.cache/skillseq/demonstrations)")
    demo.add_argument("--workers", type=int, default=2, help="processes for the simulator (default 2)")
    demo.set_defaults(run=_demo)


def add_demos(commands) -> None:
    """The ``demos generate`` command: scripted demonstrations in the cell."""
    demos = commands.add_parser("demos", help="demonstrations of the simulated cell")
    demos_commands = demos.add_subparsers(title="demos commands", metavar="COMMAND")
    generate = demos_commands.add_parser("generate", help="record scripted demonstrations of a skill in the "
                                         "simulated cell (needs the sim extra)")
    generate.add_argument("--skill", required=True, help="grasp, re_orient, translate, attach, drop, pick or insert")
    generate.add_argument("--count", type=int, required=True, help="number of demonstrations")
    generate.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    generate.add_argument("--out", type=Path, required=True, help="directory; writes <skill>.demos into it")
    generate.set_defaults(run=_generate)


def add_run(commands) -> None:
    """The ``run`` command: one execution (Alg. 2) in the cell."""
    run = commands.add_parser("run", help="execute a task once in the simulated cell (Alg. 2): a sequence of a "
                              "`skillseq demo` report folder, or any task file from a state")
    run.add_argument("report", type=Path, nargs="?", help="report folder written by `skillseq demo` (with --sequence)")
    run.add_argument("--sequence", help="a1, a1', a2 or a2' (with a report folder)")
    run.add_argument("--task", type=Path, help="a .task file to execute instead (with --state)")
    run.add_argument("--state", type=Path, help="JSON file of the initial system state: robot and object poses")
    run.add_argument("--goal", type=Path, help="JSON file of the goal robot state (default: none)")
    run.add_argument("--objects", type=Path, help="JSON file describing the state's own objects: {name: {\"shape\": "
                     "box|cylinder|sphere|mjcf|frame, \"size\": [m], \"mjcf\": \"<geom .../>\", \"free\": bool, "
                     "\"mass\": kg}}; objects not described become bare frames (docs/simulation.md)")
    tracking_arguments(run)
    run.add_argument("--seed", type=int, default=0, help="seed of the initial state and the perception noise")
    run.add_argument("--video", type=Path, help="write an MP4 of the run here")
    run.add_argument("--position-noise", type=float, help="perception error per observation, RMS in metres "
                     "(default 0.01)")
    run.add_argument("--orientation-noise", type=float, help="perception error per observation, RMS in radians "
                     "(default 3°)")
    run.add_argument("--persistent-position-noise", type=float, help="perception error drawn once per object "
                     "placement, RMS in metres (default 0.003)")
    run.add_argument("--persistent-orientation-noise", type=float, help="perception error drawn once per object "
                     "placement, RMS in radians (default 1°)")
    run.add_argument("--exact-perception", action="store_true", help="observe the objects' true poses (no "
                     "perception error of either part)")
    run.add_argument("--replan-hz", type=float, help="with --task: re-observe and re-plan this often while a skill "
                     "runs (closed loop, docs/realtime.md); default: re-observe between skills only (Alg. 2)")
    run.add_argument("--replan-threshold", type=float, default=ReplanOptions.threshold,
                     help=f"metres an observation must differ from an object's frame to move it (default "
                     f"{ReplanOptions.threshold:g})")
    run.add_argument("--replan-near", type=float, default=ReplanOptions.near,
                     help=f"metres from the tool within which an object's frame stays put (default {ReplanOptions.near:g})")
    run.set_defaults(run=_run)


def _demo(arguments: argparse.Namespace) -> int:
    """The main job (:mod:`skillseq.experiment`): demonstrations, learning, composition, execution in the
    simulated cell; prints the tables and writes the report folder."""
    from skillseq.experiment import run_experiment

    output_folder(arguments.out, "--out")
    result = run_experiment(arguments.out, seed=arguments.seed, trials=arguments.trials, quick=arguments.quick,
                            cache_dir=arguments.cache, workers=arguments.workers, log=print)
    print()
    print(result.markdown)
    print(f"report: {result.out_dir} ({len(result.files)} files); total {result.timings['total']:.0f} s")
    return 0


def _generate(arguments: argparse.Namespace) -> int:
    try:
        from skillseq.sim.demonstrator import generate_demonstrations
        from skillseq.sim.skills import SKILLS
    except ModuleNotFoundError as exc:
        raise InvalidInput(f"demos generate needs the simulator: pip install 'skillseq[sim]' ({exc})") from None
    if arguments.skill not in SKILLS:
        raise InvalidInput(f"--skill: unknown skill '{arguments.skill}'; known: {', '.join(SKILLS)}")
    if arguments.count < 1:
        raise InvalidInput(f"--count: must be at least 1, got {arguments.count}")
    output_folder(arguments.out, "--out")
    demos = generate_demonstrations(arguments.skill, arguments.count, arguments.seed, arguments.out, progress=True)
    print(f"{len(demos)} demonstrations of '{arguments.skill}' -> {arguments.out / (arguments.skill + '.demos')}")
    return 0


def _run(arguments: argparse.Namespace) -> int:
    if arguments.task is not None:
        if arguments.report is not None or arguments.sequence is not None:
            raise InvalidInput("run: give either a report folder with --sequence, or --task with --state, not both")
        return _run_task(arguments)
    if arguments.report is None or arguments.sequence is None:
        raise InvalidInput("run: give a report folder and --sequence, or --task T.task --state s.json")
    if arguments.state is not None or arguments.goal is not None or arguments.objects is not None:
        raise InvalidInput("run: --state, --goal and --objects go with --task")
    try:
        from skillseq.experiment import run_trial
    except ModuleNotFoundError as exc:
        raise InvalidInput(f"run needs the simulator: pip install 'skillseq[sim]' ({exc})") from None
    record = run_trial(arguments.report, arguments.sequence, arguments.seed, video=arguments.video,
                       noise=_perception_noise(arguments))
    state = f"{record.cap_state} {'defective' if record.defective else 'good'} cap"
    print(f"{record.sequence} from seed {record.seed} ({state}): {'success' if record.success else 'failure'} "
          f"— {record.reason}")
    print(f"selected {' '.join(record.selected or []) or 'no sequence'} in {1e3 * record.selection_seconds:.0f} ms "
          f"(the rule: {' '.join(record.rule or [])})")
    print("| skill | instance | planned branch | success | reason |")
    print("|---|---|---|---|---|")
    for verdict in record.skills:
        print(f"| {verdict.skill} | {verdict.instance} | {verdict.branch} | "
              f"{'yes' if verdict.success else 'no'} | {verdict.reason} |")
    if record.video:
        print(f"video -> {record.video}")
    return 0 if record.success else 1


def _perception_noise(arguments: argparse.Namespace):
    """The cell's :class:`~skillseq.sim.perception.PerceptionNoise` with the parts the noise flags give."""
    import dataclasses

    from skillseq.sim.perception import PerceptionNoise

    given = {flag: getattr(arguments, flag) for flag in ("position_noise", "orientation_noise",
                                                        "persistent_position_noise", "persistent_orientation_noise")
             if getattr(arguments, flag) is not None}
    if arguments.exact_perception:
        if given:
            raise InvalidInput(f"--exact-perception: no perception error, so not with --{next(iter(given)).replace('_', '-')}")
        return PerceptionNoise.none()
    flags = {"position": "position_noise", "orientation": "orientation_noise",
             "persistent_position": "persistent_position_noise",
             "persistent_orientation": "persistent_orientation_noise"}
    for field, flag in flags.items():
        value = getattr(arguments, flag)
        if value is not None and not value >= 0:
            raise InvalidInput(f"--{flag.replace('_', '-')}: must be a non-negative RMS, got {value}")
    return dataclasses.replace(PerceptionNoise(), **{field: getattr(arguments, flag) for field, flag in flags.items()
                                                     if getattr(arguments, flag) is not None})


def _run_task(arguments: argparse.Namespace) -> int:
    """Alg. 2 with any task file in the cell, set up in the state of ``--state``."""
    from skillseq.execution import execute
    from skillseq.task import Task
    if arguments.state is None:
        raise InvalidInput("run --task: needs --state s.json (the initial robot state and object poses)")
    try:
        from skillseq.sim.environment import SimEnvironment
    except ModuleNotFoundError as exc:
        raise InvalidInput(f"run needs the simulator: pip install 'skillseq[sim]' ({exc})") from None
    task = Task.load(arguments.task)
    state = read_state(arguments.state)
    goal = read_goal(arguments.goal) if arguments.goal is not None else None
    objects = read_objects(arguments.objects) if arguments.objects is not None else []
    env = SimEnvironment.from_state(state, objects, seed=arguments.seed, noise=_perception_noise(arguments))
    recorder = None
    if arguments.video is not None:
        from skillseq.sim.render import VideoRecorder
        recorder = VideoRecorder(env.cell)
        env.hook = recorder.callback
    replan = None
    if arguments.replan_hz is not None:
        replan = ReplanOptions(arguments.replan_hz, arguments.replan_threshold, arguments.replan_near)
    result = execute(task, env, goal=goal, tracking=tracking_options(arguments), replan=replan,
                     condition_on_goal=goal_conditioning(arguments))
    final = result.final_state.robot
    print(f"executed {' · '.join(task.names)} in the cell in {result.timings['total']:.1f} s: {result.plan.horizon} "
          f"steps, max tracking error {1e3 * result.max_position_error:.1f} mm")
    print("| skill | steps | max tracking error [mm] | end position [m] |")
    print("|---|---|---|---|")
    for step in result.steps:
        end = step.result.states[-1, :3]
        print(f"| {step.position}: {step.skill} | {len(step.reference.states)} | "
              f"{1e3 * float(step.position_error.max()):.1f} | {np.round(end, 3).tolist()} |")
    if goal is not None:
        print(f"final robot state {1e3 * float(np.linalg.norm(final[:3] - goal[:3])):.1f} mm from the goal position")
    if recorder is not None:
        print(f"video -> {recorder.save(arguments.video)}")
    return 0
