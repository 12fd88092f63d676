"""Kinesthetic recording: sample a guided robot at a fixed rate into a :class:`skillseq.Demonstration`.

    with connect(...) as env:                     # e.g. skillseq.robots.franky.FrankyEnvironment
        demo = record_demonstration(env, duration=8.0, rate=50.0, guiding="zero_torque", label="top")

While a person moves the arm by hand, the robot state ``[x, y, z, qw, qx, qy, qz, gripper]`` and the
poses of the objects (from the environment's pose source) are sampled every ``1/rate`` seconds of the
*robot's* clock: sample ``k`` is taken at the first moment the robot's time reaches ``t₀ + k·dt``
(t₀ = the first sample), and late samples are interpolated back onto that grid. A robot running slower
than real time (a simulator under load) is thus still sampled every ``dt`` of its own time. Sampling stops after ``duration`` seconds or at the first
sample for which ``until(state)`` is true.

The environment provides three things (:class:`Recordable`): ``observe()``, ``clock()`` (seconds of
robot time) and ``guiding(mode)``, a context manager that makes the arm movable by hand for the
duration of the recording — e.g. a gravity-compensated zero-torque controller or the robot's own
guiding mode — and restores position control afterwards, also when recording fails.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from typing import Protocol, runtime_checkable

import numpy as np

from skillseq.demonstration import Demonstration
from skillseq.errors import InvalidInput, RobotError
from skillseq.geometry import manifold
from skillseq.state import State

#: Seconds slept between two looks at the robot clock while waiting for the next sample instant.
POLL_INTERVAL = 0.001

#: Seconds two consecutive samples may be apart (a stalled recording process or pose source) before
#: recording gives up: the guided motion in between would be lost, not just interpolated.
MAX_GAP = 0.5

#: Fraction of the grid instants that must have been sampled on time-ish (the rest are interpolated); fewer
#: means observe() is slower than the sampling period.
MIN_SAMPLED_FRACTION = 0.25


@runtime_checkable
class Recordable(Protocol):
    """What :func:`record_demonstration` needs from a robot."""

    def observe(self) -> State:
        """The current system state (robot state and object poses)."""
        ...

    def clock(self) -> float:
        """The robot's time in seconds (monotonic)."""
        ...

    def guiding(self, mode: str) -> AbstractContextManager:
        """A context in which a person can move the arm by hand (``mode`` names how; see the robot)."""
        ...


def record_demonstration(env: Recordable, duration: float, *, rate: float = 50.0, guiding: str = "zero_torque",
                         until: Callable[[State], bool] | None = None, label: str | None = None) -> Demonstration:
    """Record one kinesthetic demonstration from ``env`` while a person guides the arm.

    The first sample is taken at once, at robot time t₀; then one sample as soon as the robot clock reaches
    each ``t₀ + k·dt``, with the time it was taken. A sample taken late (the recording process was
    descheduled, the pose source was slow) is not lost: the demonstration is resampled onto the exact grid
    ``t₀ + k·dt`` by geodesic interpolation on R³ × S³ (× R¹ for the gripper) between the two samples around
    each instant; instants that passed during a late sample are skipped while recording.

    Args:
        env: a :class:`Recordable` robot environment.
        duration: seconds of robot time to record (the demonstration has ``floor(duration·rate) + 1``
            samples unless ``until`` stops it earlier).
        rate: samples per second (the paper records at 50 Hz); the demonstration's ``dt = 1/rate``.
        guiding: how the arm becomes movable, passed to ``env.guiding`` (for franky: ``"zero_torque"``,
            ``"robot"`` or ``"none"``).
        until: optional predicate on each sampled state; recording ends with the first sample for which it
            is true (that sample included).
        label: stored as the demonstration's label (e.g. the skill instance).
    Returns:
        A :class:`Demonstration` with ``robot (T, 8)`` and ``objects {name: (T, 7)}`` in the world frame.
    Raises:
        InvalidInput: bad duration or rate, or a pose source that changes its set of objects mid-recording.
        RobotError: two consecutive samples more than :data:`MAX_GAP` s apart, fewer samples taken than
            :data:`MIN_SAMPLED_FRACTION` of the instants (observe() slower than the period), or what the robot
            raised while guiding.
    """
    if not (np.isfinite(rate) and rate > 0):
        raise InvalidInput(f"rate: must be a positive number of samples per second, got {rate!r}")
    if not (np.isfinite(duration) and duration > 0):
        raise InvalidInput(f"duration: must be a positive number of seconds, got {duration!r}")
    dt = 1.0 / rate
    last = int(np.floor(duration * rate + 1e-9))          # index of the last grid instant
    times: list[float] = []
    states: list[State] = []
    with env.guiding(guiding):
        k = 0
        while True:
            if times:
                due = times[0] + k * dt
                while (remaining := due - env.clock()) > 0:
                    time.sleep(min(remaining, POLL_INTERVAL))
            now = env.clock()
            state = env.observe()
            if states and set(state.objects) != set(states[0].objects):
                raise InvalidInput(f"record_demonstration: sample {len(states)} has objects {sorted(state.objects)} "
                                   f"but sample 0 had {sorted(states[0].objects)}; the pose source must report the "
                                   f"same objects throughout a demonstration")
            if times and now - times[-1] > MAX_GAP:
                raise RobotError(f"record_demonstration: {(now - times[-1]) * 1000:.0f} ms between samples "
                                 f"{len(states) - 1} and {len(states)} (at most {MAX_GAP * 1000:.0f} ms); the "
                                 f"recording or the pose source stalled")
            times.append(now)
            states.append(state)
            reached = int(np.floor((now - times[0]) / dt + 1e-9))
            if reached >= last or (until is not None and until(state)):
                break
            k = reached + 1                                # the next instant that has not passed yet
    n = min(last, int(np.floor((times[-1] - times[0]) / dt + 1e-9))) + 1
    if n < 2:
        raise InvalidInput(f"record_demonstration: only {n} sample recorded; record for longer than one "
                           f"period ({dt:g} s)")
    if len(states) < MIN_SAMPLED_FRACTION * n:
        raise RobotError(f"record_demonstration: sampled only {len(states)} of {n} instants (period "
                         f"{dt * 1000:.0f} ms); observe() is too slow for rate={rate:g} Hz — lower the rate or "
                         f"speed up the pose source")
    grid = times[0] + dt * np.arange(n)
    robot = _resample(np.array(times), np.stack([state.robot for state in states]), grid)
    objects = {name: _resample(np.array(times), np.stack([state.objects[name] for state in states]), grid)
               for name in states[0].objects}
    return Demonstration(robot=robot, objects=objects, dt=dt, label=label)


def _resample(times: np.ndarray, points: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Points ``(N, 7+m)`` of R³ × S³ × Rᵐ taken at increasing ``times (N,)``, at ``grid (G,)`` within their span:
    ``Exp_{x_i}(u · Log_{x_i}(x_{i+1}))`` with ``u`` the fraction of the way from ``times[i]`` to ``times[i+1]``."""
    if len(times) == 1:
        return np.repeat(points[:1], len(grid), axis=0)
    index = np.clip(np.searchsorted(times, grid, side="right") - 1, 0, len(times) - 2)
    span = times[index + 1] - times[index]
    u = np.clip((grid - times[index]) / np.where(span > 0, span, 1.0), 0.0, 1.0)
    start, end = points[index], points[index + 1]
    return manifold.exp(start, u[:, None] * manifold.log(start, end))
