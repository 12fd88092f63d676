"""Torque-level task-space impedance control of the Panda's TCP, and tracking of 50 Hz references.

Control law (every physics step, 1 kHz), with ``q, q̇`` the arm joints (7), ``J`` the 6×7 Jacobian
of the TCP site (rows: linear, angular; world frame), ``M`` the 7×7 joint-space inertia (with rotor
armature), ``c`` the bias forces (gravity + Coriolis/centrifugal, MuJoCo's ``qfrc_bias``):

    e      = [p_d − p ;  rotvec(q_d ⊗ q*)]                      pose error (m, rad), world frame
    ė      = [v_d ; ω_d] − J q̇                                  velocity error
    Λ      = (J M⁻¹ Jᵀ)⁻¹                                       task-space inertia (6×6)
    F      = Λ (K e + D ė)                                      task-space impedance wrench
    τ_null = (I − Jᵀ J̄ᵀ) (K_n (q_rest − q) − D_n q̇),  J̄ = M⁻¹ Jᵀ Λ   posture term in the null space
    τ      = Jᵀ F + c + τ_null,   clipped to the Panda's limits (±87 N·m joints 1–4, ±12 joints 5–7)

Near a singular configuration (the shoulder's joints 1 and 3, or the wrist's 5 and 7, aligned) staying on a
path can take joint speeds far above the robot's limits for a modest TCP speed; a joint faster than
``speed_margin`` times its limit :data:`~skillseq.sim.scene.JOINT_SPEED_LIMITS` is braked by

    τ_j −= d_s · M_jj · (|q̇_j| − speed_margin · q̇_max,j) · sign(q̇_j)

(``d_s`` = ``speed_damping``, 1/s; ``M_jj`` the joint's own inertia), at the cost of tracking there. Then,
as libfranka does with a torque command, the commanded part ``τ − c`` changes by at most
:data:`TORQUE_RATE_LIMIT` (1000 N·m/s) from one step to the next (the first step after a reset of the cell
starts the loop unlimited).

``K = diag(k_p·I₃, k_r·I₃)`` and ``D = diag(d_p·I₃, d_r·I₃)`` act on the error *accelerations*
(1/s², 1/s), so the closed loop in free space is a decoupled critically damped 2nd-order system per
axis; in contact the robot is a spring of stiffness ``Λ K`` (≈ 400–1000 N/m in translation at the
default gains, since Λ ≈ 1–2.5 kg there). Defaults: ``k_p = k_r = 400 s⁻²`` (ω = 20 rad/s,
3.2 Hz), ``d = 2·ω = 40 s⁻¹`` (ζ = 1), ``K_n = 10 N·m/rad``, ``D_n = 2 N·m·s/rad``.

References come at 50 Hz (``dt = 0.02``): each physics step interpolates them (positions and the
gripper linearly, orientations by slerp) and uses the segment's velocity as feed-forward ``v_d, ω_d``; a
time-scaled reference gives each segment its own duration (:func:`track`'s ``durations``).

Gripper: the hand's width servo (``scene``) tracks an actuator target derived from the reference
width ``w_ref`` like the Franka hand's ``grasp(width, force)``: a reference below
:data:`GRASP_BELOW` is tracked with a squeeze offset of :data:`GRASP_SQUEEZE` so that, holding an
object at the width recorded in a demonstration, the fingers press with ≈ kp·squeeze = 30 N (the
servo's force limit is 40 N). Fully open (``w_ref`` ≥ GRASP_BELOW) is tracked exactly.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from skillseq.errors import SimError
from skillseq.geometry import manifold, quaternion
from skillseq.planning.timing import SpeedLimits
from skillseq.sim.cell import Cell
from skillseq.sim.scene import HOME_QPOS, JOINT_SPEED_LIMITS

REFERENCE_DT = 0.02  # s, 50 Hz as in the paper
TORQUE_LIMITS = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])  # N·m
TORQUE_RATE_LIMIT = 1000.0  # N·m/s per joint, the Panda's limit (libfranka rate-limits commands to it)
GRASP_BELOW = 0.075  # m: reference widths below this mean "grasping"
GRASP_SQUEEZE = 0.02  # m: servo target = reference − squeeze while grasping
GRIPPER_OPEN = 0.08  # m
REFERENCE_SPEED_LIMITS = SpeedLimits(linear=0.5, angular=1.0)
"""The TCP speeds (m/s, rad/s) the cell follows references at most (time-scaled where they ask for more,
:func:`skillseq.planning.timing.time_scaling`) and the demonstrator's scripts move at most: below the Panda's
Cartesian limits (1.7 m/s, 2.5 rad/s), which do not keep its joints within theirs near the wrist's
alignments (docs/simulation.md, "Speed limits")."""


@dataclass(frozen=True)
class ImpedanceGains:
    """Gains of :class:`ImpedanceController` (units in the module docstring)."""

    stiffness_position: float = 400.0     # k_p, 1/s²
    damping_position: float = 40.0        # d_p, 1/s
    stiffness_rotation: float = 400.0     # k_r, 1/s²
    damping_rotation: float = 40.0        # d_r, 1/s
    nullspace_stiffness: float = 10.0     # K_n, N·m/rad
    nullspace_damping: float = 2.0        # D_n, N·m·s/rad
    speed_margin: float = 0.7             # fraction of a joint's speed limit above which it is braked
    speed_damping: float = 50.0           # d_s, 1/s
    rest_posture: np.ndarray = field(default_factory=lambda: HOME_QPOS.copy())  # q_rest, rad (7,)


def rotation_vector(q_from: np.ndarray, q_to: np.ndarray) -> np.ndarray:
    """World-frame rotation vector ``r`` (3,) with ``Exp(r) ⊗ q_from = q_to`` (rad, shortest way)."""
    return 2.0 * manifold.quat_log(quaternion.multiply(q_to, quaternion.conjugate(q_from)))


def gripper_target(width_reference: float) -> float:
    """Servo target (m) for a reference finger opening ``width_reference`` (m); see module docstring."""
    w = float(np.clip(width_reference, 0.0, GRIPPER_OPEN))
    return w if w >= GRASP_BELOW else max(w - GRASP_SQUEEZE, 0.0)


class ImpedanceController:
    """Computes and applies joint torques that make the TCP follow a desired pose (module docstring).

    The inner loop runs at 1 kHz in Python, so it uses MuJoCo's C routines on preallocated buffers
    (``mj_jacSite``, ``mj_solveM`` with the factorized inertia of the last step, ``mju_*Quat``)
    instead of the batched numpy geometry of :mod:`skillseq.geometry`, which costs ~10× more per call
    on single quaternions. ``mj_solveM`` uses the full inertia, so the finger coupling is included.
    """

    def __init__(self, cell: Cell, gains: ImpedanceGains | None = None):
        self.cell = cell
        self.gains = gains or ImpedanceGains()
        nv = cell.model.nv
        dof = cell.arm_dof
        if not np.array_equal(dof, np.arange(dof[0], dof[0] + 7)):
            raise SimError("the arm's degrees of freedom are expected to be contiguous")
        self._dof = slice(int(dof[0]), int(dof[0]) + 7)
        self._qpos = slice(int(cell.arm_qpos[0]), int(cell.arm_qpos[0]) + 7)
        self._jac = np.zeros((6, nv))
        self._minv_jt = np.zeros((6, nv))
        self._error = np.zeros(6)
        self._q_err = np.zeros(4)
        self._q_conj = np.zeros(4)
        g = self.gains
        self._k = np.array([g.stiffness_position] * 3 + [g.stiffness_rotation] * 3)
        self._d = np.array([g.damping_position] * 3 + [g.damping_rotation] * 3)
        self._rest = np.asarray(g.rest_posture, dtype=float)
        self._eye6 = 1e-6 * np.eye(6)
        self._inertia = np.zeros((nv, nv))
        self._commanded: np.ndarray | None = None   # τ − c of the last step (torque rate limit)
        self._commanded_at = -np.inf

    def torques(self, pose_d: np.ndarray, twist_d: np.ndarray | None = None) -> np.ndarray:
        """Joint torques (7,) in N·m for desired TCP pose ``pose_d`` (7,) and twist ``twist_d`` (6,)
        = [v (m/s), ω (rad/s)] in the world frame (zero when None)."""
        cell, m, d, g = self.cell, self.cell.model, self.cell.data, self.gains
        jac, dof = self._jac, self._dof
        mujoco.mj_jacSite(m, d, jac[:3], jac[3:], cell.tcp_site)
        mujoco.mj_solveM(m, d, self._minv_jt, jac)                    # rows of (M⁻¹ Jᵀ)ᵀ, 6×nv
        j = jac[:, dof]
        qvel = d.qvel[dof]
        # pose error: position, and the world-frame rotation vector of q_d ⊗ q*
        err = self._error
        err[:3] = pose_d[:3] - d.site_xpos[cell.tcp_site]
        mujoco.mju_negQuat(self._q_conj, d.site_xquat[cell.tcp_site])
        mujoco.mju_mulQuat(self._q_err, pose_d[3:7], self._q_conj)
        if self._q_err[0] < 0:  # shortest way (double cover)
            self._q_err *= -1
        mujoco.mju_quat2Vel(err[3:], self._q_err, 1.0)
        velocity_error = -(jac @ d.qvel)
        if twist_d is not None:
            velocity_error += twist_d
        lam = np.linalg.inv(self._minv_jt @ jac.T + self._eye6)        # Λ = (J M⁻¹ Jᵀ)⁻¹
        wrench = lam @ (self._k * err + self._d * velocity_error)
        posture = g.nullspace_stiffness * (self._rest - d.qpos[self._qpos]) - g.nullspace_damping * qvel
        jbar_t = lam @ self._minv_jt[:, dof]                           # J̄ᵀ = Λ J M⁻¹ (6×7)
        tau = j.T @ (wrench - jbar_t @ posture) + posture + d.qfrc_bias[dof]
        excess = np.abs(qvel) - g.speed_margin * JOINT_SPEED_LIMITS
        if np.any(excess > 0):                                         # rare: near a singular configuration
            mujoco.mj_fullM(m, d, self._inertia)
            inertia = np.diag(self._inertia)[dof]
            tau -= g.speed_damping * inertia * np.maximum(excess, 0.0) * np.sign(qvel)
        return np.clip(tau, -TORQUE_LIMITS, TORQUE_LIMITS)

    def apply(self, pose_d: np.ndarray, twist_d: np.ndarray | None, width_reference: float) -> None:
        """Write arm torques and the gripper servo target into ``data.ctrl``."""
        d = self.cell.data
        tau = self.torques(pose_d, twist_d)
        bias = d.qfrc_bias[self._dof]
        if self._commanded is not None and d.time >= self._commanded_at:   # not the first step after a reset
            most = TORQUE_RATE_LIMIT * self.cell.model.opt.timestep
            tau = np.clip(np.clip(tau - bias, self._commanded - most, self._commanded + most) + bias,
                          -TORQUE_LIMITS, TORQUE_LIMITS)
        self._commanded, self._commanded_at = tau - bias, d.time
        d.ctrl[:7] = tau
        d.ctrl[self.cell.gripper_actuator] = gripper_target(width_reference)


@dataclass
class TrackLog:
    """What happened while tracking a reference (all at the reference's 50 Hz).

    ``robot`` (T, 8) measured TCP state at each reference instant, ``objects`` {name: (T, 7)} object
    poses, ``reference`` (T, 8) the reference, ``errors`` (T,) position error ‖p_d − p‖ in m,
    ``contacts`` {name: (T, 2) bool} whether the left/right finger touches the object. With a settle
    time the records end at the last reference instant; ``final_robot`` (8,) is the state after settling.
    """

    robot: np.ndarray
    objects: dict[str, np.ndarray]
    reference: np.ndarray
    errors: np.ndarray
    dt: float = REFERENCE_DT
    contacts: dict[str, np.ndarray] = field(default_factory=dict)
    final_robot: np.ndarray | None = None


StepHook = Callable[[Cell], None]


def reference_twists(reference: np.ndarray, dt: float | np.ndarray) -> np.ndarray:
    """Segment velocities (T, 6) = [v, ω] of a pose reference (T, ≥7) whose segments last ``dt`` s (a number, or
    (T−1,) one per segment): finite differences forward, the last sample at rest."""
    twists = np.zeros((len(reference), 6))
    if len(reference) > 1:
        seconds = np.broadcast_to(np.asarray(dt, dtype=float), (len(reference) - 1,))[:, None]
        twists[:-1, :3] = np.diff(reference[:, :3], axis=0) / seconds
        twists[:-1, 3:] = rotation_vector(reference[:-1, 3:7], reference[1:, 3:7]) / seconds
    return twists


def track(cell: Cell, controller: ImpedanceController, reference: np.ndarray, dt: float = REFERENCE_DT,
          hook: StepHook | None = None, settle: float = 0.0, until: int | None = None,
          durations: np.ndarray | None = None) -> TrackLog:
    """Track ``reference`` (T, 8) = [x, y, z, qw, qx, qy, qz, width] sampled every ``dt`` s.

    Between samples k and k+1 the desired pose is interpolated at every physics step; the state is
    recorded at each sample instant (the first record is the state before moving). ``durations`` (≥ T−1,)
    gives each segment its own length in seconds instead of ``dt`` (a time-scaled reference,
    :func:`skillseq.planning.timing.segment_durations`); the records stay one per sample. After the last
    sample the controller holds it for ``settle`` more seconds. ``hook(cell)`` runs after every
    physics step (video recording). ``until=n`` stops after the interval from sample n − 1 to sample n
    (n records, instants 0 … n − 1, no settling; the log's reference is the first n samples): the robot is
    then on its way to sample n, where the next reference takes over. Returns a :class:`TrackLog`.
    """
    reference = np.asarray(reference, dtype=float)
    reference = reference.copy()
    reference[:, 3:7] = quaternion.normalize(reference[:, 3:7])
    # align quaternion signs so that slerp goes the short way
    for k in range(1, len(reference)):
        if np.dot(reference[k, 3:7], reference[k - 1, 3:7]) < 0:
            reference[k, 3:7] *= -1
    m, d = cell.model, cell.data
    if durations is None:
        durations = np.full(max(len(reference) - 1, 0), dt)
    durations = np.asarray(durations, dtype=float)[:max(len(reference) - 1, 0)]
    if len(durations) != max(len(reference) - 1, 0) or not np.all(durations > 0):
        raise SimError(f"durations: expected {len(reference) - 1} positive seconds, got {np.shape(durations)}")
    steps = np.maximum(1, np.round(durations / m.opt.timestep).astype(int))
    twists = reference_twists(reference, steps * m.opt.timestep)
    robot, errors = [], []
    objects = {name: [] for name in cell.object_names}
    contacts = {name: [] for name in cell.object_body}

    def record(k: int) -> None:
        state = cell.robot_state()
        robot.append(state)
        for name, poses in objects.items():
            poses.append(cell.object_pose(name))
        for name, touches in contacts.items():
            touches.append(cell.finger_contacts(name))
        errors.append(float(np.linalg.norm(reference[k, :3] - state[:3])))

    for k in range(len(reference) if until is None else until):
        record(k)
        last = k == len(reference) - 1
        a = reference[k]
        if last:
            n_steps = int(round(settle / m.opt.timestep))
            poses = np.broadcast_to(a[:7], (n_steps, 7))
            widths = np.full(n_steps, a[7])
            twist = np.zeros(6)
        else:
            b = reference[k + 1]
            n_steps = int(steps[k])
            fractions = np.arange(1, n_steps + 1) / n_steps
            poses = np.concatenate([a[:3] + fractions[:, None] * (b[:3] - a[:3]),
                                    slerp(a[3:7], b[3:7], fractions)], axis=1)
            widths = a[7] + fractions * (b[7] - a[7])
            twist = twists[k]
        for i in range(n_steps):
            controller.apply(poses[i], twist, widths[i])
            mujoco.mj_step(m, d)
            cell.safety.step()
            if hook is not None:
                hook(cell)
    followed = reference if until is None else reference[:until]
    return TrackLog(np.array(robot), {name: np.array(poses) for name, poses in objects.items()}, followed,
                    np.array(errors), dt, contacts={name: np.array(touches) for name, touches in contacts.items()},
                    final_robot=cell.robot_state())


def slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray | float) -> np.ndarray:
    """Spherical linear interpolation between unit quaternions (4,) at fractions ``s`` (n,) or scalar
    in [0, 1]; returns (n, 4) or (4,)."""
    s_arr = np.atleast_1d(np.asarray(s, dtype=float))[:, None]
    dot = float(np.dot(q0, q1))
    if dot < 0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        out = q0 + s_arr * (q1 - q0)
        out /= np.linalg.norm(out, axis=1, keepdims=True)
    else:
        theta = np.arccos(dot)
        out = (np.sin((1 - s_arr) * theta) * q0 + np.sin(s_arr * theta) * q1) / np.sin(theta)
    return out if np.ndim(s) else out[0]
