"""The command line's input files: states, goals and cell objects as strict JSON, and output folders.

A state file holds ``{"robot": [x, y, z, qw, qx, qy, qz, gripper], "objects": {"cap": [x, y, z, qw, qx, qy,
qz], ...}}``; a goal file ``{"robot": [...]}`` (or just the 8-vector).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from skillseq import strictjson
from skillseq.errors import InvalidInput, SkillseqError


def read_state(path: Path):
    """A :class:`skillseq.State` from a JSON file ``{"robot": [8], "objects": {name: [7]}}``."""
    from skillseq.state import State
    record = read_json(path)
    if not isinstance(record, dict) or "robot" not in record:
        raise InvalidInput(f"{path}: expected a JSON object with 'robot' (8 numbers) and 'objects'")
    try:
        return State(robot=record["robot"], objects=record.get("objects", {}))
    except SkillseqError as exc:
        raise InvalidInput(f"{path}: {exc}") from None


def read_goal(path: Path) -> np.ndarray:
    """A goal robot state ``(8,)`` from a JSON file holding ``{"robot": [8]}`` or the 8-vector itself."""
    from skillseq import validation
    record = read_json(path)
    values = record.get("robot") if isinstance(record, dict) else record
    return validation.robot_states(values, f"{path}: goal", ndim=1)


def read_json(path: Path):
    """Strict JSON (UTF-8, no NaN, bounded size, depth and numbers: :mod:`skillseq.strictjson`)."""
    return strictjson.read(path)


def read_objects(path: Path) -> list:
    """The user's cell objects from a JSON file ``{name: {"shape", "size", "mjcf", "free", "mass", "friction",
    "rgba"}}`` (every field optional; poses come from the state)."""
    from skillseq.sim.scene import CellObject
    record = read_json(path)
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


def output_folder(path: Path, option: str) -> Path:
    """An output directory argument: refused when it names an existing file."""
    if path.exists() and not path.is_dir():
        raise InvalidInput(f"{option}: {path} exists and is not a directory")
    return path
