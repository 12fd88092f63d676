"""KL divergences and eq. (4) transition weights (docs/theory.md §10, §16 checks 8 and 12)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy import stats as scipy_stats

from skillseq.errors import InvalidInput, NumericalError
from skillseq.geometry import frames, manifold
from skillseq.stats import kl
from tests.conftest import random_poses, random_robot_states, random_spd


def naive_kl(m0, s0, m1, s1):
    """Textbook formula with explicit inverses, as an independent reference."""
    d = len(m0)
    inv1 = np.linalg.inv(s1)
    delta = m1 - m0
    return 0.5 * (np.trace(inv1 @ s0) + delta @ inv1 @ delta - d
                  + np.linalg.slogdet(s1)[1] - np.linalg.slogdet(s0)[1])


def random_gmm(rng, n, on_manifold=True, d=7):
    weights = rng.dirichlet(np.ones(n))
    means = random_robot_states(rng, n) if on_manifold else rng.normal(size=(n, d))
    covs = np.stack([random_spd(rng, d, 0.1) for _ in range(n)])
    return weights, means, covs


# ---------------------------------------------------------------- check 8: single Gaussians


def test_kl_of_a_gaussian_with_itself_is_zero(rng):
    mean, cov = rng.normal(size=5), random_spd(rng, 5)
    assert kl.kl_gaussian(mean, cov, mean, cov) == pytest.approx(0.0, abs=1e-9)
    mu, sigma = random_robot_states(rng, 1)[0], random_spd(rng, 7)
    assert kl.kl_manifold(mu, sigma, mu, sigma) == pytest.approx(0.0, abs=1e-9)


def test_one_dimensional_number():
    """KL(N(0,1) ‖ N(1,2)) = ½[½ + ½ − 1 + ln 2] = ½ ln 2."""
    value = kl.kl_gaussian(np.array([0.0]), np.array([[1.0]]), np.array([1.0]), np.array([[2.0]]))
    assert value == pytest.approx(0.5 * np.log(2.0), abs=1e-12)
    assert value == pytest.approx(0.3465736, abs=1e-7)


def test_matches_textbook_formula_and_is_batched(rng):
    m0, m1 = rng.normal(size=(4, 6)), rng.normal(size=(4, 6))
    s0 = np.stack([random_spd(rng, 6) for _ in range(4)])
    s1 = np.stack([random_spd(rng, 6) for _ in range(4)])
    batched = kl.kl_gaussian(m0, s0, m1, s1)
    assert batched.shape == (4,)
    np.testing.assert_allclose(batched, [naive_kl(*args) for args in zip(m0, s0, m1, s1)], rtol=1e-10)


def test_agrees_with_monte_carlo():
    """E_{x~N₀}[log N₀(x) − log N₁(x)] estimated with scipy densities (seeded, loose tolerance)."""
    rng = np.random.default_rng(7)
    m0, m1 = np.array([0.0, 0.5, -0.2]), np.array([0.3, 0.0, 0.1])
    s0, s1 = random_spd(rng, 3), random_spd(rng, 3, 1.5)
    samples = rng.multivariate_normal(m0, s0, size=200_000)
    estimate = np.mean(scipy_stats.multivariate_normal(m0, s0).logpdf(samples)
                       - scipy_stats.multivariate_normal(m1, s1).logpdf(samples))
    assert kl.kl_gaussian(m0, s0, m1, s1) == pytest.approx(estimate, rel=0.02, abs=0.01)


def _spd_from(values: np.ndarray, d: int) -> np.ndarray:
    factor = values.reshape(d, d)
    return factor @ factor.T / d + 0.05 * np.eye(d)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 5).flatmap(lambda d: st.tuples(
    st.just(d),
    hnp.arrays(float, 2 * d, elements=st.floats(-3, 3)),
    hnp.arrays(float, 2 * d * d, elements=st.floats(-2, 2)))))
def test_kl_is_non_negative_property(case):
    d, means, factors = case
    m0, m1 = means[:d], means[d:]
    s0, s1 = _spd_from(factors[:d * d], d), _spd_from(factors[d * d:], d)
    value = kl.kl_gaussian(m0, s0, m1, s1)
    assert value >= 0.0
    # The clip at 0 only absorbs rounding: the unclipped reference agrees.
    assert value == pytest.approx(max(naive_kl(m0, s0, m1, s1), 0.0), rel=1e-7, abs=1e-8)


def test_manifold_kl_is_the_tangent_space_formula(rng):
    mu0, mu1 = random_robot_states(rng, 2)
    s0, s1 = random_spd(rng, 7, 0.1), random_spd(rng, 7, 0.2)
    gamma = manifold.transport(mu1, mu0)
    expected = naive_kl(np.zeros(7), s0, manifold.log(mu0, mu1), gamma @ s1 @ gamma.T)
    assert kl.kl_manifold(mu0, s0, mu1, s1) == pytest.approx(expected, rel=1e-10)


def test_manifold_kl_invariant_under_common_frame_action(rng):
    """Check 8: KL_M(T f ‖ T g) = KL_M(f ‖ g) with T = (f_X, A_X · A_Xᵀ), for robot states and poses."""
    for point_dim, points in ((8, random_robot_states(rng, 20)), (7, random_poses(rng, 20))):
        d = point_dim - 1
        mu0, mu1 = points[:10], points[10:]
        s0 = np.stack([random_spd(rng, d, 0.3) for _ in range(10)])
        s1 = np.stack([random_spd(rng, d, 0.3) for _ in range(10)])
        frame = random_poses(rng, 10)
        jac = frames.tangent_jacobian(frame, point_dim)
        moved = kl.kl_manifold(frames.to_world(frame, mu0), jac @ s0 @ np.swapaxes(jac, -1, -2),
                               frames.to_world(frame, mu1), jac @ s1 @ np.swapaxes(jac, -1, -2))
        np.testing.assert_allclose(moved, kl.kl_manifold(mu0, s0, mu1, s1), rtol=1e-9, atol=1e-9)


def test_manifold_kl_ignores_quaternion_sign(rng):
    mu0, mu1 = random_robot_states(rng, 2)
    s0, s1 = random_spd(rng, 7), random_spd(rng, 7)
    flipped = mu1.copy()
    flipped[3:7] *= -1
    assert kl.kl_manifold(mu0, s0, flipped, s1) == pytest.approx(kl.kl_manifold(mu0, s0, mu1, s1), rel=1e-10)


def test_singular_covariance_is_regularized_or_rejected():
    singular = np.diag([1.0, 1.0, 0.0])
    value = kl.kl_gaussian(np.zeros(3), np.eye(3), np.zeros(3), singular)
    assert np.isfinite(value) and value > 0
    # One bad matrix in a batch is regularized alone; the others are unchanged.
    batch = kl.kl_gaussian(np.zeros((2, 3)), np.eye(3), np.zeros((2, 3)), np.stack([singular, 2 * np.eye(3)]))
    assert batch[1] == pytest.approx(naive_kl(np.zeros(3), np.eye(3), np.zeros(3), 2 * np.eye(3)), rel=1e-12)
    with pytest.raises(NumericalError, match="cov1"):
        kl.kl_gaussian(np.zeros(2), np.eye(2), np.zeros(2), -np.eye(2))


# ---------------------------------------------------------------- check 8: GMMs


@pytest.mark.parametrize("on_manifold", [True, False])
def test_variational_kl_of_gmm_with_itself_is_zero(rng, on_manifold):
    for n in (1, 2, 5):
        gmm = random_gmm(rng, n, on_manifold)
        assert kl.kl_gmm_variational(*gmm, *gmm) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("on_manifold", [True, False])
def test_single_component_gmm_divergences_equal_the_exact_kl(rng, on_manifold):
    w0, m0, s0 = random_gmm(rng, 1, on_manifold)
    w1, m1, s1 = random_gmm(rng, 1, on_manifold)
    exact = (kl.kl_manifold if on_manifold else kl.kl_gaussian)(m0[0], s0[0], m1[0], s1[0])
    assert exact > 0.1
    assert kl.kl_gmm_variational(w0, m0, s0, w1, m1, s1) == pytest.approx(exact, rel=1e-12)
    assert kl.kl_gmm_matched(w0, m0, s0, w1, m1, s1) == pytest.approx(exact, rel=1e-12)


def test_gmm_divergences_against_hand_computation(rng):
    """Two-component Euclidean GMMs: the formulas of docs/theory.md §10 written out with explicit loops."""
    pi, mf, sf = random_gmm(rng, 2, on_manifold=False, d=3)
    omega, mg, sg = random_gmm(rng, 3, on_manifold=False, d=3)
    d_var = 0.0
    d_mb = 0.0
    for a in range(2):
        num = sum(pi[b] * np.exp(-naive_kl(mf[a], sf[a], mf[b], sf[b])) for b in range(2))
        kls = [naive_kl(mf[a], sf[a], mg[b], sg[b]) for b in range(3)]
        den = sum(omega[b] * np.exp(-kls[b]) for b in range(3))
        d_var += pi[a] * np.log(num / den)
        m = int(np.argmin([kls[b] - np.log(omega[b]) for b in range(3)]))
        d_mb += pi[a] * (kls[m] + np.log(pi[a] / omega[m]))
    assert kl.kl_gmm_variational(pi, mf, sf, omega, mg, sg) == pytest.approx(d_var, rel=1e-9)
    assert kl.kl_gmm_matched(pi, mf, sf, omega, mg, sg) == pytest.approx(d_mb, rel=1e-9)


def test_gmm_kl_with_far_components_stays_finite(rng):
    """Huge KLs underflow exp(−KL); logsumexp must keep the result finite."""
    w, m, s = random_gmm(rng, 2, on_manifold=False, d=2)
    far = m + 1e4
    tight = s * 1e-6
    value = kl.kl_gmm_variational(w, m, tight, w, far, tight)
    assert np.isfinite(value) and value > 1e10
    assert np.isfinite(kl.kl_gmm_matched(w, m, tight, w, far, tight))


def test_gmm_zero_weights_are_allowed(rng):
    w, m, s = random_gmm(rng, 3, on_manifold=True)
    w = np.array([0.5, 0.0, 0.5])
    assert kl.kl_gmm_variational(w, m, s, w, m, s) == pytest.approx(0.0, abs=1e-9)
    assert np.isfinite(kl.kl_gmm_matched(w, m, s, w, m, s))


def test_gmm_bad_inputs_raise(rng):
    w, m, s = random_gmm(rng, 2, on_manifold=True)
    with pytest.raises(InvalidInput, match="weights"):
        kl.kl_gmm_variational(-w, m, s, w, m, s)
    with pytest.raises(InvalidInput, match="different spaces"):
        kl.kl_gmm_variational(w, m, s, w, m[:, :7], s[:, :6, :6])
    with pytest.raises(InvalidInput):
        kl.kl_gmm_matched(w, m[:, :5], s[:, :3, :3], w, m, s)


# ---------------------------------------------------------------- eq. (4), check 12


def test_paper_weights_rows_sum_to_one(rng):
    costs = rng.uniform(0, 50, size=(4, 3))
    weights = np.exp(kl.transition_log_weights(costs))
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(weights, np.exp(-costs) / np.exp(-costs).sum(axis=1, keepdims=True), rtol=1e-9)


def test_identical_conditions_get_the_largest_probability(rng):
    """Check 12: if Γ_T,₁(k_f) equals Γ_1,₂(k_i) in all common frames, k_i gets the largest ã."""
    frames_common = ["g", "cap"]
    final = {p: (random_robot_states(rng, 1), random_spd(rng, 7, 0.01)[None]) for p in frames_common}
    initial = [{p: (random_robot_states(rng, 1), random_spd(rng, 7, 0.01)[None]) for p in frames_common}
               for _ in range(3)]
    initial[1] = final  # initial component 1 is exactly the final condition
    costs = np.array([[sum(kl.kl_gmm_variational(np.ones(1), *final[p], np.ones(1), *cond[p]) for p in frames_common)
                       for cond in initial]])
    for mode in ("paper", "feasibility"):
        log_w = kl.transition_log_weights(costs, temperature=5.0, mode=mode)
        assert int(np.argmax(log_w[0])) == 1
    # Identical Gaussians cost exactly 0, so the unnormalized weight is exactly 1.
    assert costs[0, 1] == pytest.approx(0.0, abs=1e-9)
    assert kl.transition_log_weights(costs, mode="feasibility")[0, 1] == pytest.approx(0.0, abs=1e-9)


def test_feasibility_weights_are_at_most_one_and_unnormalized(rng):
    costs = np.concatenate([rng.uniform(0, 10, size=(3, 2)), [[-1e-3, 0.0]]])
    log_w = kl.transition_log_weights(costs, temperature=2.0, mode="feasibility")
    assert np.all(log_w <= 0.0)
    np.testing.assert_allclose(log_w[:3], -costs[:3] / 2.0)
    np.testing.assert_array_equal(log_w[3], [0.0, 0.0])  # slightly negative D_var is clipped: weight 1
    # A single initial component: paper mode passes everything, feasibility mode penalizes a bad match.
    single = np.array([[0.1], [30.0]])
    np.testing.assert_allclose(kl.transition_log_weights(single), 0.0)
    assert kl.transition_log_weights(single, mode="feasibility")[1, 0] == pytest.approx(-30.0)


def test_temperature_softens():
    costs = np.array([[10.0, 20.0]])
    hard = np.exp(kl.transition_log_weights(costs))[0]
    soft = np.exp(kl.transition_log_weights(costs, temperature=10.0))[0]
    assert hard[1] < soft[1] < 0.5


def test_pruning():
    costs = np.array([[0.0, 1.0, 8.0], [0.0, 0.0, 0.0]])
    log_w = kl.transition_log_weights(costs, prune_below=0.01)
    weights = np.exp(log_w)
    assert log_w[0, 2] == -np.inf
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(weights[0, :2], np.exp([0.0, -1.0]) / np.exp([0.0, -1.0]).sum())
    # The row maximum survives even an extreme threshold in paper mode.
    strict = np.exp(kl.transition_log_weights(costs, prune_below=0.9))
    np.testing.assert_allclose(strict[0], [1.0, 0.0, 0.0])
    np.testing.assert_allclose(strict[1], [1 / 3] * 3)
    # Feasibility mode prunes without renormalizing, possibly a whole row.
    feasible = kl.transition_log_weights(np.array([[0.5, 9.0], [9.0, 9.0]]), mode="feasibility", prune_below=0.01)
    np.testing.assert_allclose(feasible[0], [-0.5, -np.inf])
    assert np.all(feasible[1] == -np.inf)


def test_infinite_costs_and_bad_arguments():
    log_w = kl.transition_log_weights(np.array([[np.inf, 1.0]]))
    np.testing.assert_allclose(log_w, [[-np.inf, 0.0]])
    with pytest.raises(InvalidInput, match="no finite cost"):
        kl.transition_log_weights(np.array([[np.inf, np.inf]]))
    with pytest.raises(InvalidInput, match="mode"):
        kl.transition_log_weights(np.zeros((1, 2)), mode="bogus")
    with pytest.raises(InvalidInput, match="temperature"):
        kl.transition_log_weights(np.zeros((1, 2)), temperature=0.0)
    with pytest.raises(InvalidInput, match="NaN"):
        kl.transition_log_weights(np.array([[np.nan, 0.0]]))
