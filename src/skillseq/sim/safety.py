"""What a real Panda would stop on, watched after every physics step: arm contacts, joint limits and joint
speeds.

Only the hand and the fingers may touch things: a contact between an arm link (links 1–7, their
convex-hull collision geoms) and anything outside the robot is a collision; a joint within
:data:`LIMIT_MARGIN` of its range is on its limit; a joint faster than its :data:`JOINT_SPEED_LIMITS` is over
its speed limit (the real robot's reflexes stop it on each). A :class:`SafetyMonitor` records each kind of
event once, with the time it began and how long it lasted, so that predicates can fail a skill
(:func:`skillseq.sim.predicates.safe_since`) with the cause named. It also keeps the largest |q̇_j| of every
joint and the time any joint spent over its limit (:attr:`SafetyMonitor.peak_joint_speed`,
:attr:`SafetyMonitor.over_speed_seconds`, reported in the main job's tables).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from skillseq.sim.scene import ARM_JOINTS, JOINT_SPEED_LIMITS

ARM_LINKS = tuple(f"link{i}" for i in range(1, 8))
ROBOT_BODIES = ("link0", *ARM_LINKS, "hand", "left_finger", "right_finger")
__all__ = ["ARM_LINKS", "JOINT_SPEED_LIMITS", "LIMIT_MARGIN", "ROBOT_BODIES", "SafetyEvent", "SafetyMonitor"]
LIMIT_MARGIN = 0.005
"""rad from either end of a joint's range that counts as riding the limit."""


@dataclass
class SafetyEvent:
    """One kind of unsafe event: ``what`` (e.g. ``'link5 touches container_wall_n'``), when it was first
    and last seen (simulated s), and for how long it lasted in all (s)."""

    what: str
    start: float
    last: float
    duration: float


class SafetyMonitor:
    """Watches a :class:`~skillseq.sim.cell.Cell` after every physics step (:meth:`step`)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData):
        self.model, self.data = model, data
        link_ids = {model.body(name).id for name in ARM_LINKS}
        robot_ids = {model.body(name).id for name in ROBOT_BODIES}
        body = model.geom_bodyid
        self._arm_geom = np.isin(body, list(link_ids))
        self._robot_geom = np.isin(body, list(robot_ids))
        joints = [model.joint(name).id for name in ARM_JOINTS]
        self._qpos = model.jnt_qposadr[joints]
        self._low = model.jnt_range[joints, 0] + LIMIT_MARGIN
        self._high = model.jnt_range[joints, 1] - LIMIT_MARGIN
        self._dof = model.jnt_dofadr[joints]
        self.clear()

    def clear(self) -> None:
        self.events: dict[str, SafetyEvent] = {}
        self.peak_joint_speed = np.zeros(len(ARM_JOINTS))
        """(7,) rad/s: the largest |q̇_j| of each arm joint since the last :meth:`clear`."""
        self.over_speed_seconds = 0.0
        """Simulated s since the last :meth:`clear` during which a joint exceeded :data:`JOINT_SPEED_LIMITS`."""

    @property
    def peak_speed_ratio(self) -> float:
        """max_j peak |q̇_j| / limit_j since the last :meth:`clear` (above 1: a real Panda would have stopped)."""
        return float(np.max(self.peak_joint_speed / JOINT_SPEED_LIMITS))

    def step(self) -> None:
        """Record the unsafe events of the current physics state (call after ``mj_step``)."""
        m, d = self.model, self.data
        dt = m.opt.timestep
        if d.ncon:
            g1, g2 = d.contact.geom1[:d.ncon], d.contact.geom2[:d.ncon]
            hits = (self._arm_geom[g1] & ~self._robot_geom[g2]) | (self._arm_geom[g2] & ~self._robot_geom[g1])
            for i in np.flatnonzero(hits):
                arm, other = (g1[i], g2[i]) if self._arm_geom[g1[i]] else (g2[i], g1[i])
                link = m.body(m.geom_bodyid[arm]).name
                name = m.geom(other).name or m.body(m.geom_bodyid[other]).name
                self._note(f"{link} touches {name}", d.time, dt)
        q = d.qpos[self._qpos]
        for j in np.flatnonzero((q < self._low) | (q > self._high)):
            self._note(f"{ARM_JOINTS[j]} on its limit", d.time, dt)
        speed = np.abs(d.qvel[self._dof])
        np.maximum(self.peak_joint_speed, speed, out=self.peak_joint_speed)
        over = speed > JOINT_SPEED_LIMITS
        if np.any(over):
            self.over_speed_seconds += dt
            for j in np.flatnonzero(over):
                self._note(f"{ARM_JOINTS[j]} over its speed limit", d.time, dt)

    def _note(self, what: str, time: float, dt: float) -> None:
        event = self.events.get(what)
        if event is None:
            self.events[what] = SafetyEvent(what, time, time, dt)
        else:
            event.last = time
            event.duration += dt

    def since(self, time: float) -> list[SafetyEvent]:
        """Events seen at or after simulated ``time``, earliest first."""
        return sorted((e for e in self.events.values() if e.last >= time - 1e-9), key=lambda e: e.start)
