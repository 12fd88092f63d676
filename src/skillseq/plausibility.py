"""Checks for likely mistakes that are not errors: each emits a :class:`skillseq.errors.SkillseqWarning`
naming the input and the value, and returns whether it did.

The thresholds are conventions, not physics: a gripper column above :data:`MAX_GRIPPER_OPENING` is almost
certainly in millimetres or a vendor's 0–100 scale; a reproduction faster than :data:`MAX_LINEAR_SPEED` /
:data:`MAX_ANGULAR_SPEED` (the Franka Panda's Cartesian limits, 1.7 m/s and 2.5 rad/s) asks for a horizon
or a ``dt`` that is too short; a quaternion column whose first entry stays near 0 while its last stays near
±1 is most likely a near-identity rotation written scalar-last; a TP-HSMM with fewer samples per component
than a 7-dimensional Gaussian has parameters (:data:`GAUSSIAN_PARAMETERS`) is over-fitted.
"""

from __future__ import annotations

import warnings

import numpy as np

from skillseq.errors import SkillseqWarning

MAX_GRIPPER_OPENING = 0.2
"""Largest plausible gripper opening in metres (the Panda hand opens 0.08 m, large parallel grippers ≈ 0.15)."""

MAX_LINEAR_SPEED = 1.7
"""The Panda's Cartesian translation speed limit, m/s."""

MAX_ANGULAR_SPEED = 2.5
"""The Panda's Cartesian rotation speed limit, rad/s."""

SCALAR_LAST_W = 0.1
SCALAR_LAST_LAST = 0.9
"""A quaternion column is suspected scalar-last when every |q[0]| < 0.1 and every |q[3]| > 0.9."""

GAUSSIAN_PARAMETERS = 35
"""Free parameters of a 7-dimensional Gaussian (7 mean entries, 28 covariance entries)."""


def warn(message: str, stacklevel: int = 1) -> bool:
    """Emit ``message`` as a :class:`SkillseqWarning` and return True. ``stacklevel`` 1 attributes it to the
    caller of the function calling :func:`warn` (2 to that caller's caller, and so on)."""
    warnings.warn(message, SkillseqWarning, stacklevel=stacklevel + 2)
    return True


def check_gripper(gripper: np.ndarray, where: str, stacklevel: int = 1) -> bool:
    """Warn when a gripper column ``(T,)`` (metres) exceeds :data:`MAX_GRIPPER_OPENING`."""
    largest = float(np.max(gripper)) if np.size(gripper) else 0.0
    if largest > MAX_GRIPPER_OPENING:
        return warn(f"{where}: gripper opening up to {largest:g} m (above {MAX_GRIPPER_OPENING} m); the gripper "
                    f"column is in metres — convert millimetres or a 0–100 scale", stacklevel)
    return False


def check_quaternion_order(quaternions: np.ndarray, where: str, stacklevel: int = 1) -> bool:
    """Warn when unit quaternions ``(T, 4)`` read as ``(w, x, y, z)`` look like ``(x, y, z, w)``: every
    ``|w| < 0.1`` while every ``|q[3]| > 0.9``. Read as ``(w, x, y, z)`` that is half a turn about z: for a
    gripper, its approach axis pointing up through a whole demonstration; an identity written scalar last is
    far more likely. (Objects are not checked: half a turn about z is an ordinary object pose.)"""
    q = np.atleast_2d(quaternions)
    if len(q) and np.all(np.abs(q[:, 0]) < SCALAR_LAST_W) and np.all(np.abs(q[:, 3]) > SCALAR_LAST_LAST):
        return warn(f"{where}: every quaternion has w ≈ 0 and its last entry ≈ ±1 (e.g. {np.round(q[0], 3).tolist()}); "
                    "skillseq orders quaternions (w, x, y, z) — was it written (x, y, z, w)?", stacklevel)
    return False


def speeds(states: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Linear ``(T−1,)`` m/s and angular ``(T−1,)`` rad/s speeds between consecutive robot states ``(T, ≥7)``:
    ``‖p_{t+1} − p_t‖/dt`` and ``2·arccos(|⟨q_t, q_{t+1}⟩|)/dt`` (quaternions normalized first)."""
    states = np.asarray(states, dtype=float)
    linear = np.linalg.norm(np.diff(states[:, :3], axis=0), axis=1) / dt
    dots = np.abs(np.sum(states[:-1, 3:7] * states[1:, 3:7], axis=1))
    norms = np.linalg.norm(states[:-1, 3:7], axis=1) * np.linalg.norm(states[1:, 3:7], axis=1)
    angular = 2.0 * np.arccos(np.clip(dots / norms, 0.0, 1.0)) / dt
    return linear, angular


def check_speeds(states: np.ndarray, dt: float, where: str, stacklevel: int = 1) -> bool:
    """Warn when a trajectory ``(T, 8)`` sampled every ``dt`` s moves faster than the Panda's Cartesian limits."""
    if len(states) < 2:
        return False
    linear, angular = speeds(states, dt)
    if linear.max() > MAX_LINEAR_SPEED or angular.max() > MAX_ANGULAR_SPEED:
        return warn(f"{where}: peak speed {linear.max():.2f} m/s, {angular.max():.2f} rad/s exceeds the Panda's "
                    f"{MAX_LINEAR_SPEED} m/s, {MAX_ANGULAR_SPEED} rad/s; lengthen the horizon or check dt "
                    f"({dt:g} s), or smooth it with a larger TrackingOptions(control_weight=...)", stacklevel)
    return False


def check_components(n_components: int, n_samples: int, where: str, stacklevel: int = 1) -> bool:
    """Warn when ``n_samples`` (all demonstrations together) give a component fewer samples on average than
    a 7-dimensional Gaussian has parameters (:data:`GAUSSIAN_PARAMETERS`)."""
    per_component = n_samples / n_components
    if per_component < GAUSSIAN_PARAMETERS:
        return warn(f"{where}: K = {n_components} components for {n_samples} samples is {per_component:.1f} samples "
                    f"per component, fewer than the {GAUSSIAN_PARAMETERS} parameters of each Gaussian; choose K "
                    "with Skill.bic / Skill.score, or record more demonstrations", stacklevel)
    return False
