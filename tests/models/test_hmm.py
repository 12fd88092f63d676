"""Cross-check of the log-space HMM recursions used in learning against hmmlearn (an independent library)."""

import numpy as np
import pytest
from hmmlearn import hmm as hmmlearn_hmm
from scipy.stats import multivariate_normal

from skillseq.models import hmm


def _random_gaussian_hmm(rng, n_states=4, dim=2, sparse=False):
    model = hmmlearn_hmm.GaussianHMM(n_components=n_states, covariance_type="full", init_params="", params="")
    model.startprob_ = rng.dirichlet(np.ones(n_states))
    trans = rng.dirichlet(np.ones(n_states), size=n_states)
    if sparse:  # left-right with self-transitions, as the k-bins initialization of a skill
        trans = np.triu(trans) * (np.triu(np.ones((n_states, n_states))) - np.triu(np.ones((n_states, n_states)), 2))
        trans[-1, -1] = 1.0
        trans /= trans.sum(axis=1, keepdims=True)
    model.transmat_ = trans
    model.means_ = rng.normal(scale=2.0, size=(n_states, dim))
    model.covars_ = np.stack([np.eye(dim) * rng.uniform(0.3, 1.5) for _ in range(n_states)])
    return model


def _log_emission(model, x):
    return np.stack([multivariate_normal(m, c).logpdf(x) for m, c in zip(model.means_, model.covars_)], axis=1)


def _sampled_padded(model, rng, sizes):
    """Sequences of the given lengths sampled from ``model``, their lengths and padded log-emissions."""
    sequences = [model.sample(n, random_state=int(rng.integers(1 << 30)))[0] for n in sizes]
    lengths = np.array([len(s) for s in sequences])
    padded = np.zeros((len(sizes), lengths.max(), model.n_components))
    for m, x in enumerate(sequences):
        padded[m, :len(x)] = _log_emission(model, x)
    return sequences, lengths, padded


@pytest.mark.parametrize("sparse", [False, True])
def test_forward_backward_matches_hmmlearn(rng, sparse):
    model = _random_gaussian_hmm(rng, sparse=sparse)
    sequences, lengths, padded = _sampled_padded(model, rng, (30, 45, 12))
    posteriors = hmm.forward_backward(padded, lengths, model.startprob_, model.transmat_)
    for m, x in enumerate(sequences):
        log_likelihood, gamma = model.score_samples(x)
        np.testing.assert_allclose(posteriors.log_likelihood[m], log_likelihood, rtol=1e-10)
        np.testing.assert_allclose(posteriors.gamma[m, :len(x)], gamma, atol=1e-9)
        assert np.all(posteriors.gamma[m, len(x):] == 0)
    # one Baum-Welch step of hmmlearn on the transitions only = our expected counts, row-normalized
    stepped = _random_gaussian_hmm(np.random.default_rng(0), sparse=sparse)
    for name in ("startprob_", "transmat_", "means_", "covars_"):
        setattr(stepped, name, getattr(model, name).copy())
    stepped.set_params(n_iter=1, params="t", tol=-np.inf, implementation="log")
    stepped.fit(np.concatenate(sequences), lengths)
    counts = posteriors.transition_counts
    np.testing.assert_allclose(counts / counts.sum(axis=1, keepdims=True), stepped.transmat_, atol=1e-9)

def test_viterbi_matches_hmmlearn(rng):
    for _ in range(5):
        model = _random_gaussian_hmm(rng)
        x, _ = model.sample(40, random_state=int(rng.integers(1 << 30)))
        expected_score, expected_path = model.decode(x, algorithm="viterbi")
        path, score = hmm.viterbi(_log_emission(model, x), model.startprob_, model.transmat_)
        np.testing.assert_array_equal(path, expected_path)
        np.testing.assert_allclose(score, expected_score, rtol=1e-10)


def test_forward_backward_survives_unreachable_emissions():
    """A left-right chain whose only likely emission is far ahead must give finite posteriors, not NaN."""
    trans = np.array([[0.9, 0.1, 0.0], [0.0, 0.9, 0.1], [0.0, 0.0, 1.0]])
    emission = np.full((1, 6, 3), -2000.0)
    emission[0, :, 2] = 0.0
    posteriors = hmm.forward_backward(emission, np.array([6]), np.array([1.0, 0.0, 0.0]), trans)
    assert np.all(np.isfinite(posteriors.gamma))
    np.testing.assert_allclose(posteriors.gamma[0].sum(axis=1), 1.0, atol=1e-9)


@pytest.mark.parametrize("sparse", [False, True])
def test_batched_viterbi_matches_hmmlearn_on_padded_sequences(rng, sparse):
    model = _random_gaussian_hmm(rng, sparse=sparse)
    sequences, lengths, padded = _sampled_padded(model, rng, (40, 17, 33))
    paths = hmm.viterbi_batch(padded, lengths, model.startprob_, model.transmat_)
    for path, x in zip(paths, sequences):
        _, expected = model.decode(x, algorithm="viterbi")
        np.testing.assert_array_equal(path, expected)
