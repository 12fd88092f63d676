"""A Franka robot (Panda or FR3) as a :class:`skillseq.execution.Environment`, over franky-control.

    from skillseq.robots.franky import FrankyEnvironment
    env = FrankyEnvironment.connect("172.16.0.2", pose_source=camera.object_poses)
    state = env.observe()                         # State: robot (8,), objects {name: (7,)}
    result = env.track(reference)                 # follows a skillseq.execution.Reference
    demo = record_demonstration(env, duration=8)  # skillseq.robots.recording, kinesthetic teaching

Needs the ``franka`` extra (``pip install 'skillseq[franka]'``: franky-control, which bundles libfranka);
franky is imported only when an environment connects or moves, so this module imports without it.

**Frames and conventions.** franky's poses are ``Affine`` objects (translation in metres, quaternion
in (x, y, z, w) order, the ROS convention); skillseq's are 7-vectors ``[x, y, z, qw, qx, qy, qz]``.
:func:`pose_from_affine` and :func:`affine_from_pose` convert at this border with
:func:`skillseq.geometry.quaternion.from_xyzw` / :func:`~skillseq.geometry.quaternion.to_xyzw`, and
nowhere else. The robot reports the end-effector pose ``O_T_EE`` in its base frame O; ``base_pose``
(world pose of O, default identity) maps it to skillseq's world frame:
``x_world = base ∘ O_T_EE``. The end-effector frame EE is the one configured on the robot (Desk's
end-effector settings or ``Robot.set_ee``): that point is the TCP skillseq's skills move. The 8th
element of a robot state is the gripper opening (distance between the fingers, metres).

**Object poses** come from a user-supplied *pose source*: a callable with no arguments returning
``{name: pose}`` with each pose a 7-vector ``[x, y, z, qw, qx, qy, qz]`` in the world frame (w-first!
convert ROS/OpenCV quaternions with ``quaternion.from_xyzw``), e.g. a camera pipeline's latest
estimates. It is called once per :meth:`FrankyEnvironment.observe` (so once per recorded sample) and
must return the same names every time.

**Tracking.** :meth:`FrankyEnvironment.track` follows a reference ``(T, 8)`` sampled every ``dt``:

* ``mode="waypoints"`` (default): one ``CartesianWaypointMotion`` through the samples (a waypoint about
  every ``waypoint_period`` seconds of the reference's timeline, and the last), each with the reference's
  velocity there (:func:`reference_velocities`, from the states themselves) and the reference's time to it as
  minimum time — the robot's own motion generator and joint impedance controller, which never goes faster than
  the reference and slows down where the dynamics limits (scaled by ``dynamics_factor``) demand;
* ``mode="impedance"``: franky's client-side ``CartesianImpedanceTrackingMotion`` (torque control
  at 1 kHz) whose target is the reference interpolated on R³ × S³ at the robot's clock, with the
  reference twist as damping target — compliant, for contact-rich skills; expect a steady-state error of
  (joint friction)/(stiffness), millimetres at 1000 N/m.

**Speed limits.** A reference faster somewhere than ``ControllerOptions.speed_limits`` (default
:data:`DEFAULT_SPEED_LIMITS`, 0.5 m/s and 1.0 rad/s of the TCP) is followed more slowly there along the same
samples: segment ``k`` takes ``g_k·dt`` (:func:`skillseq.planning.timing.time_scaling`), so sample ``k`` is due
at ``dt·Σ_{j<k} g_j``, and the velocities sent (waypoint velocities, impedance target twists) are those of the
time-scaled reference (:mod:`skillseq.robots.timeline`). A reference within the limits is followed exactly as
without them.

The states reported are the robot's at the reference instants of its clock: each is interpolated (on
R³ × S³) between the two reads around the instant, each read taking pose and robot time from one state
snapshot (:func:`skillseq.robots.timeline.state_at`). A client descheduled for a while on a busy machine thus
does not report the robot's later pose as the pose at the instant (which would add speed × delay,
centimetres, of apparent tracking error).

The gripper follows the reference's 8th column: whenever it differs from the last commanded opening by
more than ``GripperOptions.tolerance`` (and no gripper command is running) a ``grasp`` (closing) or
``move`` (opening) is sent asynchronously; at the reference's end its last opening is commanded and
waited for.

**Closed loop.** ``track(reference, until=n)`` (what :func:`skillseq.execution.execute` calls with
``replan=ReplanOptions(...)``) measures the first ``n`` instants and returns while the robot is on its way to
sample ``n``: the motion keeps running (the waypoint motion towards the rest of the reference, the impedance
target at sample ``n``) and a running gripper command is carried over. The next ``track`` call's motion takes
over seamlessly (franky queues a new motion of the same control type behind the running one), so the robot
does not stop between two references; :meth:`~FrankyEnvironment.move_to` and
:meth:`~FrankyEnvironment.guiding` stop a motion left running first. Without a next call, a waypoint motion
runs to the end of its reference and an impedance motion holds sample ``n``.

**Errors.** Every exception franky raises in a robot call becomes a :class:`skillseq.errors.MotionError`
(gripper calls: :class:`~skillseq.errors.GripperError`) whose message names the call, the franky
exception's type and its text, e.g. ``track (CartesianWaypointMotion): ControlException: libfranka: Move
command aborted: motion aborted by reflex! ["cartesian_reflex"]``. After a reflex, :meth:`FrankyEnvironment.recover`
runs the robot's automatic error recovery.

Why one file of more than 400 lines: it is one adapter, the :class:`skillseq.execution.Environment` protocol
over franky, whose methods share the connection, the conventions at the border and the error mapping described
above; recording lives in :mod:`skillseq.robots.recording`, the timing of a reference on the robot's clock (no
franky in it) in :mod:`skillseq.robots.timeline`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from skillseq import validation
from skillseq.errors import GripperError, InvalidInput, MotionError, RobotError
from skillseq.execution import Reference, TrackResult
from skillseq.geometry import frames, manifold, quaternion
from skillseq.planning.timing import SpeedLimits
from skillseq.robots.timeline import Timeline, reference_velocities, state_at
from skillseq.state import State

EXTRA_HINT = "skillseq.robots.franky needs franky-control: pip install 'skillseq[franka]'"

PoseSource = Callable[[], Mapping[str, Any]]
"""A callable returning ``{object name: [x, y, z, qw, qx, qy, qz]}`` in the world frame."""

CONTROLLERS = ("waypoints", "impedance")
GUIDING_MODES = ("zero_torque", "robot", "none")

#: Metres: the reference's last opening is always commanded unless the last command is this close to it.
FINAL_GRIPPER_TOLERANCE = 5e-4

PANDA_CARTESIAN_LIMITS = SpeedLimits(linear=1.7, angular=2.5)
"""The Panda's Cartesian speed limits (m/s, rad/s of the end effector) that libfranka and franky's motion
generators enforce: a reference faster than these cannot be followed at its pace at all."""

DEFAULT_SPEED_LIMITS = SpeedLimits(linear=0.5, angular=1.0)
"""The TCP speeds :meth:`FrankyEnvironment.track` follows references at most by default (``ControllerOptions.
speed_limits``), well below :data:`PANDA_CARTESIAN_LIMITS`: as in the simulated cell, because a Cartesian limit
does not keep the joints within theirs near the wrist's and shoulder's aligned configurations, where a real
robot stops with a joint-velocity reflex, and because a learned reference that starts far from where its
demonstrations started asks for a leap (docs/real-robot.md, §6 "Speed limits")."""


def import_franky():
    """The ``franky`` module, or one ``ModuleNotFoundError`` line naming the extra to install."""
    try:
        import franky
    except ImportError as exc:
        raise ModuleNotFoundError(f"{EXTRA_HINT} ({exc})", name="franky") from None
    return franky


# ----------------------------------------------------------------------------------------------- conversions

def pose_from_affine(affine: Any) -> np.ndarray:
    """skillseq pose ``(7,)`` ``[x, y, z, qw, qx, qy, qz]`` (``qw ≥ 0``) of a franky ``Affine``.

    franky's ``Affine.quaternion`` is (x, y, z, w); the sign is chosen with ``qw ≥ 0`` (q and −q are the
    same rotation).
    """
    q = quaternion.normalize(quaternion.from_xyzw(np.asarray(affine.quaternion, dtype=float).reshape(4)))
    q = -q if q[0] < 0 else q
    return np.concatenate([np.asarray(affine.translation, dtype=float).reshape(3), q])


def affine_from_pose(pose: np.ndarray) -> Any:
    """franky ``Affine`` of a skillseq pose ``(7,)`` (or the pose part of a robot state ``(8,)``)."""
    pose = np.asarray(pose, dtype=float)
    return import_franky().Affine(pose[:3], quaternion.to_xyzw(pose[3:7]))


def twist_from_tangent(pose: np.ndarray, velocity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World-frame linear and angular velocity ``(3,), (3,)`` of a tangent velocity at ``pose``.

    skillseq velocities are left-trivialized: ``q(t + h) ≈ q ⊗ Exp_e(h·v_q)`` and ``Exp_e`` rotates by
    twice the tangent's norm, so the body angular velocity is ``2 v_q`` and the world one (franky's
    ``Twist.angular``) is ``ω = 2 R(q) v_q``; the linear part ``v_p`` is already in the world frame.
    Shapes: pose ``(7,)`` or ``(8,)``, velocity ``(6,)`` or ``(7,)``.
    """
    pose = np.asarray(pose, dtype=float)
    velocity = np.asarray(velocity, dtype=float)
    return velocity[:3].copy(), 2.0 * quaternion.rotate(pose[3:7], velocity[3:6])


# --------------------------------------------------------------------------------------------------- options

@dataclass(frozen=True)
class ControllerOptions:
    """How :meth:`FrankyEnvironment.track` follows a reference.

    Attributes:
        mode: ``"waypoints"`` (robot's motion generator) or ``"impedance"`` (client-side Cartesian
            impedance); see the module docstring.
        speed_limits: a :class:`skillseq.planning.timing.SpeedLimits` (default :data:`DEFAULT_SPEED_LIMITS`,
            0.5 m/s and 1.0 rad/s) or None. A reference faster than these somewhere is followed more slowly
            there, along the same samples (:func:`skillseq.planning.timing.time_scaling`: segment ``k`` takes
            ``g_k·dt``; :mod:`skillseq.robots.timeline`); None follows every reference at its own pace.
        dynamics_factor: fraction (0, 1] of the robot's velocity/acceleration/jerk limits for the waypoint
            motion. Keep it at 1: the reference (time-scaled to ``speed_limits``) sets the pace; a waypoint
            whose velocity the scaled dynamics limits cannot reach makes the motion generator fall far behind
            (docs/real-robot.md has the measurement).
        max_speed, max_angular_speed: m/s and rad/s; a reference moving the TCP faster anywhere *after* time
            scaling is refused before the robot moves (with ``speed_limits`` at or below them: never).
        move_dynamics_factor: fraction of the limits for :meth:`FrankyEnvironment.move_to` (point-to-point).
        waypoint_period: seconds between two waypoints on the reference's (time-scaled) timeline: every
            ``round(period/dt)``-th sample of a reference followed at its own pace, closer in samples where
            ``speed_limits`` slow it (:meth:`skillseq.robots.timeline.Timeline.every`), and the last. The motion
            generator reaches each waypoint with the reference's velocity but zero acceleration, which costs time
            at every waypoint, so fewer waypoints lag less; between two it takes its own path, so waypoints far
            apart in time leave the reference in between (docs/real-robot.md).
        translational_stiffness, rotational_stiffness: N/m and Nm/rad of the impedance controller
            (critically damped).
        settle: seconds to hold the last reference sample after its end (impedance; waypoints always
            wait until the motion generator has reached the last waypoint).
        max_start_jump: metres; a reference whose first sample is farther from the TCP is refused.
        workspace: optional ``((x_min, y_min, z_min), (x_max, y_max, z_max))`` box in the world frame
            every reference position must lie in, checked before the robot moves.
        timeout: seconds of wall-clock time beyond the reference's duration after which tracking is
            abandoned (the robot is stopped and a MotionError raised).
    """

    mode: str = "waypoints"
    dynamics_factor: float = 1.0
    max_speed: float = 0.5
    max_angular_speed: float = 1.5
    move_dynamics_factor: float = 0.1
    waypoint_period: float = 0.1
    translational_stiffness: float = 1000.0
    rotational_stiffness: float = 50.0
    settle: float = 0.5
    max_start_jump: float = 0.05
    workspace: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    timeout: float = 30.0
    speed_limits: SpeedLimits | None = DEFAULT_SPEED_LIMITS

    def __post_init__(self) -> None:
        if self.mode not in CONTROLLERS:
            raise InvalidInput(f"ControllerOptions.mode: must be one of {CONTROLLERS}, got {self.mode!r}")
        if self.speed_limits is not None and not isinstance(self.speed_limits, SpeedLimits):
            raise InvalidInput(f"ControllerOptions.speed_limits: expected a skillseq.planning.timing.SpeedLimits or "
                               f"None, got {type(self.speed_limits).__name__}")
        for name in ("dynamics_factor", "move_dynamics_factor"):
            if not 0 < getattr(self, name) <= 1:
                raise InvalidInput(f"ControllerOptions.{name}: must be in (0, 1], got {getattr(self, name)!r}")
        for name in ("translational_stiffness", "rotational_stiffness", "max_start_jump", "timeout", "max_speed",
                     "max_angular_speed", "waypoint_period"):
            if not getattr(self, name) > 0:
                raise InvalidInput(f"ControllerOptions.{name}: must be positive, got {getattr(self, name)!r}")
        if not self.settle >= 0:
            raise InvalidInput(f"ControllerOptions.settle: must be a non-negative number of seconds, got {self.settle!r}")
        if self.workspace is not None:
            box = np.asarray(self.workspace, dtype=float)
            if box.shape != (2, 3) or not np.all(box[0] < box[1]):
                raise InvalidInput(f"ControllerOptions.workspace: expected ((x_min, y_min, z_min), (x_max, y_max, "
                                   f"z_max)) with min < max, got {self.workspace!r}")


@dataclass(frozen=True)
class GripperOptions:
    """How the gripper follows the reference's opening column.

    Attributes:
        speed: m/s of gripper moves and grasps.
        force: N of a grasp.
        tolerance: metres; a new command is sent when the reference's opening differs from the last one
            commanded by more than this.
        epsilon: metres; a grasp counts as holding something when the fingers stop within this of the
            commanded width — or anywhere below it (the inner tolerance is the whole width).
    """

    speed: float = 0.05
    force: float = 20.0
    tolerance: float = 0.005
    epsilon: float = 0.005

    def __post_init__(self) -> None:
        for name in ("speed", "force", "tolerance", "epsilon"):
            if not getattr(self, name) > 0:
                raise InvalidInput(f"GripperOptions.{name}: must be positive, got {getattr(self, name)!r}")


# ------------------------------------------------------------------------------------------------------ errors

@contextmanager
def _robot_errors(what: str, error: type[RobotError] = MotionError) -> Iterator[None]:
    """Turn any exception franky raises inside the block into ``error`` carrying franky's message."""
    try:
        yield
    except RobotError:
        raise
    except Exception as exc:
        if not _is_franky_exception(exc):
            raise
        raise error(f"{what}: {type(exc).__name__}: {exc}") from exc


def _is_franky_exception(exc: BaseException) -> bool:
    """franky's own exception types, and the bare RuntimeError its bindings raise for C++ exceptions they do not
    translate (e.g. ``RuntimeError: Net Exception`` when the robot's connection breaks)."""
    module = type(exc).__module__ or ""
    return module == "franky" or module.startswith("franky.") or type(exc) is RuntimeError


def _is_preemption(exc: BaseException) -> bool:
    """libfranka reports a motion ended by ``Robot.stop`` or replaced by a newer one as a preemption."""
    return "preempted" in str(exc).lower()


# ------------------------------------------------------------------------------------------------ environment

class FrankyEnvironment:
    """A Franka arm and gripper behind ``observe``/``track`` (:class:`skillseq.execution.Environment`) and
    ``clock``/``guiding`` (:class:`skillseq.robots.recording.Recordable`).

    Args:
        robot: a connected ``franky.Robot`` (see :meth:`connect`).
        gripper: a connected ``franky.Gripper``, or None for an arm without one (the state's 8th element is
            then ``no_gripper_width``).
        pose_source: callable returning the world poses of the objects (module docstring); None: no objects.
        controller, gripper_options: :class:`ControllerOptions`, :class:`GripperOptions`.
        base_pose: world pose ``(7,)`` of the robot base frame O (default identity).
        no_gripper_width: the opening reported without a gripper (metres).
    """

    def __init__(self, robot: Any, gripper: Any = None, pose_source: PoseSource | None = None, *,
                 controller: ControllerOptions = ControllerOptions(), gripper_options: GripperOptions = GripperOptions(),
                 base_pose: np.ndarray | None = None, no_gripper_width: float = 0.0) -> None:
        self.robot = robot
        self.gripper = gripper
        self.pose_source = pose_source
        self.controller = controller
        self.gripper_options = gripper_options
        self.base_pose = (frames.IDENTITY_POSE.copy() if base_pose is None
                          else validation.object_poses(base_pose, "base_pose", ndim=1))
        self.no_gripper_width = float(no_gripper_width)
        self._gripper_target: float | None = None
        self._running: str | None = None      # the controller mode of a motion left running by track(until=...)
        self._pending: tuple | None = None    # a gripper command it left running, and its event
        self._resume: tuple | None = None     # waypoints: when its sample `until` is due, its last read, its end

    @classmethod
    def connect(cls, hostname: str, pose_source: PoseSource | None = None, *, gripper: bool = True,
                realtime: bool = True, controller: ControllerOptions = ControllerOptions(),
                gripper_options: GripperOptions = GripperOptions(), base_pose: np.ndarray | None = None,
                collision_thresholds: tuple[float, float] | None = None) -> FrankyEnvironment:
        """Connect to the robot's FCI at ``hostname`` (and its gripper).

        Args:
            realtime: require a realtime kernel (libfranka's default, right for a real robot); False for a
                simulator such as franky-sim on an ordinary kernel.
            collision_thresholds: ``(torque Nm, force N)`` of the robot's collision reflexes; None keeps
                franky's defaults (20 Nm, 30 N).
        Raises:
            MotionError / GripperError: connection refused, wrong libfranka version, no realtime kernel, ...
        """
        franky = import_franky()
        config = franky.RealtimeConfig.Enforce if realtime else franky.RealtimeConfig.Ignore
        with _robot_errors(f"connecting to the robot at {hostname}"):
            robot = franky.Robot(hostname, realtime_config=config)
            if collision_thresholds is not None:
                robot.set_collision_behavior(*collision_thresholds)
        hand = None
        if gripper:
            with _robot_errors(f"connecting to the gripper at {hostname}", GripperError):
                hand = franky.Gripper(hostname)
        return cls(robot, hand, pose_source, controller=controller, gripper_options=gripper_options, base_pose=base_pose)

    @property
    def speed_limits(self) -> SpeedLimits | None:
        """``ControllerOptions.speed_limits``: references faster than these are followed more slowly (so
        :func:`skillseq.execution.execute` does not warn about them)."""
        return self.controller.speed_limits

    # -- observation ------------------------------------------------------------------------------------------

    def clock(self) -> float:
        """The robot's time in seconds (advances with the robot's 1 kHz control clock)."""
        with _robot_errors("reading the robot time"):
            return float(self.robot.state.time.to_sec())

    def tcp_pose(self) -> np.ndarray:
        """World pose ``(7,)`` of the end effector: ``base ∘ O_T_EE``."""
        with _robot_errors("reading the robot pose"):
            affine = self.robot.current_pose.end_effector_pose
        return frames.compose(self.base_pose, pose_from_affine(affine))

    def gripper_width(self) -> float:
        """Current finger opening in metres (``no_gripper_width`` without a gripper)."""
        if self.gripper is None:
            return self.no_gripper_width
        with _robot_errors("reading the gripper width", GripperError):
            return float(self.gripper.width)

    def robot_state(self) -> np.ndarray:
        """``[x, y, z, qw, qx, qy, qz, gripper]`` (8,) in the world frame."""
        return np.concatenate([self.tcp_pose(), [self.gripper_width()]])

    def _timed_state(self) -> tuple[float, np.ndarray]:
        """The robot's time (s) and state ``(8,)``: pose and time from one snapshot of the robot state."""
        with _robot_errors("reading the robot state"):
            snapshot = self.robot.state
            seconds, affine = float(snapshot.time.to_sec()), snapshot.O_T_EE
        return seconds, np.concatenate([frames.compose(self.base_pose, pose_from_affine(affine)),
                                        [self.gripper_width()]])

    def object_poses(self) -> dict[str, np.ndarray]:
        """``{name: (7,)}`` from the pose source, validated (empty without one)."""
        if self.pose_source is None:
            return {}
        poses = self.pose_source()
        if not isinstance(poses, Mapping):
            raise InvalidInput(f"pose_source: must return a mapping {{name: [x, y, z, qw, qx, qy, qz]}}, got "
                               f"{type(poses).__name__}")
        return {str(name): validation.object_poses(pose, f"pose_source()['{name}']", ndim=1)
                for name, pose in poses.items()}

    def observe(self) -> State:
        """The system state: robot state (8,) and the pose source's object poses."""
        return State(robot=self.robot_state(), objects=self.object_poses())

    # -- tracking ---------------------------------------------------------------------------------------------

    def track(self, reference: Reference, until: int | None = None) -> TrackResult:
        """Follow ``reference`` (poses ``(T, 8)`` every ``dt`` s) with the configured controller: to its end, or
        (``until=n``, closed-loop execution) for its first ``n`` intervals, returning with the robot on its way to
        sample ``n`` where the next reference, which starts with that sample, takes over (module docstring).

        Returns:
            ``TrackResult`` with ``states (T, 8)`` (``(n, 8)`` with ``until``): the robot states measured when the
            robot's clock reached each reference instant (``states[0]`` just before moving), and ``info``:
            ``errors`` position errors ‖p_ref − p‖ in m at those instants, ``orientation_errors`` rad,
            ``max_error``, ``final_robot (8,)`` the state once the motion has ended (with ``until``: when the call
            returns), ``final_error`` its distance (m) to the last reference position (with ``until``: to sample
            ``n``), ``duration`` seconds of robot time, ``controller``, ``gripper`` (list of ``(sample, command,
            width, result)``; a command still running from the previous ``until`` call comes first, its sample
            counted from this reference's start, so ≤ 0), ``dt``, ``durations`` ``(T−1,)`` the seconds given to
            each segment, ``g_k·dt`` (``dt`` unless ``speed_limits`` slowed it; with ``until=n`` the first ``n``,
            the last one the segment the robot is on when the call returns). The instants are those of the
            time-scaled reference: sample ``k`` at ``dt·Σ_{j<k} g_j`` after sample 0.
        Raises:
            InvalidInput: malformed reference or ``until``, a start farther than ``max_start_jump`` from the TCP,
                positions outside ``workspace``, openings outside ``[0, max_width]``.
            MotionError / GripperError: what the robot reported (reflexes, rejected commands, ...).
        """
        poses, velocities, timeline = self._checked_reference(reference)
        if until is not None and (isinstance(until, (bool, np.bool_)) or not isinstance(until, (int, np.integer))
                                  or not 1 <= until <= len(poses)):
            raise InvalidInput(f"until: expected an integer in 1..{len(poses)} (samples of the reference), "
                               f"got {until!r}")
        count = len(poses) if until is None else int(until)
        if self._running is not None and self._running != self.controller.mode:
            self._end_running()               # franky cannot hand a pose motion over to a torque motion
        resume, self._resume = (self._resume if self._running == "waypoints" else None), None
        future, events = None, []
        if self._pending is not None:
            (future, event), self._pending = self._pending, None
            events.append(event)
        else:
            self._gripper_target = None
        self._running = None
        if self.controller.mode == "waypoints":
            measured, duration, future = self._track_waypoints(poses, velocities, timeline, count, future, events,
                                                               resume)
        else:
            measured, duration, future = self._track_impedance(poses, velocities, timeline, count, future, events)
        if count < len(poses):
            self._running = self.controller.mode
            if future is not None:
                k, command, width, result = events[-1]
                self._pending = (future, (k - count, command, width, result))
        else:
            self._finish_gripper(poses, future, events)
        final = self.robot_state()
        errors = np.linalg.norm(measured[:, :3] - poses[:count, :3], axis=1)
        info = {"errors": errors, "orientation_errors": manifold.orientation_angle(measured[:, :7], poses[:count, :7]),
                "max_error": float(errors.max()), "final_robot": final,
                "final_error": float(np.linalg.norm(final[:3] - poses[min(count, len(poses) - 1), :3])),
                "duration": duration, "controller": self.controller.mode, "gripper": events, "dt": timeline.dt,
                "durations": timeline.durations[:count]}
        return TrackResult(states=measured, info=info)

    def _end_running(self) -> None:
        """Stop a motion that ``track(until=...)`` left running (before a motion of another kind)."""
        if self._running is not None:
            self._running = None
            with _robot_errors("stopping the motion left running by track(until=...)"):
                self._stop_motion()

    def move_to(self, target: np.ndarray) -> np.ndarray:
        """Move the TCP to a world pose ``(7,)`` (or robot state ``(8,)``, also setting the gripper) with one
        ``CartesianMotion`` and wait until it is reached; returns the robot state reached."""
        franky = import_franky()
        target = np.asarray(target, dtype=float)
        if target.shape not in ((7,), (8,)):
            raise InvalidInput(f"move_to: expected a pose (7,) or robot state (8,), got shape {target.shape}")
        checked = (validation.robot_states(target, "move_to target", ndim=1) if target.shape == (8,)
                   else validation.object_poses(target, "move_to target", ndim=1))
        self._check_workspace(checked[None, :3], "move_to target")
        with_gripper = checked.shape == (8,) and self.gripper is not None
        if with_gripper:
            self._check_openings(checked[7:8])
        local, _ = self._base_frame_poses(checked[None, :7])
        self._end_running()
        with _robot_errors("move_to"):
            self.robot.move(franky.CartesianMotion(affine_from_pose(local[0]),
                                                   relative_dynamics_factor=self.controller.move_dynamics_factor))
        if with_gripper:
            future = self._gripper_command(float(checked[7]))
            self._gripper_result(future, "move_to")
        return self.robot_state()

    def _checked_reference(self, reference: Reference) -> tuple[np.ndarray, np.ndarray, Timeline]:
        poses = validation.robot_states(reference.states, "reference.states", ndim=2)
        dt = float(reference.dt)
        if not (np.isfinite(dt) and dt > 0):
            raise InvalidInput(f"reference.dt: must be a positive number of seconds, got {reference.dt!r}")
        timeline = Timeline.of(poses, dt, self.controller.speed_limits)
        velocities = reference_velocities(poses, dt if timeline.uniform else timeline.durations)
        speed = np.linalg.norm(velocities[:, :3], axis=1)
        angular_speed = 2.0 * np.linalg.norm(velocities[:, 3:6], axis=1)
        for name, values, limit, unit in (("max_speed", speed, self.controller.max_speed, "m/s"),
                                          ("max_angular_speed", angular_speed, self.controller.max_angular_speed,
                                           "rad/s")):
            if values.max() > limit:
                index = int(np.argmax(values))
                scaled = "" if self.controller.speed_limits is None else " after time scaling to speed_limits"
                raise InvalidInput(f"reference.states[{index}]: moves at {values[index]:.3f} {unit}{scaled}, faster "
                                   f"than ControllerOptions.{name} = {limit:g} {unit}")
        jump = float(np.linalg.norm(poses[0, :3] - self.tcp_pose()[:3]))
        if jump > self.controller.max_start_jump:
            raise InvalidInput(f"reference.states[0]: starts {jump * 100:.1f} cm from the TCP (limit "
                               f"{self.controller.max_start_jump * 100:.1f} cm, ControllerOptions.max_start_jump)")
        self._check_workspace(poses[:, :3], "reference.states")
        if self.gripper is not None:
            self._check_openings(poses[:, 7])
        return poses, velocities, timeline

    def _base_frame_poses(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World poses ``(T, 7+)`` in the robot's base frame O, with quaternion signs continuous from the one the
        robot reports now, and the rotation matrix world → O (for twists).

        q and −q are the same orientation, but a motion generator interpolating quaternions may take a sign flip
        between two waypoints for a full turn (skillseq poses have qw ≥ 0, which flips sign wherever qw crosses 0,
        e.g. for a gripper pointing straight down).
        """
        to_base = frames.inverse(self.base_pose)
        local = poses[:, :7].copy()
        local[:] = frames.compose(to_base, poses[:, :7])
        with _robot_errors("reading the robot pose"):
            current = quaternion.from_xyzw(np.asarray(self.robot.current_pose.end_effector_pose.quaternion,
                                                      dtype=float).reshape(4))
        local[:, 3:7] = quaternion.make_continuous(np.vstack([current, local[:, 3:7]]))[1:]
        return local, quaternion.to_matrix(to_base[3:7])

    def _check_workspace(self, positions: np.ndarray, where: str) -> None:
        if self.controller.workspace is None:
            return
        low, high = np.asarray(self.controller.workspace, dtype=float)
        outside = np.flatnonzero(np.any((positions < low) | (positions > high), axis=1))
        if len(outside):
            index = int(outside[0])
            raise InvalidInput(f"{where}[{index}]: position {np.round(positions[index], 4).tolist()} m lies outside "
                               f"the workspace {self.controller.workspace} (ControllerOptions.workspace); "
                               f"{len(outside)} sample(s) outside")

    def _check_openings(self, openings: np.ndarray) -> None:
        with _robot_errors("reading the gripper's maximum width", GripperError):
            max_width = float(self.gripper.max_width)
        bad = np.flatnonzero((openings < 0) | (openings > max_width + 1e-9))
        if len(bad):
            index = int(bad[0])
            raise InvalidInput(f"reference.states[{index}, 7]: gripper opening {openings[index]:.4f} m outside "
                               f"[0, {max_width:.4f}] (the gripper's max_width)")

    def _wait_until(self, due: float, deadline: float) -> None:
        while (remaining := due - self.clock()) > 0:
            if time.perf_counter() > deadline:
                self._abort()
                raise MotionError(f"track: the robot clock stopped advancing (waited {self.controller.timeout:g} s "
                                  f"beyond the reference); is the robot (or simulator) still running?")
            time.sleep(min(remaining, 0.001))

    def _abort(self) -> None:
        try:
            self.robot.stop()
        except Exception as exc:    # already stopped or disconnected: the original error matters more
            if not _is_franky_exception(exc):
                raise

    def _track_waypoints(self, poses: np.ndarray, velocities: np.ndarray, timeline: Timeline, count: int,
                         future: Any, events: list, resume: tuple | None = None) -> tuple[np.ndarray, float, Any]:
        """One waypoint motion through the whole reference; the first ``count`` instants are measured, and
        with ``count < T`` the motion is left running (returns the measured states, the robot time and the
        running gripper command).

        Waypoint ``k`` is reached ``timeline.instant(k)`` after the start: its minimum time is the difference of
        the whole milliseconds of the instants, so the rounding does not add up along a long reference.

        ``resume``: what the previous ``track(until=...)`` left, ``(due, read, end)``: the robot time its sample
        ``until`` (this reference's first) was due, its last timed read, and when its motion ends. While that
        motion still runs, the robot has been following it, so this reference's timeline starts at ``due``, not
        when this call came (the replanning latency, or a stall of the client, does not shift the samples
        against the robot), and the first waypoint's minimum time is shortened by the lateness (lengthened when
        the call came before ``due``)."""
        franky = import_franky()
        local, rotation = self._base_frame_poses(poses)
        now = self._timed_state()
        start = now[0]
        reads = [now]
        if resume is not None and start <= resume[2]:
            start, reads = resume[0], [resume[1], now]
        late = now[0] - start
        waypoints = []
        previous = 0
        for k in timeline.every(self.controller.waypoint_period):
            linear, angular = twist_from_tangent(poses[k], velocities[k])
            state = franky.CartesianState(franky.RobotPose(affine_from_pose(local[k])),
                                          franky.RobotVelocity(franky.Twist(rotation @ linear, rotation @ angular)))
            if previous == 0:
                milliseconds = round((timeline.instant(k) - late) * 1000)
            else:
                milliseconds = round(timeline.instant(k) * 1000) - round(timeline.instant(previous) * 1000)
            minimum_time = franky.Duration(max(1, int(milliseconds)))
            waypoints.append(franky.CartesianWaypoint(state, minimum_time=minimum_time))
            previous = k
        measured = np.empty((count, poses.shape[1]))
        measured[0] = now[1]
        if not waypoints:
            return measured, 0.0, future
        deadline = time.perf_counter() + max(-late, 0.0) + timeline.instant(count - 1) + self.controller.timeout
        with _robot_errors("track (CartesianWaypointMotion)"):
            self.robot.move(franky.CartesianWaypointMotion(waypoints,
                                                           relative_dynamics_factor=self.controller.dynamics_factor),
                            asynchronous=True)
            if late < 0:                    # called before sample 0 was due: the robot is still on its way to it
                self._wait_until(start, deadline)
                reads.append(self._timed_state())
            measured[0] = state_at(reads, start)
            future = self._follow_gripper(poses, 0, future, events)
            for k in range(1, count):
                due = start + timeline.instant(k)
                self._wait_until(due, deadline)
                reads.append(self._timed_state())
                measured[k] = state_at(reads, due)
                future = self._follow_gripper(poses, k, future, events)
                self.robot.poll_motion()     # raises the motion's error (reflex, rejection) as soon as it happens
            while count == len(poses) and not self.robot.join_motion(0.05):
                if time.perf_counter() > deadline:
                    self._abort()
                    raise MotionError(f"track: the waypoint motion did not finish {self.controller.timeout:g} s after "
                                      f"the reference's end")
        if count < len(poses):
            self._resume = (start + timeline.instant(count), reads[-1], start + timeline.instant(len(poses) - 1))
        return measured, self.clock() - start, future

    def _track_impedance(self, poses: np.ndarray, velocities: np.ndarray, timeline: Timeline, count: int,
                         future: Any, events: list) -> tuple[np.ndarray, float, Any]:
        """Stream the reference to an impedance tracking motion; the first ``count`` instants are measured, and
        with ``count < T`` the motion is left running with sample ``count`` as its target. The target at robot
        time ``t`` after the start is the reference at the fractional sample ``timeline.sample(t)``."""
        franky = import_franky()
        local, rotation = self._base_frame_poses(poses)

        def reference_at(s: float):
            """Reference at fractional sample s: geodesic interpolation between the two samples around it."""
            k = min(int(np.floor(s)), len(poses) - 1)
            if k + 1 < len(poses):
                pose = manifold.exp(local[k], (s - k) * manifold.log(local[k], local[k + 1]))
                linear, angular = twist_from_tangent(poses[k], velocities[k])
            else:
                pose, linear, angular = local[k], np.zeros(3), np.zeros(3)
            return franky.CartesianReference(target=affine_from_pose(pose),
                                             target_twist=franky.Twist(rotation @ linear, rotation @ angular))

        motion = franky.CartesianImpedanceTrackingMotion(
            translational_stiffness=self.controller.translational_stiffness,
            rotational_stiffness=self.controller.rotational_stiffness)
        measured = np.empty((count, poses.shape[1]))
        reads = [self._timed_state()]
        measured[0] = reads[0][1]
        whole = count == len(poses)
        end = timeline.instant(count - 1) + (self.controller.settle if whole else 0.0)
        deadline = time.perf_counter() + end + self.controller.timeout
        with _robot_errors("track (CartesianImpedanceTrackingMotion)"):
            motion.set_reference(reference_at(0.0))
            self.robot.move(motion, asynchronous=True)
            start = self.clock()
            future = self._follow_gripper(poses, 0, future, events)
            k = 1
            while True:
                reads.append(self._timed_state())
                elapsed = reads[-1][0] - start
                while k < count and elapsed >= timeline.instant(k):
                    measured[k] = state_at(reads, start + timeline.instant(k))
                    future = self._follow_gripper(poses, k, future, events)
                    k += 1
                if elapsed >= end:
                    break
                if time.perf_counter() > deadline:
                    self._abort()
                    raise MotionError("track: the robot clock stopped advancing during impedance tracking")
                motion.set_reference(reference_at(timeline.sample(elapsed)))
                self.robot.poll_motion()
                time.sleep(0.001)
            if whole:
                self._stop_motion()
            else:                               # on its way to sample `count`, where the next reference starts
                motion.set_reference(reference_at(float(count)))
        return measured, self.clock() - start, future

    def _stop_motion(self) -> None:
        """Stop a running motion and wait for it to end; a preemption is the expected outcome, not an error."""
        self.robot.stop()
        try:
            self.robot.join_motion(self.controller.timeout)
        except Exception as exc:
            if not (_is_franky_exception(exc) and _is_preemption(exc)):
                raise

    # -- gripper ----------------------------------------------------------------------------------------------

    def _gripper_command(self, width: float) -> Any:
        """Send one asynchronous gripper command towards ``width`` (grasp when closing, move when opening)."""
        options = self.gripper_options
        current = self._gripper_target if self._gripper_target is not None else self.gripper_width()
        with _robot_errors(f"gripper command to {width:.4f} m", GripperError):
            if width < current:
                future = ("grasp", width, self.gripper.grasp_async(width, options.speed, options.force,
                                                                   epsilon_inner=max(width, options.epsilon),
                                                                   epsilon_outer=options.epsilon))
            else:
                future = ("move", width, self.gripper.move_async(width, options.speed))
        self._gripper_target = width
        return future

    def _gripper_result(self, future: Any, where: str) -> bool:
        command, width, handle = future
        with _robot_errors(f"{where}: gripper {command} to {width:.4f} m", GripperError):
            success = bool(handle.get())
        if command == "move" and not success:
            raise GripperError(f"{where}: gripper move to {width:.4f} m failed (the gripper reported no success)")
        return success

    def _follow_gripper(self, poses: np.ndarray, k: int, future: Any, events: list,
                        tolerance: float | None = None) -> Any:
        if self.gripper is None:
            return None
        if future is not None:
            if not future[2].wait(0.0):
                return future
            events[-1] = events[-1][:3] + (self._gripper_result(future, f"track sample {events[-1][0]}"),)
            future = None
        current = self._gripper_target if self._gripper_target is not None else self.gripper_width()
        desired = float(poses[k, 7])
        if abs(desired - current) <= (self.gripper_options.tolerance if tolerance is None else tolerance):
            return None
        future = self._gripper_command(desired)
        events.append((k, future[0], desired, None))
        return future

    def _finish_gripper(self, poses: np.ndarray, future: Any, events: list) -> None:
        """Wait for the running gripper command, then send (and wait for) the last opening if still off."""
        if self.gripper is None:
            return
        if future is not None:
            events[-1] = events[-1][:3] + (self._gripper_result(future, f"track sample {events[-1][0]}"),)
        future = self._follow_gripper(poses, len(poses) - 1, None, events, tolerance=FINAL_GRIPPER_TOLERANCE)
        if future is not None:
            events[-1] = events[-1][:3] + (self._gripper_result(future, "track end"),)

    # -- guiding, recovery ------------------------------------------------------------------------------------

    @contextmanager
    def guiding(self, mode: str = "zero_torque") -> Iterator[None]:
        """Make the arm movable by hand inside the block (:func:`skillseq.robots.recording.record_demonstration`).

        Modes:
            ``"zero_torque"``: a ``SimpleTorqueMotion`` commanding zero torque — libfranka adds gravity
            compensation, so the arm floats and follows a person's hand (mind the payload: a wrong load
            makes it sink or rise). Stopped when the block ends.
            ``"robot"``: the robot's own guiding mode, all six axes and the elbow unlocked
            (``set_guiding_mode``); the person holds the enabling buttons at the flange while guiding.
            Not implemented by franky-sim 1.0.4 (its server stops on the command).
            ``"none"``: sample only (the arm is moved some other way).
        """
        if mode not in GUIDING_MODES:
            raise InvalidInput(f"guiding: mode must be one of {GUIDING_MODES}, got {mode!r}")
        self._end_running()
        if mode == "none":
            yield
            return
        franky = import_franky()
        if mode == "robot":
            with _robot_errors("set_guiding_mode"):
                self.robot.set_guiding_mode([True] * 6, True)
            yield
            return
        with _robot_errors("guiding (zero-torque SimpleTorqueMotion)"):
            self.robot.move(franky.SimpleTorqueMotion(signal_timeout=None), asynchronous=True)
        try:
            yield
            with _robot_errors("guiding (zero-torque SimpleTorqueMotion)"):
                self.robot.poll_motion()
        finally:
            with _robot_errors("ending guiding"):
                self._stop_motion()

    def recover(self) -> bool:
        """Run the robot's automatic error recovery (after a reflex); True when it succeeded."""
        with _robot_errors("recover_from_errors"):
            return bool(self.robot.recover_from_errors())
