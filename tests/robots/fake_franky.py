"""A small stand-in for the parts of franky-control's API that :mod:`skillseq.robots.franky` uses, following
franky's documentation (``_franky.pyi`` of franky-control 2.0): quaternions (x, y, z, w), ``Duration`` in
milliseconds, asynchronous motions whose errors surface in ``poll_motion``/``join_motion``, gripper commands
returning futures, exceptions defined in the ``franky`` module.

The robot is kinematic and exact: a waypoint motion moves along geodesics and reaches each waypoint after its
minimum time on the robot's clock, which advances by 1 ms whenever the state is read (so tests do not depend on
how the test process is scheduled), a ``CartesianMotion`` jumps to its target, an impedance tracking motion
sits on its latest reference. ``fail_motion_after`` / ``gripper_error`` make the next motion / gripper command
fail the way libfranka reports a reflex or a gripper fault; ``stall`` makes one state read come late, as when
the client process is descheduled on a busy machine. Install it with :func:`installed` (it replaces the
``franky`` module in ``sys.modules`` for the duration of a test).
"""

from __future__ import annotations

import sys
import time
import types
from contextlib import contextmanager

import numpy as np

from skillseq.geometry import manifold, quaternion


class ControlException(Exception):
    """libfranka: error during motion generation or torque control (e.g. a reflex)."""


class CommandException(Exception):
    """libfranka: error during command execution."""


class GripperException(Exception):
    """franky: error of the gripper."""


for _cls in (ControlException, CommandException, GripperException):
    _cls.__module__ = "franky"


class Duration:
    def __init__(self, milliseconds: int = 0) -> None:
        self._ms = int(milliseconds)

    def to_sec(self) -> float:
        return self._ms / 1000.0


class Affine:
    def __init__(self, translation=(0.0, 0.0, 0.0), quaternion=(0.0, 0.0, 0.0, 1.0)) -> None:
        self.translation = np.asarray(translation, dtype=float).reshape(3).copy()
        self.quaternion = np.asarray(quaternion, dtype=float).reshape(4).copy()      # (x, y, z, w)


class Twist:
    def __init__(self, linear_velocity=None, angular_velocity=None) -> None:
        self.linear = np.zeros(3) if linear_velocity is None else np.asarray(linear_velocity, float)
        self.angular = np.zeros(3) if angular_velocity is None else np.asarray(angular_velocity, float)


class RobotPose:
    def __init__(self, end_effector_pose: Affine, elbow_state=None) -> None:
        self.end_effector_pose = end_effector_pose


class RobotVelocity:
    def __init__(self, end_effector_twist: Twist, elbow_velocity=None) -> None:
        self.end_effector_twist = end_effector_twist


class CartesianState:
    def __init__(self, pose, velocity=None) -> None:
        self.pose = pose if isinstance(pose, RobotPose) else RobotPose(pose)
        self.velocity = velocity


class CartesianWaypoint:
    def __init__(self, target, reference_type=None, relative_dynamics_factor=1.0, minimum_time=None,
                 hold_target_duration=None, max_total_duration=None) -> None:
        self.target = target if isinstance(target, CartesianState) else CartesianState(target)
        self.minimum_time = minimum_time


class CartesianWaypointMotion:
    def __init__(self, waypoints, ee_frame=None, relative_dynamics_factor=1.0, return_when_finished=True) -> None:
        self.waypoints = list(waypoints)
        self.relative_dynamics_factor = relative_dynamics_factor


class CartesianMotion:
    def __init__(self, target, reference_type=None, relative_dynamics_factor=1.0, return_when_finished=True,
                 ee_frame=None) -> None:
        self.target = target if isinstance(target, CartesianState) else CartesianState(target)
        self.relative_dynamics_factor = relative_dynamics_factor


class CartesianReference:
    def __init__(self, target: Affine = None, target_twist=None, target_acceleration=None) -> None:
        self.target = target
        self.target_twist = target_twist


class CartesianImpedanceTrackingMotion:
    def __init__(self, translational_stiffness=500, rotational_stiffness=50, **options) -> None:
        self.reference = None
        self.translational_stiffness = translational_stiffness

    def set_reference(self, reference: CartesianReference) -> None:
        self.reference = reference


class SimpleTorqueMotion:
    def __init__(self, initial_torque=None, signal_timeout=0.05, **options) -> None:
        self.signal_timeout = signal_timeout


class RealtimeConfig:
    Enforce = "Enforce"
    Ignore = "Ignore"


def _pose(affine: Affine) -> np.ndarray:
    return np.concatenate([affine.translation, quaternion.from_xyzw(affine.quaternion)])


def _affine(pose: np.ndarray) -> Affine:
    return Affine(pose[:3], quaternion.to_xyzw(pose[3:7]))


class _State:
    def __init__(self, seconds: float, pose: np.ndarray) -> None:
        self.time = Duration(int(round(seconds * 1000)))
        self.O_T_EE = _affine(pose)


class Robot:
    """Kinematic robot at ``hostname``; records every motion it was given in ``motions``."""

    instances: list = []

    def __init__(self, fci_hostname: str, relative_dynamics_factor=1.0, realtime_config=None, **options) -> None:
        self.fci_hostname = fci_hostname
        self.realtime_config = realtime_config
        self._ticks = 0                     # the robot clock in ms: advances by one each time the state is read
        self._pose = np.array([0.4, 0.0, 0.5, 0.0, 1.0, 0.0, 0.0])      # pointing down (180° about x), w = 0
        self._motion = None
        self._motion_start = 0.0
        self._error: Exception | None = None
        self.fail_motion_after: tuple[float, Exception] | None = None
        self.stall: tuple[int, int] | None = None     # (n, ms): the n-th state read from now comes ms late
        self.motions: list = []
        self.guiding_mode = None
        self.stopped = 0
        Robot.instances.append(self)

    def _now(self) -> float:
        return self._ticks / 1000.0

    @property
    def state(self) -> _State:
        self._ticks += 1
        if self.stall is not None:          # the client was descheduled: the robot moved on meanwhile
            reads, late = self.stall
            self.stall = (reads - 1, late) if reads > 1 else None
            if reads == 1:
                self._ticks += late
        self._advance()
        return _State(self._now(), self._pose)

    @property
    def current_pose(self) -> RobotPose:
        self._advance()
        return RobotPose(_affine(self._pose))

    @property
    def is_in_control(self) -> bool:
        self._advance()
        return self._motion is not None

    def move(self, motion, asynchronous: bool = False, **options) -> None:
        self.motions.append(motion)
        self._motion, self._motion_start, self._error = motion, self._now(), None
        if isinstance(motion, CartesianMotion):
            self._pose = _pose(motion.target.pose.end_effector_pose)
            self._motion = None
        if not asynchronous:
            self.join_motion()

    def _advance(self) -> None:
        motion = self._motion
        if motion is None:
            return
        elapsed = self._now() - self._motion_start
        if self.fail_motion_after is not None and elapsed >= self.fail_motion_after[0]:
            self._error = self.fail_motion_after[1]
            self.fail_motion_after = None
            self._motion = None
            return
        if isinstance(motion, CartesianWaypointMotion):
            if not hasattr(motion, "knots"):        # the pose at the start, then each waypoint at its minimum time
                motion.knots = np.vstack([self._pose] + [_pose(w.target.pose.end_effector_pose) for w in motion.waypoints])
                motion.times = np.cumsum([0.0] + [w.minimum_time.to_sec() for w in motion.waypoints])
            if elapsed >= motion.times[-1]:
                self._pose, self._motion = motion.knots[-1], None
            else:
                k = int(np.searchsorted(motion.times, elapsed, side="right")) - 1
                u = (elapsed - motion.times[k]) / (motion.times[k + 1] - motion.times[k])
                self._pose = manifold.exp(motion.knots[k], u * manifold.log(motion.knots[k], motion.knots[k + 1]))
        elif isinstance(motion, CartesianImpedanceTrackingMotion) and motion.reference is not None:
            self._pose = _pose(motion.reference.target)

    def poll_motion(self) -> bool:
        self._advance()
        if self._error is not None:
            error, self._error = self._error, None
            raise error
        return self._motion is not None

    def join_motion(self, timeout=None) -> bool:
        deadline = None if timeout is None else time.perf_counter() + timeout
        while self.poll_motion():
            if deadline is not None and time.perf_counter() > deadline:
                return False
            self._ticks += 1                # the robot keeps moving while we wait
            time.sleep(0.001)
        return True

    def stop(self) -> None:
        self.stopped += 1
        if self._motion is not None:
            self._motion = None
            self._error = ControlException("libfranka: Move command preempted!")

    def set_guiding_mode(self, guiding_mode, elbow) -> None:
        self.guiding_mode = (list(guiding_mode), elbow)

    def recover_from_errors(self) -> bool:
        return True


class _Future:
    def __init__(self, result: bool, error: Exception | None = None) -> None:
        self._result, self._error = result, error

    def wait(self, timeout=None) -> bool:
        return True

    def get(self) -> bool:
        if self._error is not None:
            raise self._error
        return self._result


class Gripper:
    """Gripper that moves instantly; ``commands`` lists ``(name, width)``."""

    def __init__(self, fci_hostname: str) -> None:
        self.width = 0.08
        self.max_width = 0.08
        self.commands: list = []
        self.gripper_error: Exception | None = None
        self.move_result = True

    def _command(self, name: str, width: float, result: bool) -> _Future:
        self.commands.append((name, float(width)))
        if self.gripper_error is not None:
            error, self.gripper_error = self.gripper_error, None
            return _Future(False, error)
        self.width = float(width)
        return _Future(result)

    def move_async(self, width, speed) -> _Future:
        return self._command("move", width, self.move_result)

    def grasp_async(self, width, speed, force, epsilon_inner=0.005, epsilon_outer=0.005) -> _Future:
        return self._command("grasp", width, True)


def module() -> types.ModuleType:
    fake = types.ModuleType("franky")
    for name, value in list(globals().items()):
        if isinstance(value, type) and value.__module__ in (__name__, "franky") and not name.startswith("_"):
            setattr(fake, name, value)
    return fake


@contextmanager
def installed():
    """Make ``import franky`` return this fake inside the block."""
    saved = sys.modules.get("franky")
    sys.modules["franky"] = module()
    try:
        yield sys.modules["franky"]
    finally:
        if saved is None:
            sys.modules.pop("franky", None)
        else:
            sys.modules["franky"] = saved


def camera() -> dict:
    """A pose source for ``skillseq record --pose-source tests.robots.fake_franky:camera``: one fixed cap."""
    return {"cap": [0.5, -0.1, 0.05, 1.0, 0.0, 0.0, 0.0]}
