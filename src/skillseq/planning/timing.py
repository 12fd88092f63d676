"""Time scaling of a pose reference to speed limits: the same path, followed more slowly where it is too fast.

A reference ``x_0 … x_{T−1}`` sampled every ``Δt`` asks for the TCP speeds of its segments,

    v_k = ‖p_{k+1} − p_k‖ / Δt,      ω_k = 2 arccos |⟨q_k, q_{k+1}⟩| / Δt      (m/s, rad/s; k = 0 … T−2).

A robot has limits ``v_max``, ``ω_max`` (and, behind them, joint speed limits that a Cartesian limit
protects in the workspace the limit was chosen for). :func:`time_scaling` gives every segment a factor

    f_k = max(1, v_k / v_max, ω_k / ω_max),

spreads it over the neighbouring segments (a running maximum over ``±w`` segments, then a moving average
over ``±w``, then never below ``f_k``), so that the speed along the path changes gradually instead of
stepping down at a segment, and returns ``g_k ≥ f_k``. Following segment ``k`` in ``g_k Δt`` seconds keeps
its speeds at ``v_k / g_k ≤ v_max`` and ``ω_k / g_k ≤ ω_max``; the samples, and so the path and the
instants at which a controller reports the robot's state, stay those of the reference. A reference within
its limits is unchanged (every ``g_k = 1``).

Why time scaling and not a slower plan: the LQT closes the distance from the robot's observed state to the
plan's first component at the rate its precision and control weight set, whatever the horizon (a longer
stay in the first component does not make the approach slower), so a skill that starts far from where its
demonstrations started asks for a leap. Scaling time is what a robot's motion generator does with a path
it cannot follow at the requested speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skillseq import validation
from skillseq.plausibility import speeds
from skillseq.errors import InvalidInput

__all__ = ["SpeedLimits", "segment_durations", "time_scaling"]


@dataclass(frozen=True)
class SpeedLimits:
    """Cartesian speed limits of the TCP for :func:`time_scaling`.

    Attributes:
        linear: m/s, translation speed (> 0).
        angular: rad/s, rotation speed, full rotation angle (> 0).
        spread: segments (≥ 0): half-width ``w`` of the windows over which a slow-down is spread.
    """

    linear: float
    angular: float
    spread: int = 5

    def __post_init__(self) -> None:
        object.__setattr__(self, "linear", validation.positive_number(self.linear, "SpeedLimits.linear"))
        object.__setattr__(self, "angular", validation.positive_number(self.angular, "SpeedLimits.angular"))
        object.__setattr__(self, "spread", validation.integer(self.spread, "SpeedLimits.spread", 0))


def time_scaling(states: np.ndarray, dt: float, limits: SpeedLimits) -> np.ndarray:
    """Factors ``g (T−1,) ≥ 1`` by which to stretch the segments of ``states (T, ≥7)`` sampled every ``dt`` s so
    that none exceeds ``limits`` (module docstring); all ones when the reference is within them."""
    if not isinstance(limits, SpeedLimits):
        raise InvalidInput(f"limits: expected a SpeedLimits, got {type(limits).__name__}")
    states = np.asarray(states, dtype=float)
    if states.ndim != 2 or states.shape[1] < 7:
        raise InvalidInput(f"states: expected robot states of shape (T, 8), got {states.shape}")
    dt = validation.period(dt, "dt")
    if len(states) < 2:
        return np.ones(0)
    linear, angular = speeds(states, dt)
    needed = np.maximum(1.0, np.maximum(linear / limits.linear, angular / limits.angular))
    w = limits.spread
    if w == 0 or np.all(needed == 1.0):
        return needed
    padded = np.pad(needed, w, mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * w + 1)
    plateau = np.pad(windows.max(axis=1), w, mode="edge")
    smoothed = np.lib.stride_tricks.sliding_window_view(plateau, 2 * w + 1).mean(axis=1)
    return np.maximum(smoothed, needed)


def segment_durations(states: np.ndarray, dt: float, limits: SpeedLimits | None) -> np.ndarray:
    """Seconds ``(T−1,)`` to spend on each segment of ``states (T, ≥7)`` sampled every ``dt`` s: ``g_k · dt``
    (:func:`time_scaling`), or ``dt`` each without limits."""
    if limits is None:
        return np.full(max(len(states) - 1, 0), float(dt))
    return time_scaling(states, dt, limits) * dt
