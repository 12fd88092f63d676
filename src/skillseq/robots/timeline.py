"""When a reference's samples are due on a robot's clock, the velocities that go with them, and the robot's state
at such an instant from timed reads (:class:`skillseq.robots.franky.FrankyEnvironment`; numpy only, no franky).

A reference ``x_0 … x_{T−1}`` sampled every ``Δt`` and followed under speed limits
(:func:`skillseq.planning.timing.time_scaling`, factors ``g_k ≥ 1``) spends ``τ_k = g_k Δt`` on segment ``k``, so
sample ``k`` is due

    t_k = Δt · G_k,      G_k = Σ_{j<k} g_j      (G_0 = 0; G_k = k and t_k = k·Δt when every g_j = 1)

seconds after the reference's start. A robot at the fractional sample ``s = k + (t/Δt − G_k) / g_k`` at time
``t`` (``G_k ≤ t/Δt < G_{k+1}``) is on segment ``k``, a fraction ``s − k`` of the way. The velocity that goes
with sample ``k`` is the chord over the two segments around it,

    ẋ_k = Log_{x_{k−1}}(x_{k+1}) / (τ_{k−1} + τ_k)     (Log_{x_0}(x_1) / τ_0 at k = 0, zero at T−1),

whose linear and angular speeds are at most the larger of the two segments' ``v_j / g_j`` (triangle inequality),
so never above the limits the factors were made for. With every ``g_j = 1`` all three are computed exactly as
for a uniformly sampled reference (``Δt · k``, ``t/Δt``, ``Log / 2Δt``), bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skillseq.errors import InvalidInput
from skillseq.geometry import manifold
from skillseq.planning.timing import SpeedLimits, time_scaling

__all__ = ["Timeline", "reference_velocities", "state_at"]


@dataclass(frozen=True)
class Timeline:
    """The instants of a reference's samples (module docstring).

    Attributes:
        dt: seconds between two samples of the reference as planned.
        scaling: ``(T−1,)`` the factors ``g_k ≥ 1`` (all ones: followed as planned).
        samples: ``(T,)`` ``G_k``, the instants in units of ``dt``.
    """

    dt: float
    scaling: np.ndarray
    samples: np.ndarray

    @classmethod
    def of(cls, states: np.ndarray, dt: float, limits: SpeedLimits | None) -> Timeline:
        """The timeline of robot states ``(T, 8)`` sampled every ``dt`` s followed within ``limits`` (None: as
        planned)."""
        n = len(states)
        scaling = np.ones(max(n - 1, 0)) if limits is None else time_scaling(states, dt, limits)
        return cls(float(dt), scaling, np.concatenate([[0.0], np.cumsum(scaling)]))

    @property
    def uniform(self) -> bool:
        """True when no segment is slowed down."""
        return bool(np.all(self.scaling == 1.0))

    @property
    def durations(self) -> np.ndarray:
        """``(T−1,)`` seconds ``τ_k = g_k Δt`` of the segments."""
        return self.scaling * self.dt

    def instant(self, k: int) -> float:
        """Seconds ``t_k`` from the reference's start at which sample ``k`` is due."""
        return self.dt * float(self.samples[k])

    def every(self, period: float) -> list[int]:
        """Samples ``1 … T−1`` about ``period`` seconds apart on this timeline, and the last: each the first sample
        at least ``n = max(1, round(period/dt))`` planned samples' time (``G_k − G_previous ≥ n``) after the one
        before; every ``n``-th sample when the timeline is uniform."""
        n = max(1, int(round(period / self.dt)))
        chosen, previous = [], 0
        for k in range(1, len(self.samples) - 1):
            if self.samples[k] - self.samples[previous] >= n - 1e-9:
                chosen.append(k)
                previous = k
        return [*chosen, len(self.samples) - 1]

    def sample(self, elapsed: float) -> float:
        """The fractional sample ``s`` (``0 … T−1``; beyond the end: ``T−1`` plus the overrun in samples) due
        ``elapsed`` seconds after the start."""
        u = elapsed / self.dt
        if self.uniform:
            return u
        k = int(np.clip(np.searchsorted(self.samples, u, side="right") - 1, 0, len(self.samples) - 1))
        if k == len(self.samples) - 1:
            return k + (u - float(self.samples[k]))
        return k + (u - float(self.samples[k])) / float(self.scaling[k])


def reference_velocities(poses: np.ndarray, dt: float | np.ndarray) -> np.ndarray:
    """Tangent velocities ``(T, 7)`` of sampled robot states ``(T, 8)`` whose segments last ``dt`` s (a number,
    or ``(T−1,)`` one per segment, e.g. :attr:`Timeline.durations`): the chords over two segments
    ``Log_{x_{k−1}}(x_{k+1}) / (τ_{k−1} + τ_k)`` inside, one-sided at the first sample, zero at the last (a
    reference ends at rest). Derived from the poses themselves so that a reference whose ``velocities`` are
    missing or inconsistent cannot make the robot stop at every sample."""
    velocities = np.zeros((len(poses), poses.shape[-1] - 1))
    if len(poses) < 2:
        return velocities
    seconds = np.asarray(dt, dtype=float)
    if seconds.ndim == 0:
        seconds = np.full(len(poses) - 1, float(seconds))
    if seconds.shape != (len(poses) - 1,) or not np.all(seconds > 0):
        raise InvalidInput(f"dt: expected a positive number or {len(poses) - 1} positive segment durations, got "
                           f"shape {seconds.shape}")
    if len(poses) > 2:
        velocities[1:-1] = manifold.log(poses[:-2], poses[2:]) / (seconds[:-1] + seconds[1:])[:, None]
    velocities[0] = manifold.log(poses[0], poses[1]) / seconds[0]
    return velocities


def state_at(reads: list[tuple[float, np.ndarray]], instant: float) -> np.ndarray:
    """The robot state ``(8,)`` at robot time ``instant`` from timed reads ``(t, state)`` in time order, the last
    at or after ``instant``: the geodesic interpolation between the last read at or before it and the next.

    A state read late (the client descheduled on a busy machine while the robot moves on) is then not reported
    as the state at the instant: the error it would add is the robot's speed times the delay (0.3 m/s × 0.1 s =
    3 cm), not tracking error."""
    later = reads[-1]
    for earlier in reversed(reads):
        if earlier[0] <= instant:
            break
        later = earlier
    else:
        return reads[0][1].copy()
    (t0, s0), (t1, s1) = earlier, later
    if t1 <= t0 or t1 <= instant:
        return s1.copy() if t1 <= instant else s0.copy()
    u = (instant - t0) / (t1 - t0)
    return manifold.exp(s0, u * manifold.log(s0, s1))
