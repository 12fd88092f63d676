"""``skillseq record``: kinesthetic demonstrations on a Franka robot (the franka extra)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from skillseq.cli.inputs import read_json
from skillseq.errors import InvalidInput


def add_record(commands) -> None:
    """The ``record`` command: demonstrations guided by a person on the robot."""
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
        record = read_json(arguments.objects)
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
