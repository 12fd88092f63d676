"""Kinesthetic recording: sample a guided robot at a fixed rate into a :class:`skillseq.Demonstration`.

    with connect(...) as env:                     # e.g. skillseq.robots.franky.FrankyEnvironment
        demo = record_demonstration(env, duration=8.0, rate=50.0, guiding="zero_torque", label="top")

While a person moves the arm by hand, the robot state ``[x, y, z, qw, qx, qy, qz, gripper]`` and the
poses of the objects (from the environment's pose source) are sampled every ``1/rate`` seconds of the
*robot's* clock: sample ``k`` is taken at the first moment the robot's time reaches ``t₀ + k·dt``
(t₀ = the first sample). A robot running slower than real time (a simulator under load) is thus still
sampled every ``dt`` of its own time. Sampling stops after ``duration`` seconds or at the first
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
from skillseq.state import State

#: Seconds slept between two looks at the robot clock while waiting for the next sample instant.
POLL_INTERVAL = 0.001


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
        RobotError: sampling fell more than one period behind (observe() too slow for the rate), or
            what the robot raised while guiding.
    """
    if not (np.isfinite(rate) and rate > 0):
        raise InvalidInput(f"rate: must be a positive number of samples per second, got {rate!r}")
    if not (np.isfinite(duration) and duration > 0):
        raise InvalidInput(f"duration: must be a positive number of seconds, got {duration!r}")
    dt = 1.0 / rate
    n_max = int(np.floor(duration * rate + 1e-9)) + 1
    states: list[State] = []
    with env.guiding(guiding):
        start = env.clock()
        for k in range(n_max):
            due = start + k * dt
            while (remaining := due - env.clock()) > 0:
                time.sleep(min(remaining, POLL_INTERVAL))
            late = env.clock() - due
            if late > dt:
                raise RobotError(f"record_demonstration: sample {k} taken {late * 1000:.0f} ms late (period "
                                 f"{dt * 1000:.0f} ms); observe() is too slow for rate={rate:g} Hz — lower the rate "
                                 f"or speed up the pose source")
            state = env.observe()
            if states and set(state.objects) != set(states[0].objects):
                raise InvalidInput(f"record_demonstration: sample {k} has objects {sorted(state.objects)} but sample 0 "
                                   f"had {sorted(states[0].objects)}; the pose source must report the same objects "
                                   f"throughout a demonstration")
            states.append(state)
            if until is not None and until(state):
                break
    if len(states) < 2:
        raise InvalidInput(f"record_demonstration: only {len(states)} sample recorded; record for longer than one "
                           f"period ({dt:g} s)")
    robot = np.stack([state.robot for state in states])
    objects = {name: np.stack([state.objects[name] for state in states]) for name in states[0].objects}
    return Demonstration(robot=robot, objects=objects, dt=dt, label=label)
