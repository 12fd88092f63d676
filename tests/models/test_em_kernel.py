"""The compiled EM iteration of learning (skillseq.models.em_kernel) against its plain numpy references and
against formulas written here: emissions, forward–backward and the M-step's means and covariances."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp
from scipy.stats import multivariate_normal

from skillseq.geometry import manifold
from skillseq.models import em_kernel, hmm
from skillseq.models.learning import padded_emissions, padded_emissions_reference
from skillseq.stats import gaussian
from tests.conftest import random_robot_states, random_spd


def _random_chain(rng, n_states, sparsity):
    """A transition matrix with about ``sparsity`` of its entries zero (each row keeps at least one)."""
    trans = rng.dirichlet(np.ones(n_states), size=n_states)
    trans[rng.random((n_states, n_states)) < sparsity] = 0.0
    trans[np.arange(n_states), rng.integers(n_states, size=n_states)] += 0.1
    return trans / trans.sum(axis=1, keepdims=True)


def _brute_force(log_emission, init, trans):
    """log p(ξ), γ and the expected transition counts of one short sequence by enumerating every path."""
    horizon, n_states = log_emission.shape
    with np.errstate(divide="ignore"):
        log_init, log_trans = np.log(init), np.log(trans)
    paths = np.stack(np.meshgrid(*[np.arange(n_states)] * horizon, indexing="ij"), -1).reshape(-1, horizon)
    scores = log_init[paths[:, 0]] + log_emission[np.arange(horizon), paths].sum(axis=1)
    scores += log_trans[paths[:, :-1], paths[:, 1:]].sum(axis=1)
    total = logsumexp(scores)
    weights = np.exp(scores - total)
    gamma = np.zeros((horizon, n_states))
    counts = np.zeros((n_states, n_states))
    for path, weight in zip(paths, weights):
        gamma[np.arange(horizon), path] += weight
        np.add.at(counts, (path[:-1], path[1:]), weight)
    return total, gamma, counts


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n_states=st.integers(1, 9), sparsity=st.floats(0.0, 0.9),
       blocked=st.booleans())
def test_property_forward_backward_equals_the_numpy_reference(seed, n_states, sparsity, blocked):
    """Random sparse chains, sequences of different lengths, and (``blocked``) whole states made impossible
    for a sequence (−∞ emissions, as a demonstration kept on its instance's chain)."""
    rng = np.random.default_rng(seed)
    trans = _random_chain(rng, n_states, sparsity)
    init = rng.dirichlet(np.ones(n_states))
    lengths = rng.integers(1, 30, size=rng.integers(1, 5))
    log_emission = rng.normal(scale=20.0, size=(len(lengths), lengths.max(), n_states))
    if blocked and n_states > 1:
        for m in range(len(lengths)):
            log_emission[m, :, rng.random(n_states) < 0.4] = -np.inf
    with np.errstate(invalid="ignore"):         # the reference's NaN posteriors of an impossible sequence
        expected = hmm.forward_backward_reference(log_emission, lengths, init, trans)
    result = hmm.forward_backward(log_emission, lengths, init, trans)
    np.testing.assert_allclose(result.log_likelihood, expected.log_likelihood, rtol=1e-12, atol=1e-9)
    finite = np.isfinite(expected.log_likelihood)
    np.testing.assert_allclose(result.gamma[finite], expected.gamma[finite], atol=1e-10)
    if finite.all():
        np.testing.assert_allclose(result.transition_counts, expected.transition_counts, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n_states=st.integers(1, 3), horizon=st.integers(1, 6))
def test_property_forward_backward_equals_enumerating_every_path(seed, n_states, horizon):
    rng = np.random.default_rng(seed)
    trans = _random_chain(rng, n_states, 0.4)
    init = rng.dirichlet(np.ones(n_states))
    log_emission = rng.normal(scale=3.0, size=(1, horizon, n_states))
    total, gamma, counts = _brute_force(log_emission[0], init, trans)
    result = hmm.forward_backward(log_emission, np.array([horizon]), init, trans)
    np.testing.assert_allclose(result.log_likelihood[0], total, rtol=1e-12)
    np.testing.assert_allclose(result.gamma[0], gamma, atol=1e-12)
    np.testing.assert_allclose(result.transition_counts, counts, atol=1e-12)


def _model(rng, n_components, n_frames):
    means = np.stack([random_robot_states(rng, n_frames) for _ in range(n_components)])       # (K, P, 8)
    covariances = np.stack([[random_spd(rng, 7) * rng.uniform(0.01, 1.0) for _ in range(n_frames)]
                            for _ in range(n_components)])
    return means, covariances


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n_components=st.integers(1, 6), n_frames=st.integers(1, 3),
       grouped=st.booleans())
def test_property_emissions_equal_the_reference_and_the_density_formula(seed, n_components, n_frames, grouped):
    rng = np.random.default_rng(seed)
    means, covariances = _model(rng, n_components, n_frames)
    lengths = rng.integers(1, 12, size=rng.integers(1, 5))
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    by_frame = np.stack([random_robot_states(rng, offsets[-1]) for _ in range(n_frames)])   # (P, N, 8)
    groups = None
    if grouped and len(lengths) > 1 and n_components > 1:
        demos = rng.permutation(len(lengths))
        components = rng.permutation(n_components)
        groups = ((demos[:1], components[:1]), (demos[1:], components[1:]))
    result = padded_emissions(by_frame, means, covariances, offsets, groups)
    np.testing.assert_allclose(result, padded_emissions_reference(by_frame, means, covariances, offsets, groups),
                               rtol=1e-10, atol=1e-8)
    # log b_k(t) = Σ_p log N(Log_μ(ξ) | 0, Σ) in the tangent space (scipy), written out here
    allowed = np.ones((len(lengths), n_components), dtype=bool)
    if groups is not None:
        allowed[:] = False
        for demos, components in groups:
            allowed[np.ix_(demos, components)] = True
    for m, length in enumerate(lengths):
        for k in range(n_components):
            if not allowed[m, k]:
                assert np.all(result[m, :, k] == -np.inf)
                continue
            expected = sum(multivariate_normal(np.zeros(7), covariances[k, p]).logpdf(
                manifold.log(means[k, p], by_frame[p, offsets[m]:offsets[m + 1]])) for p in range(n_frames))
            np.testing.assert_allclose(result[m, :length, k], np.atleast_1d(expected), rtol=1e-10, atol=1e-8)
            assert np.all(result[m, length:, k] == 0.0)


def _weighted_points(rng, n_components, n_samples, n_frames):
    """Points clustered about K centres (orientations within ~0.3 rad) and concentrated weights (K, N)."""
    centres = np.stack([random_robot_states(rng, n_frames) for _ in range(n_components)])
    points = np.empty((n_frames, n_samples, 8))
    owner = rng.integers(n_components, size=n_samples)
    for p in range(n_frames):
        tangent = rng.normal(scale=[0.05] * 3 + [0.15] * 3 + [0.01], size=(n_samples, 7))
        points[p] = manifold.exp(centres[owner, p], tangent)
    weights = rng.random((n_components, n_samples)) * 1e-3
    weights[owner, np.arange(n_samples)] = rng.uniform(0.5, 1.0, n_samples)
    weights[:, rng.random(n_samples) < 0.2] = 0.0
    weights[np.arange(n_components), rng.integers(n_samples, size=n_components)] = 1.0     # no empty row
    return centres, points, weights


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n_components=st.integers(1, 5), n_frames=st.integers(1, 3),
       steps=st.integers(1, 4))
def test_property_components_equal_the_numpy_means_and_covariances(seed, n_components, n_frames, steps):
    rng = np.random.default_rng(seed)
    centres, points, weights = _weighted_points(rng, n_components, 40, n_frames)
    start = manifold.exp(centres, rng.normal(scale=0.1, size=centres.shape[:-1] + (7,)))
    regularization = gaussian.TRAJECTORY_REGULARIZATION
    means, covariances = em_kernel.components(points, weights, start, gaussian.WEIGHT_FLOOR, steps, regularization)
    for p in range(n_frames):
        expected_means = gaussian.karcher_means(points[p], weights, start[:, p].copy(), steps, tol=0.0, warn=False)
        np.testing.assert_allclose(means[:, p], expected_means, atol=1e-12)
        expected = gaussian.weighted_covariances(points[p], expected_means, weights, regularization)
        np.testing.assert_allclose(covariances[:, p], expected, atol=1e-12)


def test_converged_components_are_the_weighted_karcher_mean_and_covariance(rng):
    """After enough Gauss–Newton steps, Σ_n w_n Log_μ(x_n) = 0 and Σ = Σ_n w_n e_n e_nᵀ + diag(λ), from the
    definitions (weights normalized per component)."""
    centres, points, weights = _weighted_points(rng, 3, 60, 2)
    regularization = np.full(7, 1e-6)
    means, covariances = em_kernel.components(points, weights, centres, 0.0, 60, regularization)
    for k in range(3):
        w = weights[k] / weights[k].sum()
        for p in range(2):
            errors = manifold.log(means[k, p], points[p])
            np.testing.assert_allclose(w @ errors, 0.0, atol=1e-12)
            np.testing.assert_allclose(covariances[k, p], (w[:, None] * errors).T @ errors + np.diag(regularization),
                                       atol=1e-12)


def test_learning_reaches_the_same_likelihood_with_the_numpy_iteration(monkeypatch):
    """EM on a synthetic two-instance skill with the compiled iteration, and again with every compiled
    step replaced by its numpy reference: the same number of iterations, likelihoods to 1e-9 relative and
    the same decoded sequences."""
    import skillseq as ss
    from skillseq import synthetic
    from skillseq.models import learning

    demos = synthetic.approach_demonstrations(8, synthetic.INSTANCES[:2], seed=3, n_samples=60)
    local = [ss.skill.local_trajectories(d, ["cap"]) for d in demos]
    compiled = learning.learn_tphsmm(local, ["cap"], 8, branches=2)

    def reference_components(by_frame, weights, previous, floor, steps, regularization):
        means = np.stack([gaussian.karcher_means(by_frame[p], weights, previous[:, p].copy(), steps, warn=False)
                          for p in range(len(by_frame))], axis=1)
        covariances = np.stack([gaussian.weighted_covariances(by_frame[p], means[:, p], weights, regularization)
                                for p in range(len(by_frame))], axis=1)
        return means, covariances

    monkeypatch.setattr(learning, "padded_emissions", learning.padded_emissions_reference)
    monkeypatch.setattr(learning.hmm, "forward_backward", learning.hmm.forward_backward_reference)
    monkeypatch.setattr(learning.em_kernel, "components", reference_components)
    reference = learning.learn_tphsmm(local, ["cap"], 8, branches=2)
    assert len(compiled.log_likelihoods) == len(reference.log_likelihoods) > 5
    np.testing.assert_allclose(compiled.log_likelihoods, reference.log_likelihoods, rtol=1e-9)
    for a, b in zip(compiled.sequences, reference.sequences):
        np.testing.assert_array_equal(a, b)
