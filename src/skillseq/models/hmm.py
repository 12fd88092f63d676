"""HMM inference in log space for learning: forward–backward and Viterbi (docs/theory.md §6.4, §6.5).

These are the standard (self-transition) HMM recursions used while learning a TP-HSMM; planning with
explicit durations and missing observations is :func:`skillseq.planning.hsmm_viterbi`.
Several demonstrations of different lengths are processed together, padded to the longest.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skillseq.models import em_kernel
from skillseq.stats.logspace import log_probabilities, logsumexp


@dataclass(frozen=True)
class Posteriors:
    """Result of :func:`forward_backward` for M sequences padded to length T over K states.

    Attributes:
        gamma: ``(M, T, K)`` state posteriors γ_t(k) (zero on padding).
        transition_counts: ``(K, K)`` expected transitions ``Σ_m Σ_t ζ_t(h, k)``.
        log_likelihood: ``(M,)`` log p(ξ^m | Θ).
    """

    gamma: np.ndarray
    transition_counts: np.ndarray
    log_likelihood: np.ndarray


def forward_backward(log_emission: np.ndarray, lengths: np.ndarray, init: np.ndarray, trans: np.ndarray) -> Posteriors:
    """Log-space forward–backward (Baum–Welch E-step), docs/theory.md §6.4, compiled
    (:func:`skillseq.models.em_kernel.forward_backward`); the recursion, arguments and result of
    :func:`forward_backward_reference`, equal to it up to rounding."""
    lengths = np.ascontiguousarray(lengths, dtype=np.int64)
    n_states = len(init)
    target, source = np.nonzero(trans.T)                       # grouped by destination
    out_source, out_target = np.nonzero(trans)                 # grouped by source
    in_start = np.searchsorted(target, np.arange(n_states + 1))
    out_start = np.searchsorted(out_source, np.arange(n_states + 1))
    gamma, zeta, log_likelihood = em_kernel.forward_backward(
        np.ascontiguousarray(log_emission, dtype=float), lengths, log_probabilities(init), in_start, source,
        np.log(trans[source, target]), out_start, out_target, np.log(trans[out_source, out_target]))
    counts = np.zeros((n_states, n_states))
    counts[source, target] = zeta
    return Posteriors(gamma=gamma, transition_counts=counts, log_likelihood=log_likelihood)


def forward_backward_reference(log_emission: np.ndarray, lengths: np.ndarray, init: np.ndarray,
                               trans: np.ndarray) -> Posteriors:
    """Log-space forward–backward (Baum–Welch E-step), docs/theory.md §6.4, in plain numpy (the reference
    of the compiled :func:`forward_backward`).

    ``ℓα_1(k) = log π_k + log b_k(1)``, ``ℓα_t(k) = log b_k(t) + logsumexp_h(ℓα_{t−1}(h) + log a_hk)``;
    ``ℓβ_T(k) = 0``, ``ℓβ_t(h) = logsumexp_k(log a_hk + log b_k(t+1) + ℓβ_{t+1}(k))``.
    Every logsumexp is exact (shifted per destination), and runs over the nonzero transitions only,
    so a left-right chain costs O(K) per step instead of O(K²).

    Args:
        log_emission: ``(M, T, K)`` log b_k(t) (values past a sequence's length are ignored).
        lengths: ``(M,)`` sequence lengths T_m ≤ T.
        init: ``(K,)`` π; trans: ``(K, K)`` a (rows sum to 1, self-transitions allowed).
    """
    n_sequences, horizon, n_states = log_emission.shape
    lengths = np.asarray(lengths)
    forward_edges, backward_edges = _Edges(trans), _Edges(trans.T)
    log_alpha = np.empty_like(log_emission)
    log_beta = np.zeros_like(log_emission)
    log_alpha[:, 0] = log_probabilities(init) + log_emission[:, 0]
    for t in range(1, horizon):
        log_alpha[:, t] = log_emission[:, t] + forward_edges.propagate(log_alpha[:, t - 1])
    for t in range(horizon - 2, -1, -1):
        backward = backward_edges.propagate(log_emission[:, t + 1] + log_beta[:, t + 1])
        log_beta[:, t] = np.where((t < lengths - 1)[:, None], backward, 0.0)
    last = log_alpha[np.arange(n_sequences), lengths - 1]
    log_likelihood = logsumexp(last, axis=1)
    inside = np.arange(horizon)[None, :] < lengths[:, None]                           # (M, T)
    # masked before exp: past a sequence's length ℓα runs on over padding and may exceed log p(ξ)
    gamma = np.exp(np.where(inside[..., None], log_alpha + log_beta - log_likelihood[:, None, None], -np.inf))
    # ζ_t(h, k) on the edges only: (M, T−1, E)
    has_successor = (np.arange(horizon - 1)[None, :] < (lengths - 1)[:, None])
    source, target = forward_edges.source, forward_edges.target
    log_zeta = (log_alpha[:, :-1, source] + forward_edges.log_weight
                + (log_emission[:, 1:] + log_beta[:, 1:])[:, :, target] - log_likelihood[:, None, None])
    zeta = np.exp(np.where(has_successor[..., None], log_zeta, -np.inf)).sum(axis=(0, 1))
    counts = np.zeros((n_states, n_states))
    counts[source, target] = zeta
    return Posteriors(gamma=gamma, transition_counts=counts, log_likelihood=log_likelihood)


class _Edges:
    """The nonzero entries of a transition matrix, grouped by destination, for exact log-space products.

    Every destination's incoming edges are padded to the largest in-degree D (padding weighs −inf), so
    one step is a gather ``(M, K, D)``, a max and a sum over D: a few array operations per time step
    whatever the structure (a left-right chain has D = 2, a dense matrix D = K)."""

    def __init__(self, matrix: np.ndarray) -> None:
        target, source = np.nonzero(matrix.T)          # sorted by destination, then source
        self.source, self.target = source, target
        self.log_weight = np.log(matrix[source, target])
        self.n_states = matrix.shape[0]
        in_degree = np.bincount(target, minlength=self.n_states)
        width = max(int(in_degree.max(initial=0)), 1)
        slot = np.arange(len(target)) - np.concatenate([[0], np.cumsum(in_degree)])[target]
        self.padded_source = np.zeros((self.n_states, width), dtype=int)
        self.padded_weight = np.full((self.n_states, width), -np.inf)
        self.padded_source[target, slot] = source
        self.padded_weight[target, slot] = self.log_weight

    def propagate(self, log_values: np.ndarray) -> np.ndarray:
        """``log(exp(v) @ A)`` row-wise for ``v (M, K)``: each destination is shifted by its own largest
        term, so no reachable term underflows (a per-row shift would lose states whose mass is below
        e⁻⁷⁴⁵ of the row's maximum, although later emissions can make them likely again)."""
        terms = log_values[:, self.padded_source]                                     # (M, K, D)
        terms += self.padded_weight
        # a destination no term reaches keeps a finite shift, so that it comes out as log(0) = −∞
        peak = np.maximum(terms.max(axis=2), -1e300)
        terms -= peak[..., None]
        np.exp(terms, out=terms)
        with np.errstate(divide="ignore"):
            result = np.log(terms.sum(axis=2))
        result += peak
        return result


def viterbi(log_emission: np.ndarray, init: np.ndarray, trans: np.ndarray) -> tuple[np.ndarray, float]:
    """Most likely state sequence of one HMM sequence: ``δ_t(k) = log b_k(t) + max_h (δ_{t−1}(h) + log a_hk)``.

    ``log_emission (T, K)``, ``init (K,)``, ``trans (K, K)`` → path ``(T,)`` int and its log-probability.
    Ties are broken by the lowest index.
    """
    horizon, n_states = log_emission.shape
    log_trans = log_probabilities(trans)
    delta = log_probabilities(init) + log_emission[0]
    backpointers = np.empty((horizon, n_states), dtype=int)
    for t in range(1, horizon):
        scores = delta[:, None] + log_trans
        backpointers[t] = np.argmax(scores, axis=0)
        delta = log_emission[t] + scores[backpointers[t], np.arange(n_states)]
    path = np.empty(horizon, dtype=int)
    path[-1] = int(np.argmax(delta))
    for t in range(horizon - 1, 0, -1):
        path[t - 1] = backpointers[t, path[t]]
    return path, float(delta[path[-1]])


def viterbi_batch(log_emission: np.ndarray, lengths: np.ndarray, init: np.ndarray, trans: np.ndarray) -> list[np.ndarray]:
    """:func:`viterbi` of M padded sequences at once: ``log_emission (M, T, K)``, ``lengths (M,)`` → paths ``[(T_m,)]``.

    The recursion runs over the nonzero transitions only (as :func:`forward_backward`); ties go to the
    lowest source index, as in :func:`viterbi`.
    """
    n_sequences, horizon, n_states = log_emission.shape
    edges = _Edges(trans)
    rows = np.arange(n_states)[None, :]
    delta = log_probabilities(init) + log_emission[:, 0]
    backpointers = np.zeros((horizon, n_sequences, n_states), dtype=int)
    deltas = [delta]
    for t in range(1, horizon):
        terms = delta[:, edges.padded_source] + edges.padded_weight                     # (M, K, D)
        best = np.argmax(terms, axis=2)
        backpointers[t] = edges.padded_source[rows, best]
        delta = log_emission[:, t] + np.take_along_axis(terms, best[..., None], axis=2)[..., 0]
        deltas.append(delta)
    paths = []
    for m, length in enumerate(np.asarray(lengths)):
        path = np.empty(length, dtype=int)
        path[-1] = int(np.argmax(deltas[length - 1][m]))
        for t in range(length - 1, 0, -1):
            path[t - 1] = backpointers[t, m, path[t]]
        paths.append(path)
    return paths
