"""A running instance of the cell: MuJoCo model + data, reset from an :class:`InitialState`, readouts.

Readouts are ground truth (the simulator's state); perception with noise is
:mod:`skillseq.sim.perception`. Poses are ``[x, y, z, qw, qx, qy, qz]`` in the world frame.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from skillseq.errors import SimError
from skillseq.sim.safety import SafetyMonitor
from skillseq.sim.scene import (ARM_JOINTS, DEFAULT_LAYOUT, FINGER_JOINTS, CellLayout, CellObject, InitialState,
                                build_model)

GOOD_MARK_RGBA = np.array([0.2, 0.75, 0.25, 1.0])
DEFECT_MARK_RGBA = np.array([0.85, 0.1, 0.1, 1.0])


class Cell:
    """The simulated cell. ``model``/``data`` are public for the controller, renderer and tests.

    ``objects`` adds the user's :class:`~skillseq.sim.scene.CellObject` s (primitives, MJCF bodies or bare
    frames) to the cap and the peg; :attr:`object_names` lists everything :meth:`object_pose` reads.
    """

    def __init__(self, layout: CellLayout = DEFAULT_LAYOUT, objects: tuple[CellObject, ...] = ()):
        self.layout = layout
        self.user_objects = {item.name: item for item in objects}
        # own copy: reset() tints the defect mark through geom_rgba, which lives in the model
        self.model: mujoco.MjModel = copy.copy(build_model(layout, tuple(objects)))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.arm_qpos = np.array([m.jnt_qposadr[m.joint(n).id] for n in ARM_JOINTS])
        self.arm_dof = np.array([m.jnt_dofadr[m.joint(n).id] for n in ARM_JOINTS])
        self.finger_qpos = np.array([m.jnt_qposadr[m.joint(n).id] for n in FINGER_JOINTS])
        self.tcp_site = m.site("tcp").id
        self.gripper_actuator = m.actuator("gripper").id
        self.arm_actuators = np.array([m.actuator(n).id for n in ARM_JOINTS])
        free = ["cap", "peg"] + [item.name for item in objects if item.free]
        self.object_qpos = {name: m.jnt_qposadr[m.joint(name).id] for name in free}
        self.object_dof = {name: m.jnt_dofadr[m.joint(name).id] for name in free}
        self.object_body = {name: m.body(name).id for name in ["cap", "peg"] + [item.name for item in objects
                                                                               if item.has_body]}
        self.object_names: tuple[str, ...] = ("cap", "peg") + tuple(self.user_objects)
        self.mark_geom = m.geom("cap_mark").id
        self.initial: InitialState | None = None
        self.safety = SafetyMonitor(self.model, self.data)

    # -- episode --------------------------------------------------------------------------------

    def reset(self, initial: InitialState, settle: float = 0.0) -> None:
        """Put robot and objects in ``initial`` (zero velocities), then optionally let objects settle
        for ``settle`` s under gravity with the robot holding still (torques from ``hold``)."""
        mujoco.mj_resetData(self.model, self.data)
        d = self.data
        d.qpos[self.arm_qpos] = initial.robot_qpos
        d.qpos[self.finger_qpos] = initial.gripper_width / 2
        d.ctrl[self.gripper_actuator] = initial.gripper_width
        starts = [("cap", initial.cap_pose), ("peg", initial.peg_pose)]
        starts += [(item.name, item.pose) for item in self.user_objects.values() if item.free]
        for name, pose in starts:
            a = self.object_qpos[name]
            d.qpos[a:a + 7] = pose
        self.model.geom_rgba[self.mark_geom] = DEFECT_MARK_RGBA if initial.defective else GOOD_MARK_RGBA
        self.initial = initial
        mujoco.mj_forward(self.model, d)
        self.safety.clear()

    @property
    def time(self) -> float:
        return float(self.data.time)

    # -- ground-truth readouts ------------------------------------------------------------------

    def tcp_pose(self) -> np.ndarray:
        """World pose (7,) of the TCP site (z out of the hand between the fingers, y the closing axis)."""
        d = self.data
        q = d.site_xquat[self.tcp_site]
        return np.concatenate([d.site_xpos[self.tcp_site], q if q[0] >= 0 else -q])

    def gripper_width(self) -> float:
        """Finger opening in m (sum of the two finger travels), 0 … 0.08."""
        return float(self.data.qpos[self.finger_qpos].sum())

    def robot_state(self) -> np.ndarray:
        """``[x, y, z, qw, qx, qy, qz, gripper_width]`` (8,) of the TCP."""
        return np.concatenate([self.tcp_pose(), [self.gripper_width()]])

    def object_pose(self, name: str) -> np.ndarray:
        """World pose (7,) of object ``name`` (one of :attr:`object_names`), quaternion with w ≥ 0."""
        if name in self.object_qpos:
            a = self.object_qpos[name]
            pose = self.data.qpos[a:a + 7].copy()
        elif name in self.user_objects:  # fixed: where the model put it
            pose = np.array(self.user_objects[name].pose)
        else:
            raise SimError(f"unknown object '{name}'; the cell holds {', '.join(self.object_names)}")
        pose[3:] /= np.linalg.norm(pose[3:])
        if pose[3] < 0:
            pose[3:] *= -1
        return pose

    def object_velocity(self, name: str) -> np.ndarray:
        """Linear (world) and angular (local) velocity (6,) of object ``name``."""
        a = self.object_dof[name]
        return self.data.qvel[a:a + 6].copy()

    def contacts_between(self, body_a: str, body_b: str) -> list[int]:
        """Indices of active contacts between two bodies (by body name; 'world' for static geoms)."""
        m, d = self.model, self.data
        ia, ib = m.body(body_a).id, m.body(body_b).id
        found = []
        for i in range(d.ncon):
            b1, b2 = m.geom_bodyid[d.contact[i].geom1], m.geom_bodyid[d.contact[i].geom2]
            if {b1, b2} == {ia, ib}:
                found.append(i)
        return found

    def finger_contacts(self, name: str) -> tuple[bool, bool]:
        """Whether the left and the right finger touch object ``name``."""
        return (bool(self.contacts_between("left_finger", name)), bool(self.contacts_between("right_finger", name)))
