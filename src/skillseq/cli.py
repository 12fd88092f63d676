"""The ``skillseq`` command line.

    skillseq demo                                   the main job (see ``skillseq demo --help``)
    skillseq demos generate --skill grasp --count 35 --seed 0 --out DIR     (simulated cell)
    skillseq learn DEMOS --name grasp --frames cap --components 28 -o grasp.skill
    skillseq compose pick.skill insert.skill -o task.task
    skillseq plan task.task --state state.json --goal goal.json [--out reference.csv|.npz]
    skillseq select grasp.skill drop.skill ... --state state.json --goal goal.json    choose the sequence
    skillseq run report/ --sequence a2 --seed 7 [--video run.mp4]     one Alg. 2 run in the simulated cell
    skillseq run --task T.task --state s.json --goal g.json [--objects objects.json]   any task in the cell
    skillseq show grasp.skill [--figure fig.png]    a summary (and figure) of a skill or task file
    skillseq --version
    skillseq record --robot 172.16.0.2 --duration 8 --objects objects.json -o grasp.demos --append
                                                    kinesthetic demonstrations on a Franka (franka extra)

State files are JSON: ``{"robot": [x, y, z, qw, qx, qy, qz, gripper], "objects": {"cap": [x, y, z, qw, qx,
qy, qz], ...}}``; a goal file holds ``{"robot": [...]}`` (or just the 8-vector).
    skillseq show grasp.skill --figure grasp.png [--demos DEMOS]    ... and its figure (skillseq.plot)

Every command prints one line ``skillseq: error: ...`` and exits with status 2 on bad input
(missing, corrupt or hostile files, unknown frames, wrong arguments — argparse's own errors included),
never a traceback. When a robot refuses or aborts a command (reflex, lost connection) it prints the same line
and exits with status 1. An internal failure (a bug) prints one line ``skillseq: internal error: ...`` and
exits with status 1; ``SKILLSEQ_DEBUG=1`` shows its traceback. An interrupt (Ctrl-C) exits with status 130.

Why one file of more than 400 lines: it is one argparse tree and one handler per command, each a few lines
over the library, and the commands' options read side by side. When the commands settle, the handlers split
by what they drive (library files, the simulated cell, a robot) into a ``cli/`` package.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from skillseq import strictjson
from skillseq.errors import InvalidInput, RobotError, SkillseqError
from skillseq.execution import ReplanOptions
from skillseq.models.initialization import FEATURE_SCALINGS
from skillseq.models.learning import INITIALIZATIONS, LearningOptions
from skillseq.planning.cascade import DIVERGENCES, TRANSITION_WEIGHTINGS, CascadeOptions

EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 1
EXIT_INTERRUPTED = 130


class _UsageError(Exception):
    """argparse found a bad command line (its message is one line)."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``skillseq: error: <message>`` (no usage block), status 2."""

    def error(self, message: str):  # noqa: D102 - argparse's hook
        raise _UsageError(f"{message} (see {self.prog} --help)")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``skillseq`` console script; returns the exit status."""
    parser = _parser()
    try:
        arguments = parser.parse_args(argv)
        if not hasattr(arguments, "run"):
            parser.print_help()
            return EXIT_BAD_INPUT
        return arguments.run(arguments) or 0
    except _UsageError as exc:
        return _fail(str(exc))
    except RobotError as exc:           # the robot refused or aborted: not the user's input, but no traceback either
        print(f"skillseq: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_INTERNAL
    except (SkillseqError, OSError) as exc:
        return _fail(_describe(exc))
    except KeyboardInterrupt:
        print("skillseq: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:  # a bug: one line, not a traceback, unless asked for
        if os.environ.get("SKILLSEQ_DEBUG"):
            raise
        message = " ".join(str(exc).split())
        print(f"skillseq: internal error: {type(exc).__name__}: {message} (SKILLSEQ_DEBUG=1 shows the traceback)",
              file=sys.stderr)
        return EXIT_INTERNAL


def _fail(message: str) -> int:
    print(f"skillseq: error: {' '.join(message.split())}", file=sys.stderr)
    return EXIT_BAD_INPUT


def _describe(exc: BaseException) -> str:
    """A one-line description; an OSError names its file and the system's reason."""
    if isinstance(exc, OSError) and not isinstance(exc, SkillseqError) and exc.strerror:
        names = " -> ".join(str(name) for name in (exc.filename, exc.filename2) if name is not None)
        return f"{names}: {exc.strerror}" if names else exc.strerror
    return str(exc)


def _output_folder(path: Path, option: str) -> Path:
    """An output directory argument: refused when it names an existing file."""
    if path.exists() and not path.is_dir():
        raise InvalidInput(f"{option}: {path} exists and is not a directory")
    return path


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="skillseq", description="Learn object-centric skills from demonstrations "
                     "and sequence them into tasks (TP-HSMM, modified Viterbi, Riemannian LQT).")
    from skillseq import __version__
    parser.add_argument("--version", action="version", version=f"skillseq {__version__}")
    commands = parser.add_subparsers(title="commands", metavar="COMMAND")

    demo = commands.add_parser("demo", help="run the main demonstration job and print its tables")
    demo.add_argument("--seed", type=int, default=0, help="seed of every random choice (default 0)")
    demo.add_argument("--trials", type=int, default=10, help="execution trials per task sequence (default 10)")
    demo.add_argument("--quick", action="store_true", help="a smoke run: two demonstrations per skill instance, "
                      "one trial per sequence, no single-skill trials in the cell (about two minutes)")
    demo.add_argument("--out", type=Path, default=Path("report"), help="report folder (default ./report)")
    demo.add_argument("--cache", type=Path, default=None, help="demonstration cache (default $SKILLSEQ_CACHE or "
                      "~/.cache/skillseq/demonstrations)")
    demo.add_argument("--workers", type=int, default=2, help="processes for the simulator (default 2)")
    demo.set_defaults(run=_demo)

    learn = commands.add_parser("learn", help="learn a skill from a demonstrations file or directory")
    learn.add_argument("demos", type=Path, help="a .demos file or a directory of them")
    learn.add_argument("--name", required=True, help="name of the skill (e.g. grasp)")
    learn.add_argument("--frames", required=True, nargs="+", help="task parameters: object names, r (robot), g (world)")
    learn.add_argument("--components", type=int, default=None,
                       help="number of components K (default: chosen by BIC)")
    learn.add_argument("--branches", type=int, default=None,
                       help="number of skill instances B (default: found from the demonstrations' end poses)")
    learn.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    defaults = LearningOptions()
    learn.add_argument("--max-iterations", type=int, default=defaults.max_iterations,
                       help=f"EM iterations at most (default {defaults.max_iterations})")
    learn.add_argument("--tol", type=float, default=defaults.tol,
                       help=f"EM stops when the relative log-likelihood gain is below this (default {defaults.tol:g})")
    learn.add_argument("--regularization", type=float, nargs=7, metavar="VAR", default=None,
                       help="variance floor per tangent coordinate: x y z (m²), 3 orientation (S³-rad²), gripper "
                       f"(m²) (default {' '.join(f'{v:g}' for v in defaults.regularization)})")
    learn.add_argument("--min-duration-std", type=float, default=defaults.min_duration_std,
                       help=f"σ_min of the durations in steps (default {defaults.min_duration_std:g})")
    learn.add_argument("--initialization", choices=INITIALIZATIONS, default=defaults.initialization,
                       help="multi-branch start: one chain per instance found from the end poses, or k-means++ "
                       f"on all samples (default {defaults.initialization})")
    learn.add_argument("--feature-scaling", choices=FEATURE_SCALINGS, default=defaults.feature_scaling,
                       help=f"scaling of the k-means++ features of --initialization kmeans (default {defaults.feature_scaling})")
    learn.add_argument("-o", "--output", type=Path, required=True, help="skill file to write")
    learn.set_defaults(run=_learn)

    demos = commands.add_parser("demos", help="demonstrations of the simulated cell")
    demos_commands = demos.add_subparsers(title="demos commands", metavar="COMMAND")
    generate = demos_commands.add_parser("generate", help="record scripted demonstrations of a skill in the "
                                         "simulated cell (needs the sim extra)")
    generate.add_argument("--skill", required=True, help="grasp, re_orient, translate, attach, drop, pick or insert")
    generate.add_argument("--count", type=int, required=True, help="number of demonstrations")
    generate.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    generate.add_argument("--out", type=Path, required=True, help="directory; writes <skill>.demos into it")
    generate.set_defaults(run=_generate)

    compose = commands.add_parser("compose", help="cascade skills into one task model (the paper's Alg. 1)")
    compose.add_argument("skills", type=Path, nargs="+", help=".skill files in task order")
    compose.add_argument("--weighting", choices=TRANSITION_WEIGHTINGS, default=CascadeOptions.transition_weighting,
                         help=f"transition weighting between skills (eq. 4; default {CascadeOptions.transition_weighting})")
    compose.add_argument("--temperature", type=float, default=CascadeOptions.temperature,
                         help=f"τ of eq. (4) (default {CascadeOptions.temperature:g})")
    compose.add_argument("--divergence", choices=DIVERGENCES, default=CascadeOptions.divergence,
                         help=f"KL between condition GMMs (default {CascadeOptions.divergence})")
    compose.add_argument("--prune-below", type=float, default=CascadeOptions.prune_below,
                         help="eq. (4) weights below this become 0 (default 0: no pruning)")
    compose.add_argument("--anchor", action="append", default=[], metavar="ENTITY=FRAME",
                         help="anchor frame of eq. (5) for an entity (repeatable)")
    compose.add_argument("-o", "--output", type=Path, required=True, help="task file to write")
    compose.set_defaults(run=_compose)

    plan = commands.add_parser("plan", help="plan the most likely state sequence of a task from a state to a goal")
    plan.add_argument("task", type=Path, help="a .task file")
    plan.add_argument("--state", type=Path, required=True, help="JSON file of the initial system state")
    plan.add_argument("--goal", type=Path, help="JSON file of the goal robot state (default: none)")
    plan.add_argument("--horizon", type=int, help="time steps (default: sum of the skills' mean lengths)")
    plan.add_argument("--unrestricted-end", action="store_true",
                      help="let s* end in any component, not only a final one of the last skill")
    plan.add_argument("--out", type=Path, metavar="REFERENCE", help="also write the reference trajectory (the LQT "
                      "through the plan, no re-observation) to this .csv or .npz file")
    _tracking_arguments(plan)
    plan.set_defaults(run=_plan)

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
    _tracking_arguments(run)
    run.add_argument("--seed", type=int, default=0, help="seed of the initial state and the perception noise")
    run.add_argument("--video", type=Path, help="write an MP4 of the run here")
    run.add_argument("--position-noise", type=float, help="perception noise RMS in metres (default 0.01)")
    run.add_argument("--orientation-noise", type=float, help="perception noise RMS in radians (default 3°)")
    run.add_argument("--replan-hz", type=float, help="with --task: re-observe and re-plan this often while a skill "
                     "runs (closed loop, docs/realtime.md); default: re-observe between skills only (Alg. 2)")
    run.add_argument("--replan-threshold", type=float, default=ReplanOptions.threshold,
                     help=f"metres an observation must differ from an object's frame to move it (default "
                     f"{ReplanOptions.threshold:g})")
    run.add_argument("--replan-near", type=float, default=ReplanOptions.near,
                     help=f"metres from the tool within which an object's frame stays put (default {ReplanOptions.near:g})")
    run.set_defaults(run=_run)

    record = commands.add_parser("record", help="record kinesthetic demonstrations on a Franka robot while a person "
                                 "guides the arm (needs the franka extra)")
    record.add_argument("--robot", required=True, metavar="HOST", help="hostname or IP of the robot's FCI")
    record.add_argument("--duration", type=float, required=True, help="seconds per demonstration")
    record.add_argument("--rate", type=float, default=50.0, help="samples per second (default 50)")
    record.add_argument("--count", type=int, default=1, help="demonstrations to record in a row (default 1)")
    record.add_argument("--guiding", choices=("zero_torque", "robot", "none"), default="zero_torque",
                        help="how the arm is made movable: a gravity-compensated zero-torque controller (default), "
                        "the robot's own guiding mode (hold the enabling buttons), or none")
    sources = record.add_mutually_exclusive_group()
    sources.add_argument("--objects", type=Path, help="JSON file {name: [x, y, z, qw, qx, qy, qz]} of fixed object "
                         "poses in the world frame")
    sources.add_argument("--pose-source", metavar="MODULE:FUNCTION", help="a callable returning {name: pose} "
                         "(e.g. a camera pipeline), called at every sample")
    record.add_argument("--label", help="label of the demonstrations (e.g. the skill instance)")
    record.add_argument("--no-gripper", action="store_true", help="the arm has no gripper (opening recorded as 0)")
    record.add_argument("--no-realtime", action="store_true", help="do not require a realtime kernel (simulators)")
    record.add_argument("--append", action="store_true", help="add to the demonstrations already in the output file")
    record.add_argument("-o", "--output", type=Path, required=True, help=".demos file to write")
    record.set_defaults(run=_record)

    show = commands.add_parser("show", help="print a summary of a skill or task file")
    show.add_argument("skill", type=Path, help="a .skill or .task file")
    show.add_argument("--figure", type=Path, metavar="PATH", help="also write the skill figure (components, HSMM "
                      "graph, durations; needs matplotlib) to this PNG")
    show.add_argument("--demos", type=Path, metavar="DEMOS", help="a .demos file or directory to draw in the figure")
    show.set_defaults(run=_show)
    return parser


def _learn(arguments: argparse.Namespace) -> int:
    from skillseq.demonstration import load_demonstrations
    from skillseq.skill import Skill
    demos = load_demonstrations(arguments.demos)
    start = time.perf_counter()
    regularization = LearningOptions().regularization if arguments.regularization is None else arguments.regularization
    options = LearningOptions(max_iterations=arguments.max_iterations, tol=arguments.tol, regularization=regularization,
                              min_duration_std=arguments.min_duration_std, initialization=arguments.initialization,
                              feature_scaling=arguments.feature_scaling)
    skill = Skill.learn(arguments.name, demos, arguments.frames, arguments.components, seed=arguments.seed,
                        branches=arguments.branches, options=options)
    skill.save(arguments.output)
    print(f"learned '{skill.name}' from {len(demos)} demonstrations in {time.perf_counter() - start:.2f} s: "
          f"{_summary(skill)} -> {arguments.output}")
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
    _output_folder(arguments.out, "--out")
    demos = generate_demonstrations(arguments.skill, arguments.count, arguments.seed, arguments.out, progress=True)
    print(f"{len(demos)} demonstrations of '{arguments.skill}' -> {arguments.out / (arguments.skill + '.demos')}")
    return 0


def _compose(arguments: argparse.Namespace) -> int:
    from skillseq.skill import Skill
    from skillseq.task import Task
    skills = [Skill.load(path) for path in arguments.skills]
    start = time.perf_counter()
    anchors = {}
    for anchor in arguments.anchor:
        entity, separator, frame = anchor.partition("=")
        if not separator or not entity or not frame:
            raise InvalidInput(f"--anchor: expected ENTITY=FRAME, got {anchor!r}")
        anchors[entity] = frame
    options = CascadeOptions(temperature=arguments.temperature, divergence=arguments.divergence,
                             transition_weighting=arguments.weighting, prune_below=arguments.prune_below,
                             anchors=anchors)
    task = Task.compose(skills, options)
    task.save(arguments.output)
    model = task.model
    print(f"composed {' · '.join(skill.name for skill in skills)} in {time.perf_counter() - start:.3f} s: "
          f"K = {model.n_components}, {model.n_edges} edges, {len(model.initial_components)} initial and "
          f"{len(model.final_components)} final components, mean length {model.mean_length} steps "
          f"-> {arguments.output}")
    return 0


def _tracking_arguments(parser: argparse.ArgumentParser) -> None:
    from skillseq.planning.lqt import TrackingOptions
    from skillseq.planning.lqt.options import B_MODES
    defaults = TrackingOptions()
    parser.add_argument("--control-weight", type=float, default=defaults.control_weight,
                        help=f"r of the LQT's control cost R = r I: larger is smoother and slower (default "
                        f"{defaults.control_weight:g})")
    parser.add_argument("--terminal-velocity-weight", type=float, default=defaults.terminal_velocity_weight,
                        help=f"q_v of the LQT's final velocity cost: larger brings the reference to rest (default "
                        f"{defaults.terminal_velocity_weight:g})")
    parser.add_argument("--b-mode", choices=B_MODES, default=defaults.b_mode,
                        help=f"the LQT's input matrix: paper = [0; dt I] as printed, exact = [dt²/2 I; dt I] "
                        f"(default {defaults.b_mode})")
    parser.add_argument("--max-passes", type=int, default=defaults.max_passes,
                        help=f"Riccati passes at most (default {defaults.max_passes})")
    parser.add_argument("--lqt-tol", type=float, default=defaults.tol,
                        help=f"the LQT's convergence threshold on the nominal change (default {defaults.tol:g})")
    from skillseq.planning.plan import GoalConditioning
    goal = GoalConditioning()
    parser.add_argument("--no-goal-conditioning", action="store_true",
                        help="the paper's behaviour: the goal only chooses s*, the reference ends at the last "
                        "component's mean (default: the last segment is conditioned on the goal and ends there)")
    parser.add_argument("--goal-position-std", type=float, default=goal.position_std,
                        help=f"metres; the goal's standard deviation in position when conditioning on it (default "
                        f"{goal.position_std:g})")
    parser.add_argument("--goal-orientation-std", type=float, default=goal.orientation_std,
                        help=f"S³-rad; the goal's standard deviation in orientation (default {goal.orientation_std:g})")


def _tracking(arguments: argparse.Namespace):
    from skillseq.planning.lqt import TrackingOptions
    return TrackingOptions(control_weight=arguments.control_weight,
                           terminal_velocity_weight=arguments.terminal_velocity_weight, b_mode=arguments.b_mode,
                           max_passes=arguments.max_passes, tol=arguments.lqt_tol)


def _goal_conditioning(arguments: argparse.Namespace):
    from skillseq.planning.plan import GoalConditioning
    return GoalConditioning(enabled=not arguments.no_goal_conditioning, position_std=arguments.goal_position_std,
                            orientation_std=arguments.goal_orientation_std)


def _plan(arguments: argparse.Namespace) -> int:
    from skillseq.export import FORMATS, plan_reference, write_reference
    from skillseq.task import Task
    if arguments.out is not None and arguments.out.suffix.lower() not in FORMATS:
        raise InvalidInput(f"--out: {arguments.out} must end in .csv or .npz")
    task = Task.load(arguments.task)
    state = read_state(arguments.state)
    goal = read_goal(arguments.goal) if arguments.goal is not None else None
    tracking = _tracking(arguments)
    start = time.perf_counter()
    plan = task.plan(state, goal=goal, horizon=arguments.horizon, restrict_final=not arguments.unrestricted_end,
                     condition_on_goal=_goal_conditioning(arguments))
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
    goal = Goal.from_record(_read_json(arguments.goal), f"{arguments.goal}")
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


def read_state(path: Path):
    """A :class:`skillseq.State` from a JSON file ``{"robot": [8], "objects": {name: [7]}}``."""
    from skillseq.state import State
    record = _read_json(path)
    if not isinstance(record, dict) or "robot" not in record:
        raise InvalidInput(f"{path}: expected a JSON object with 'robot' (8 numbers) and 'objects'")
    try:
        return State(robot=record["robot"], objects=record.get("objects", {}))
    except SkillseqError as exc:
        raise InvalidInput(f"{path}: {exc}") from None


def read_goal(path: Path) -> np.ndarray:
    """A goal robot state ``(8,)`` from a JSON file holding ``{"robot": [8]}`` or the 8-vector itself."""
    from skillseq import validation
    record = _read_json(path)
    values = record.get("robot") if isinstance(record, dict) else record
    return validation.robot_states(values, f"{path}: goal", ndim=1)


def _read_json(path: Path):
    """Strict JSON (UTF-8, no NaN, bounded size, depth and numbers: :mod:`skillseq.strictjson`)."""
    return strictjson.read(path)


def read_objects(path: Path) -> list:
    """The user's cell objects from a JSON file ``{name: {"shape", "size", "mjcf", "free", "mass", "friction",
    "rgba"}}`` (every field optional; poses come from the state)."""
    from skillseq.sim.scene import CellObject
    record = _read_json(path)
    if not isinstance(record, dict):
        raise InvalidInput(f"{path}: expected a JSON object {{name: {{\"shape\": ..., \"size\": [...]}}}}")
    allowed = {"shape", "size", "mjcf", "free", "mass", "friction", "rgba"}
    objects = []
    for name, fields in record.items():
        if not isinstance(fields, dict) or set(fields) - allowed:
            raise InvalidInput(f"{path}: object '{name}' must be a JSON object with fields among "
                               f"{sorted(allowed)}, got {fields!r}")
        try:
            objects.append(CellObject(name, (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0), **fields))
        except (SkillseqError, TypeError) as exc:
            raise InvalidInput(f"{path}: {exc}") from None
    return objects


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
                       position_noise=arguments.position_noise, orientation_noise=arguments.orientation_noise)
    state = f"{record.cap_state} {'defective' if record.defective else 'good'} cap"
    print(f"{record.sequence} from seed {record.seed} ({state}): {'success' if record.success else 'failure'} "
          f"— {record.reason}")
    print(f"selected {' '.join(record.selected or []) or 'no sequence'} in {1e3 * record.selection_seconds:.0f} ms "
          f"(the rule: {' '.join(record.rule or [])})")
    print("| skill | instance | planned branch | success | reason |")
    print("|---|---|---|---|---|")
    for verdict in record.skills:
        print(f"| {verdict['skill']} | {verdict['instance']} | {verdict.get('branch', '?')} | "
              f"{'yes' if verdict['success'] else 'no'} | {verdict['reason']} |")
    if record.video:
        print(f"video -> {record.video}")
    return 0 if record.success else 1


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
    noise = {key: value for key, value in (("position_noise", arguments.position_noise),
                                           ("orientation_noise", arguments.orientation_noise)) if value is not None}
    env = SimEnvironment.from_state(state, objects, seed=arguments.seed, **noise)
    recorder = None
    if arguments.video is not None:
        from skillseq.sim.render import VideoRecorder
        recorder = VideoRecorder(env.cell)
        env.hook = recorder.callback
    replan = None
    if arguments.replan_hz is not None:
        replan = ReplanOptions(arguments.replan_hz, arguments.replan_threshold, arguments.replan_near)
    result = execute(task, env, goal=goal, tracking=_tracking(arguments), replan=replan,
                     condition_on_goal=_goal_conditioning(arguments))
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


def _record(arguments: argparse.Namespace) -> int:
    from skillseq.demonstration import load_demonstrations, save_demonstrations
    from skillseq.robots.franky import FrankyEnvironment
    from skillseq.robots.recording import record_demonstration
    if arguments.count < 1:
        raise InvalidInput(f"--count: must be at least 1, got {arguments.count}")
    pose_source = _pose_source(arguments)
    previous = []
    if arguments.append and arguments.output.exists():
        previous = load_demonstrations(arguments.output)
    try:
        env = FrankyEnvironment.connect(arguments.robot, pose_source, gripper=not arguments.no_gripper,
                                        realtime=not arguments.no_realtime)
    except ModuleNotFoundError as exc:
        raise InvalidInput(str(exc)) from None
    recorded = []
    for i in range(arguments.count):
        if sys.stdin.isatty():
            input(f"demonstration {i + 1}/{arguments.count}: press Enter, then guide the arm for "
                  f"{arguments.duration:g} s")
        demo = record_demonstration(env, arguments.duration, rate=arguments.rate, guiding=arguments.guiding,
                                    label=arguments.label)
        recorded.append(demo)
        save_demonstrations(arguments.output, previous + recorded)   # after every one: nothing lost on a reflex
        print(f"demonstration {i + 1}/{arguments.count}: {demo.n_samples} samples ({demo.duration:.2f} s), "
              f"objects {sorted(demo.objects) or 'none'} -> {arguments.output}")
    print(f"{len(previous) + len(recorded)} demonstrations in {arguments.output}")
    return 0


def _pose_source(arguments: argparse.Namespace):
    """The pose source of ``skillseq record``: fixed poses from --objects, a callable from --pose-source, or none."""
    from skillseq import validation
    if arguments.objects is not None:
        record = _read_json(arguments.objects)
        record = record.get("objects", record) if isinstance(record, dict) else record
        if not isinstance(record, dict):
            raise InvalidInput(f"{arguments.objects}: expected a JSON object {{name: [x, y, z, qw, qx, qy, qz]}}")
        poses = {name: validation.object_poses(pose, f"{arguments.objects}: objects['{name}']", ndim=1)
                 for name, pose in record.items()}
        return lambda: poses
    if arguments.pose_source is not None:
        import importlib
        module_name, _, function = arguments.pose_source.partition(":")
        if not module_name or not function:
            raise InvalidInput(f"--pose-source: expected MODULE:FUNCTION, got {arguments.pose_source!r}")
        try:
            source = getattr(importlib.import_module(module_name), function)
        except (ImportError, AttributeError) as exc:
            raise InvalidInput(f"--pose-source: cannot load {arguments.pose_source!r} ({exc})") from None
        if not callable(source):
            raise InvalidInput(f"--pose-source: {arguments.pose_source!r} is not callable")
        return source
    return None


def _show(arguments: argparse.Namespace) -> int:
    from skillseq.errors import InvalidModelFile
    from skillseq.skill import Skill
    from skillseq.task import Task
    if arguments.demos is not None and arguments.figure is None:
        raise InvalidInput("--demos: only used to draw the figure; give --figure PATH too")
    try:
        skill = Skill.load(arguments.skill)
        print(f"{arguments.skill}: skill '{skill.name}': {_summary(skill)}")
        for line in _selection_lines(skill.info):
            print(line)
    except InvalidModelFile as exc:
        if "'task' file" not in str(exc):
            raise
        task = Task.load(arguments.skill)
        skill = Skill(name=" · ".join(task.names), model=task.model, dt=task.dt, conditions=task.conditions)
        print(f"{arguments.skill}: task {' · '.join(task.names)} ({len(task.skills)} skills, "
              f"{task.options.transition_weighting} transition weighting): {_summary(skill)}")
        for position, part in enumerate(task.skills):
            print(f"  {position}: skill '{part.name}': {_summary(part)}")
    model = skill.model
    print("| component | duration mean [steps] | duration std | successors | exit |")
    print("|---|---|---|---|---|")
    for k in range(model.n_components):
        successors = ", ".join(f"{j} ({model.trans[k, j]:.2f})" for j in np.flatnonzero(model.trans[k]))
        print(f"| {k} | {model.duration_mean[k]:.1f} | {model.duration_std[k]:.1f} | {successors or '-'} | "
              f"{model.exit[k]:.2f} |")
    if arguments.figure is not None:
        from skillseq.demonstration import load_demonstrations
        try:
            from skillseq.plot import plot_skill
        except ModuleNotFoundError as exc:
            raise InvalidInput(f"--figure needs matplotlib: pip install 'skillseq[plot]' ({exc})") from None
        demos = load_demonstrations(arguments.demos) if arguments.demos is not None else None
        plot_skill(skill, demos, path=arguments.figure)
        print(f"figure -> {arguments.figure}")
    return 0


def _selection_lines(info: dict) -> list[str]:
    """How B and K were chosen (Skill.info), one line each; nothing for a skill learned with both given."""
    lines = []
    if "branch_candidates" in info:
        tried = "; ".join(f"B={c['B']}: BIC {c['bic']:.1f}, separation "
                          f"{'-' if c['separation'] is None else format(c['separation'], '.1f')}, smallest {c['smallest']}"
                          for c in info["branch_candidates"])
        lines.append(f"branches: {info['branches']} found from the demonstrations ({tried})")
    elif "branches" in info:
        lines.append(f"branches: {info['branches']} (given)")
    if "component_bic" in info:
        tried = "; ".join(f"K={k}: {score:.1f}" for k, score in info["component_bic"])
        best = min(info["component_bic"], key=lambda pair: pair[1])[0]
        lines.append(f"components: K = {best} chosen by BIC ({tried})")
    elif info.get("n_components_requested") is not None:
        lines.append(f"components: {info['n_components_requested']} requested")
    return lines


def _summary(skill) -> str:
    model = skill.model
    return (f"K = {model.n_components}, frames {list(model.frames)}, initial {model.initial_components.tolist()}, "
            f"final {model.final_components.tolist()}, {model.n_edges} edges, mean length {model.mean_length} steps "
            f"({model.mean_length * skill.dt:.2f} s)")


def _demo(arguments: argparse.Namespace) -> int:
    """The main job (:mod:`skillseq.experiment`): demonstrations, learning, composition, execution in the
    simulated cell; prints the tables and writes the report folder."""
    from skillseq.experiment import run_experiment

    _output_folder(arguments.out, "--out")
    result = run_experiment(arguments.out, seed=arguments.seed, trials=arguments.trials, quick=arguments.quick,
                            cache_dir=arguments.cache, workers=arguments.workers, log=print)
    print()
    print(result.markdown)
    print(f"report: {result.out_dir} ({len(result.files)} files); total {result.timings['total']:.0f} s")
    return 0
