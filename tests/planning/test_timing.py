"""Time scaling of a reference to speed limits: the same samples, no segment faster than the limits."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from skillseq.errors import InvalidInput
from skillseq.planning.timing import SpeedLimits, segment_durations, time_scaling


def _about_z(angles: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z) of rotations by ``angles`` about z."""
    return np.stack([np.cos(angles / 2), 0 * angles, 0 * angles, np.sin(angles / 2)], axis=1)


def _speeds(states: np.ndarray, seconds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translation (m/s) and rotation (rad/s) speed of every segment taking ``seconds``, from the formulas."""
    linear = np.linalg.norm(states[1:, :3] - states[:-1, :3], axis=1) / seconds
    dots = np.abs(np.einsum("ij,ij->i", states[1:, 3:7], states[:-1, 3:7]))
    return linear, 2 * np.arccos(np.minimum(dots, 1.0)) / seconds


def _line(speed: float, angular: float, n: int = 40, dt: float = 0.02) -> np.ndarray:
    t = np.arange(n) * dt
    states = np.zeros((n, 8))
    states[:, 0] = speed * t
    states[:, 3:7] = _about_z(angular * t)
    return states


def test_a_reference_within_the_limits_is_unchanged():
    g = time_scaling(_line(0.3, 0.8), 0.02, SpeedLimits(0.5, 1.0))
    np.testing.assert_array_equal(g, np.ones(39))


def test_constant_speed_twice_the_limit_takes_twice_as_long():
    dt = 0.02
    np.testing.assert_allclose(time_scaling(_line(1.0, 0.0), dt, SpeedLimits(0.5, 1.0)), 2.0, rtol=1e-12)
    np.testing.assert_allclose(time_scaling(_line(0.0, 3.0), dt, SpeedLimits(0.5, 1.0)), 3.0, rtol=1e-9)
    np.testing.assert_allclose(segment_durations(_line(1.0, 0.0), dt, SpeedLimits(0.5, 1.0)), 2 * dt, rtol=1e-12)
    np.testing.assert_allclose(segment_durations(_line(1.0, 0.0), dt, None), dt)


def test_a_leap_is_spread_over_its_neighbours():
    """One fast segment in a slow reference: it gets exactly its factor, its neighbours ramp down to 1."""
    states = _line(0.1, 0.0, n=41)
    states[21:, 0] += 0.05                       # segment 20 moves 5.2 cm in 20 ms: 2.6 m/s
    limits = SpeedLimits(0.5, 1.0, spread=3)
    g = time_scaling(states, 0.02, limits)
    factor = (0.05 + 0.1 * 0.02) / 0.02 / 0.5
    assert g[20] == pytest.approx(factor)
    assert np.all(g[:20] <= g[1:21] + 1e-12) and np.all(g[20:-1] >= g[21:] - 1e-12)   # up to it, down after
    assert g[20 - 7] == 1.0 and g[20 + 7] == 1.0 and g[20 - 3] > 1.0                   # only ±2w segments
    unspread = time_scaling(states, 0.02, SpeedLimits(0.5, 1.0, spread=0))
    np.testing.assert_allclose(unspread, np.where(np.arange(40) == 20, factor, 1.0), rtol=1e-12)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31), linear=st.floats(0.05, 2.0), angular=st.floats(0.1, 4.0),
       spread=st.integers(0, 6))
def test_no_scaled_segment_exceeds_the_limits(seed, linear, angular, spread):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 60))
    states = np.zeros((n, 8))
    states[:, :3] = np.cumsum(rng.normal(0, 0.02, (n, 3)), axis=0)
    q = rng.normal(size=(n, 4))
    states[:, 3:7] = q / np.linalg.norm(q, axis=1, keepdims=True) * np.sign(rng.normal(size=(n, 1)))
    dt = 0.02
    limits = SpeedLimits(linear, angular, spread)
    g = time_scaling(states, dt, limits)
    assert g.shape == (n - 1,) and np.all(g >= 1.0)
    v, w = _speeds(states, g * dt)
    assert np.all(v <= linear * (1 + 1e-9)) and np.all(w <= angular * (1 + 1e-9))
    v0, w0 = _speeds(states, np.full(n - 1, dt))
    needed = np.maximum(1.0, np.maximum(v0 / linear, w0 / angular))
    assert np.all(g <= needed.max() * (1 + 1e-12))          # never slower than the slowest segment needs


def test_bad_limits_and_references_are_refused():
    for bad in (dict(linear=0.0, angular=1.0), dict(linear=1.0, angular=-1.0), dict(linear=1.0, angular=float("nan")),
                dict(linear=1.0, angular=1.0, spread=-1), dict(linear="1", angular=1.0)):
        with pytest.raises(InvalidInput):
            SpeedLimits(**bad)
    with pytest.raises(InvalidInput, match="states"):
        time_scaling(np.zeros((5, 3)), 0.02, SpeedLimits(1.0, 1.0))
    with pytest.raises(InvalidInput, match="limits"):
        time_scaling(_line(1.0, 0.0), 0.02, (1.0, 1.0))
    assert time_scaling(_line(1.0, 0.0, n=1), 0.02, SpeedLimits(1.0, 1.0)).shape == (0,)
