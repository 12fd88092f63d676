"""The observed system state and the entities whose poses serve as frames (task parameters).

The system state ``x = {x_e, {x_o}}`` of the paper (§IV) is the robot end-effector state
``[x, y, z, qw, qx, qy, qz, gripper]`` and the world pose ``[x, y, z, qw, qx, qy, qz]`` of every
object, by name. Frames are named by their entity: an object's name, :data:`ROBOT_FRAME` (``"r"``,
the end-effector pose) or :data:`GLOBAL_FRAME` (``"g"``, the identity).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from skillseq import validation
from skillseq.errors import UnknownFrame
from skillseq.geometry.frames import IDENTITY_POSE

ROBOT_FRAME = "r"
GLOBAL_FRAME = "g"
RESERVED_FRAMES = (ROBOT_FRAME, GLOBAL_FRAME)


def entity_pose(name: str, robot: np.ndarray, objects: Mapping[str, np.ndarray], where: str = "state") -> np.ndarray:
    """World pose ``(7,)`` of the entity ``name``: an object, ``"r"`` (robot pose) or ``"g"`` (identity)."""
    if name == GLOBAL_FRAME:
        return IDENTITY_POSE.copy()
    if name == ROBOT_FRAME:
        return np.asarray(robot, dtype=float)[:7].copy()
    if name not in objects:
        known = sorted(objects) + list(RESERVED_FRAMES)
        raise UnknownFrame(f"{where}: frame '{name}' is neither an object ({', '.join(sorted(objects)) or 'none'}) "
                           f"nor one of 'r', 'g'; known frames: {known}")
    return np.asarray(objects[name], dtype=float).copy()


def as_state(value: object, name: str = "state") -> "State":
    """``value`` if it is a :class:`State` (a dict or an array is not: build one with ``State(robot, objects)``)."""
    if not isinstance(value, State):
        raise validation.InvalidInput(f"{name}: expected a skillseq.State, got {type(value).__name__}")
    return value


@dataclass(frozen=True)
class State:
    """An observed system state: robot ``(8,)`` and object poses ``{name: (7,)}`` in the world frame.

    Inputs are validated (finite, unit quaternions within 1e-3, renormalized) and copied.
    """

    robot: np.ndarray
    objects: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "robot", validation.robot_states(self.robot, "state.robot", ndim=1))
        checked = {}
        for name, pose in validation.mapping(self.objects, "state.objects").items():
            validation.text(name, "state.objects: object name", empty=False)
            if name in RESERVED_FRAMES:
                raise validation.InvalidInput(f"state.objects: '{name}' is reserved for the robot/global frame")
            checked[name] = validation.object_poses(pose, f"state.objects['{name}']", ndim=1)
        object.__setattr__(self, "objects", checked)

    def frame_poses(self, names: Iterable[str]) -> dict[str, np.ndarray]:
        """World poses ``{name: (7,)}`` of the given frames (objects, ``"r"``, ``"g"``)."""
        return {name: entity_pose(name, self.robot, self.objects) for name in names}

    def with_robot(self, robot: np.ndarray) -> State:
        """The same object poses with another robot state."""
        return State(robot=robot, objects=self.objects)
