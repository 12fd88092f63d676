"""What a task should achieve: the paper's final robot state ξ_T, desired object poses, or both.

    Goal(robot=xi_T)                                                    # the paper's goal (§V-B)
    Goal(objects={"cap": ObjectGoal(container_pose, position_tolerance=0.05)})   # "the cap in the container"
    Goal.from_record(json.loads(text)); goal.to_record()

An object goal is judged with the effect models Γ_1T of a skill sequence (:mod:`skillseq.selection`): the
sequence's predicted final pose of the object, a Gaussian ``N(μ_o, Σ_o)`` on R³×S³, is compared with the
desired pose ``x*_o`` widened by the tolerance, ``N(x*_o | μ_o, Σ_o + Σ_tol)`` with
``Σ_tol = diag(σ_p² I₃, σ_q² I₃)`` (the likelihood that the outcome lands at the goal, both Gaussian). An
orientation tolerance of None leaves the orientation free: only the position block is compared. Such a goal
does not depend on where the object starts, so one goal serves every initial state (Task-2's cap goes into
the container whether it stands or lies).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from skillseq import validation
from skillseq.errors import InvalidInput
from skillseq.state import RESERVED_FRAMES


@dataclass(frozen=True)
class ObjectGoal:
    """Desired world pose of one object after the task.

    Attributes:
        pose: ``(7,)`` ``[x, y, z, qw, qx, qy, qz]``.
        position_tolerance: σ_p in metres (> 0), the RMS position error per axis still counted as reached.
        orientation_tolerance: σ_q in radians (> 0) per rotation axis, or None: any orientation.
    """

    pose: np.ndarray
    position_tolerance: float = 0.01
    orientation_tolerance: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "pose", validation.object_poses(self.pose, "goal pose", ndim=1))
        _check_positive(self.position_tolerance, "position_tolerance")
        if self.orientation_tolerance is not None:
            _check_positive(self.orientation_tolerance, "orientation_tolerance")

    @property
    def tolerance_covariance(self) -> np.ndarray:
        """``Σ_tol`` ``(d, d)``: ``(6, 6)`` with an orientation tolerance, else ``(3, 3)`` (position only)."""
        variances = [self.position_tolerance ** 2] * 3
        if self.orientation_tolerance is not None:
            variances += [self.orientation_tolerance ** 2] * 3
        return np.diag(variances)


@dataclass(frozen=True)
class Goal:
    """A task goal: the final robot state ξ_T ``(8,)`` (the paper's), object goals by name, or both.

    Raises :class:`InvalidInput` when it holds neither, or an object is named "r" or "g".
    """

    robot: np.ndarray | None = None
    objects: Mapping[str, ObjectGoal] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.robot is not None:
            object.__setattr__(self, "robot", validation.robot_states(self.robot, "goal.robot", ndim=1))
        objects = dict(self.objects)
        for name, target in objects.items():
            if name in RESERVED_FRAMES:
                raise InvalidInput(f"goal.objects: '{name}' is the robot/global frame, not an object")
            if not isinstance(target, ObjectGoal):
                raise InvalidInput(f"goal.objects['{name}']: expected an ObjectGoal, got {type(target).__name__}")
        if self.robot is None and not objects:
            raise InvalidInput("goal: give the final robot state ('robot') or at least one object pose ('objects')")
        object.__setattr__(self, "objects", objects)

    @classmethod
    def from_record(cls, record: object, where: str = "goal") -> Goal:
        """Read ``{"robot": [8 numbers], "objects": {name: {"pose": [7 numbers], "position_tolerance": m,
        "orientation_tolerance": rad or null}}}`` (either key may be missing; a bare 8-vector is a robot goal)."""
        if isinstance(record, list):
            record = {"robot": record}
        if not isinstance(record, Mapping):
            raise InvalidInput(f"{where}: expected an object with 'robot' and/or 'objects', "
                               f"got {type(record).__name__}")
        unknown = sorted(set(record) - {"robot", "objects"})
        if unknown:
            raise InvalidInput(f"{where}: unknown field(s) {unknown}; a goal has 'robot' and/or 'objects'")
        objects = record.get("objects", {})
        if not isinstance(objects, Mapping):
            raise InvalidInput(f"{where}: 'objects' must map object names to goals")
        parsed = {}
        for name, entry in objects.items():
            if not isinstance(entry, Mapping) or "pose" not in entry:
                raise InvalidInput(f"{where}: objects['{name}'] needs a 'pose' (7 numbers)")
            extra = sorted(set(entry) - {"pose", "position_tolerance", "orientation_tolerance"})
            if extra:
                raise InvalidInput(f"{where}: objects['{name}'] has unknown field(s) {extra}")
            try:
                parsed[name] = ObjectGoal(entry["pose"], **{key: entry[key] for key in entry if key != "pose"})
            except InvalidInput as exc:
                raise InvalidInput(f"{where}: objects['{name}']: {exc}") from None
        return cls(robot=record.get("robot"), objects=parsed)

    def to_record(self) -> dict:
        """The JSON-able form read by :meth:`from_record`."""
        record: dict = {}
        if self.robot is not None:
            record["robot"] = self.robot.tolist()
        if self.objects:
            record["objects"] = {name: {"pose": target.pose.tolist(), "position_tolerance": target.position_tolerance,
                                        "orientation_tolerance": target.orientation_tolerance}
                                 for name, target in self.objects.items()}
        return record


def _check_positive(value: object, name: str) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
            or not np.isfinite(value) or value <= 0:
        raise InvalidInput(f"{name}: must be a positive number, got {value!r}")
