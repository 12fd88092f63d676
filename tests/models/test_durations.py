"""Duration pmfs of the HSMM: docs/theory.md §6.6 and check 14 of §16 (the pmf part; σ ≥ σ_min is learning's)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from skillseq.errors import InvalidInput
from skillseq.models.durations import duration_log_pmf, duration_support, max_duration


def test_support_is_mu_plus_four_sigma_capped_by_the_horizon():
    mu, sigma = np.array([3.0, 2.0]), np.array([0.5, 0.5])
    assert duration_log_pmf(mu, sigma, 5).shape == (2, 5)          # ⌈3 + 2⌉ = 5
    assert duration_log_pmf(mu, sigma, 100).shape == (2, 5)
    assert max_duration(np.array([10.0, 4.0]), np.array([2.5, 7.1]), 1000) == 33   # ⌈4 + 28.4⌉
    assert max_duration(np.array([10.0]), np.array([2.5]), 12) == 12
    assert max_duration(np.array([-5.0]), np.array([0.5]), 12) == 1  # at least one step


def test_values_are_the_renormalized_gaussian_density():
    from scipy.stats import norm
    mu, sigma = np.array([6.0, 14.5, 30.0]), np.array([2.0, 3.0, 2.5])
    log_pmf = duration_log_pmf(mu, sigma, 25)
    durations = np.arange(1, 26)
    density = norm.pdf(durations[None, :], mu[:, None], sigma[:, None])
    lo, hi = np.maximum(np.ceil(mu - 4 * sigma), 1), np.minimum(np.ceil(mu + 4 * sigma), 25)   # ⌈μ ∓ 4σ⌉ in 1..T
    density[(durations[None, :] < lo[:, None]) | (durations[None, :] > hi[:, None])] = 0.0
    np.testing.assert_allclose(np.exp(log_pmf), density / density.sum(axis=1, keepdims=True), rtol=1e-10, atol=1e-300)
    assert log_pmf[0].argmax() + 1 == 6
    assert log_pmf[2].argmax() + 1 == 25                            # mean beyond D_max: mass piles at D_max
    assert np.all(np.diff(log_pmf[2, 19:]) > 0)


def test_support_is_mu_plus_minus_four_sigma_per_component():
    mu, sigma = np.array([10.0, 4.0, 30.0]), np.array([1.5, 0.5, 2.5])
    log_pmf = duration_log_pmf(mu, sigma, 25)
    lo, hi = duration_support(mu, sigma, 25)
    assert lo.tolist() == [4, 2, 20] and hi.tolist() == [16, 6, 25]    # ⌈μ ∓ 4σ⌉ within 1..T
    durations = np.arange(1, log_pmf.shape[1] + 1)
    inside = (durations >= lo[:, None]) & (durations <= hi[:, None])
    assert np.all(np.isfinite(log_pmf[inside])) and np.all(log_pmf[~inside] == -np.inf)
    # beyond the horizon everything piles on d = T
    assert duration_support(np.array([90.0]), np.array([1.0]), 25) == (np.array([25]), np.array([25]))


def test_far_tails_are_dropped():
    log_pmf = duration_log_pmf(np.array([2.0, 400.0]), np.array([0.05, 0.05]), 500)
    assert np.isfinite(log_pmf).sum() == 4                          # {2, 3} and {400, 401}
    assert log_pmf[0, 1] == pytest.approx(0.0, abs=1e-12)           # essentially all mass at d = 2
    assert log_pmf[1, 399] == pytest.approx(0.0, abs=1e-12)


@given(hnp.arrays(float, st.integers(1, 6), elements=st.floats(0.5, 80.0)),
       st.floats(0.1, 20.0), st.integers(1, 300))
def test_check_14_every_row_is_a_pmf(duration_mean, sigma_scale, horizon):
    duration_std = np.linspace(0.5, 1.5, duration_mean.size) * sigma_scale
    log_pmf = duration_log_pmf(duration_mean, duration_std, horizon)
    assert log_pmf.shape == (duration_mean.size, max_duration(duration_mean, duration_std, horizon))
    assert log_pmf.shape[1] <= horizon
    assert np.all(log_pmf <= 1e-12) and np.all(np.isfinite(log_pmf).any(axis=1))
    np.testing.assert_allclose(np.exp(log_pmf).sum(axis=1), 1.0, atol=1e-12)
    finite = np.isfinite(log_pmf)                                   # one contiguous run per row
    assert np.all(np.diff(finite.astype(int), axis=1).clip(0, None).sum(axis=1) <= 1)


@pytest.mark.parametrize("duration_mean, duration_std, horizon, message", [
    (np.array([3.0]), np.array([0.0]), 10, "^duration_std: entries must be > 0, got 0.0 at index 0"),
    (np.array([3.0, np.nan]), np.array([1.0, 1.0]), 10, r"^duration_mean: non-finite value nan at index \(1,\)"),
    (np.array([3.0, 2.0]), np.array([1.0]), 10, r"^duration_std: expected shape \(K,\) with K = 2"),
    (np.zeros((2, 2)), np.ones((2, 2)), 10, r"^duration_mean: expected 1 axes"),
    (np.array([]), np.array([]), 10, r"^duration_mean: expected shape \(K,\) with K >= 1"),
    (np.array([3.0]), np.array([1.0]), 0, "^horizon: expected a positive integer"),
    (np.array([3.0]), np.array([1.0]), 2.5, "^horizon: expected a positive integer"),
    (np.array([3.0]), np.array([1.0]), True, "^horizon: expected a positive integer"),
])
def test_invalid_inputs_are_rejected_naming_the_argument(duration_mean, duration_std, horizon, message):
    with pytest.raises(InvalidInput, match=message):
        duration_log_pmf(duration_mean, duration_std, horizon)


def test_numpy_integer_horizon_is_accepted():
    assert duration_log_pmf(np.array([3.0]), np.array([1.0]), np.int64(4)).shape == (1, 4)


def _dwell_demonstration(rng, durations, dt=0.1):
    """The robot rests at three well separated poses for the given numbers of steps (a little noise),
    so that every component sequence decodes to exactly these segments."""
    import skillseq as ss
    from skillseq.geometry import manifold
    rests = [np.array([0.0, 0, 0, 1, 0, 0, 0, 0.04]), np.array([0.3, 0, 0, 0, 1, 0, 0, 0.0]),
             np.array([0.3, 0.3, 0.2, 0, 0, 1, 0, 0.08])]
    robot = np.concatenate([manifold.exp(np.tile(rest, (n, 1)), 1e-4 * rng.normal(size=(n, 7)))
                            for rest, n in zip(rests, durations)])
    return ss.Demonstration(robot=robot, objects={"box": np.tile([0.1, 0.2, 0.0, 1, 0, 0, 0], (len(robot), 1))}, dt=dt)


@pytest.mark.parametrize("sigma_min", [2.0, 5.0])
def test_duration_std_is_the_root_of_variance_plus_sigma_min_squared(sigma_min):
    """Known answer: segments of (20, 24, 28), (10, 10, 10) and (30, 36, 30) steps give
    σ_D = √(var + σ_min²) with the ML variance, e.g. √(32/3 + 4) = 3.830 for the first component where
    std + σ_min would be 5.266 and max(std, σ_min) 3.266."""
    import skillseq as ss
    from skillseq.models.learning import LearningOptions
    rng = np.random.default_rng(0)
    segments = np.array([[20, 10, 30], [24, 10, 36], [28, 10, 30]])
    demos = [_dwell_demonstration(rng, row) for row in segments]
    skill = ss.Skill.learn("dwell", demos, ["box"], 3, seed=0, options=LearningOptions(min_duration_std=sigma_min))
    order = np.argsort(skill.model.factor_means[:, 0, 0] + skill.model.factor_means[:, 0, 1])   # rest 0, 1, 2
    np.testing.assert_allclose(skill.model.duration_mean[order], segments.mean(axis=0), rtol=0, atol=1e-12)
    expected = np.sqrt(segments.var(axis=0) + sigma_min**2)
    np.testing.assert_allclose(skill.model.duration_std[order], expected, rtol=0, atol=1e-12)
