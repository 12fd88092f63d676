"""A kinematic world for testing task execution (Alg. 2) without a simulator.

The robot is a point with an orientation and a gripper that follows every reference pose exactly.
When the gripper closes (its opening drops below :data:`CLOSED_BELOW`), every graspable object whose
origin is within :data:`GRASP_RADIUS` of the tool is held: it keeps its pose relative to the tool until
the gripper opens again. Disturbances (e.g. someone moving an object between two skills) are callbacks
run after the n-th call of :meth:`KinematicEnvironment.track`; pushes (an object moved while a skill runs)
are callbacks run after the n-th reference sample followed, counted over the whole execution.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

from skillseq.execution import Reference, TrackResult
from skillseq.geometry import frames
from skillseq.state import State

GRASP_RADIUS = 0.06
"""Metres between the tool and an object's origin within which closing the gripper holds the object."""

CLOSED_BELOW = 0.04
"""Gripper opening (metres) below which the fingers close on an object (the cap is 4 cm wide); above it they let go."""


class KinematicEnvironment:
    """Implements :class:`skillseq.execution.Environment` (``observe``, ``track``) kinematically.

    Args:
        state: the initial system state.
        graspable: names of the objects the gripper can hold.
        disturbances: ``{n: callback(env)}`` run right after the n-th ``track`` call (1-based).
        pushes: ``{n: callback(env)}`` run right after the n-th reference sample followed (1-based, over all
            ``track`` calls).
    """

    def __init__(self, state: State, graspable: Sequence[str] = ("cap",),
                 disturbances: Mapping[int, Callable[[KinematicEnvironment], None]] | None = None,
                 pushes: Mapping[int, Callable[[KinematicEnvironment], None]] | None = None) -> None:
        self.robot = state.robot.copy()
        self.objects = {name: pose.copy() for name, pose in state.objects.items()}
        self.graspable = tuple(graspable)
        self.disturbances = dict(disturbances or {})
        self.held: dict[str, np.ndarray] = {}     # object pose relative to the tool
        self.pushes = dict(pushes or {})
        self.n_tracked = 0
        self.n_observed = 0
        self.n_samples = 0

    def observe(self) -> State:
        """The exact current system state."""
        self.n_observed += 1
        return State(self.robot, self.objects)

    def track(self, reference: Reference, until: int | None = None) -> TrackResult:
        """Follow the reference states exactly (the first ``until`` of them reported, the robot then at state
        ``until``; default all); held objects move rigidly with the tool."""
        count = len(reference.states) if until is None else until
        if not 1 <= count <= len(reference.states):
            raise ValueError(f"until: expected 1..{len(reference.states)}, got {until!r}")
        achieved = np.empty((count, reference.states.shape[1]))
        for t, pose in enumerate(reference.states[:count]):
            self._step(pose)
            achieved[t] = self.robot
            self.n_samples += 1
            if self.n_samples in self.pushes:
                self.pushes[self.n_samples](self)
        if until is not None and until < len(reference.states):
            self._step(reference.states[until])     # on to sample n, where the next reference starts
        self.n_tracked += 1
        if self.n_tracked in self.disturbances:
            self.disturbances[self.n_tracked](self)
        return TrackResult(states=achieved)

    def move(self, name: str, offset: np.ndarray) -> None:
        """Translate object ``name`` by ``offset (3,)`` in the world (a disturbance)."""
        self.objects[name] = self.objects[name] + np.r_[offset, np.zeros(4)]

    def _step(self, pose: np.ndarray) -> None:
        closing = pose[7] < CLOSED_BELOW <= self.robot[7]
        if pose[7] >= CLOSED_BELOW:
            self.held.clear()
        elif closing:
            for name in self.graspable:
                if np.linalg.norm(self.objects[name][:3] - pose[:3]) < GRASP_RADIUS:
                    self.held[name] = frames.to_local(pose[:7], self.objects[name])
        self.robot = np.array(pose, dtype=float)
        for name, relative in self.held.items():
            self.objects[name] = frames.to_world(self.robot[:7], relative)
