"""The TP-HMM EM iteration of learning compiled with numba: E-step emissions, forward–backward, M-step.

    log_b = emissions(by_frame, offsets, allowed, means, inverse_factors, log_dets)
    gamma, zeta, log_likelihood = forward_backward(log_b, lengths, log_init, in_start, in_source, in_weight,
                                                   out_start, out_target, out_weight)
    means, covariances = components(by_frame, weights, means, floor, karcher_steps, regularization)

Each is the plain numpy form it replaces, written one sequence, state, component at a time; those forms
stay as the references the tests compare against:

* :func:`emissions` — :func:`skillseq.models.learning.padded_emissions_reference`: ``log b_k(t) =
  Σ_p log N_M(ξ_t^(p) | μ_k^(p), Σ_k^(p))`` for the pairs ``allowed`` keeps, −∞ for the others.
* :func:`forward_backward` — :func:`skillseq.models.hmm.forward_backward_reference`: the same exact
  log-space recursion (each destination shifted by its own largest incoming term) over the nonzero
  transitions, stopped at each sequence's length; a term that is −∞ is skipped instead of exponentiated,
  so a demonstration kept on its instance's chain costs that chain's edges only.
* :func:`components` — :func:`skillseq.stats.gaussian.karcher_means` then
  :func:`skillseq.stats.gaussian.weighted_covariances` (warm-started Gauss–Newton Karcher means, weights
  below ``floor`` of a row's largest skipped).

The numpy forms pay their per-call overhead on every time step (forward–backward: 2 × T_max steps of a
few array operations) and build ``(K, N, 7)`` intermediates; here nothing is allocated per step.
Results agree to rounding (summation order), not bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from skillseq.geometry.manifold_kernel import exp_into, log_into

_LOG_2PI = math.log(2.0 * math.pi)


@njit(cache=True)
def emissions(by_frame, offsets, allowed, means, inverse_factors, log_dets):
    """``(M, T_max, K)`` log-emissions of M padded demonstrations (0 past a demonstration's end).

    Args:
        by_frame: ``(P, N, 8)`` every sample seen from every frame, the demonstrations one after another.
        offsets: ``(M + 1,)`` first sample of each demonstration (and N).
        allowed: ``(M, K)`` bool, the components a demonstration may visit (−∞ elsewhere, on every row).
        means: ``(K, P, 8)``; inverse_factors: ``(K, P, 7, 7)`` ``L⁻¹`` of ``Σ = L Lᵀ`` (lower triangular);
        log_dets: ``(K, P)`` log det Σ.
    """
    n_frames = by_frame.shape[0]
    n_demos = offsets.size - 1
    n_components = means.shape[0]
    d = inverse_factors.shape[-1]
    horizon = 0
    for m in range(n_demos):
        horizon = max(horizon, offsets[m + 1] - offsets[m])
    out = np.zeros((n_demos, horizon, n_components))
    error = np.empty(d)
    for m in range(n_demos):
        length = offsets[m + 1] - offsets[m]
        for k in range(n_components):
            if not allowed[m, k]:
                for t in range(horizon):
                    out[m, t, k] = -np.inf
                continue
            for t in range(length):
                total = 0.0
                for p in range(n_frames):
                    log_into(means[k, p], by_frame[p, offsets[m] + t], error)
                    mahalanobis = 0.0
                    for i in range(d):
                        row = 0.0
                        for j in range(i + 1):
                            row += inverse_factors[k, p, i, j] * error[j]
                        mahalanobis += row * row
                    total += -0.5 * (d * _LOG_2PI + log_dets[k, p] + mahalanobis)
                out[m, t, k] = total
    return out


@njit(cache=True)
def _log_sum(terms, count):
    """``log Σ exp(terms[:count])`` shifted by the largest term; −∞ when every term is −∞."""
    if count == 1:
        return terms[0]             # log(exp(0)) + peak, exactly
    peak = -np.inf
    for i in range(count):
        if terms[i] > peak:
            peak = terms[i]
    if peak == -np.inf:
        return -np.inf
    total = 0.0
    for i in range(count):
        total += math.exp(terms[i] - peak)
    return math.log(total) + peak


@njit(cache=True)
def forward_backward(log_emission, lengths, log_init, in_start, in_source, in_weight,
                     out_start, out_target, out_weight):
    """Log-space forward–backward of M padded sequences over the nonzero transitions.

    Args:
        log_emission: ``(M, T, K)``; lengths: ``(M,)``; log_init: ``(K,)`` log π.
        in_start ``(K + 1,)``, in_source ``(E,)``, in_weight ``(E,)``: the edges into each state k
            (``in_start[k]:in_start[k + 1]``), their sources and log a.
        out_start, out_target, out_weight: the same edges grouped by source (out of each state).
    Returns:
        gamma ``(M, T, K)`` (0 past a sequence's end), zeta ``(E,)`` the expected count of every edge in
        the order of ``in_source`` (``Σ_m Σ_t ζ_t(h, k)``), log_likelihood ``(M,)``.
    """
    n_sequences, horizon, n_states = log_emission.shape
    n_edges = in_source.size
    log_alpha = np.full((horizon, n_states), -np.inf)
    log_beta = np.zeros((horizon, n_states))
    gamma = np.zeros((n_sequences, horizon, n_states))
    zeta = np.zeros(n_edges)
    log_likelihood = np.empty(n_sequences)
    terms = np.empty(max(n_states, 1))
    # position of every out-edge in the in-edge order, so that zeta is accumulated in one order
    in_index = np.empty(n_edges, np.int64)
    for k in range(n_states):
        for e in range(in_start[k], in_start[k + 1]):
            h = in_source[e]
            for f in range(out_start[h], out_start[h + 1]):
                if out_target[f] == k:
                    in_index[f] = e
    for m in range(n_sequences):
        length = lengths[m]
        for k in range(n_states):
            log_alpha[0, k] = log_init[k] + log_emission[m, 0, k]
        for t in range(1, length):
            for k in range(n_states):
                count = 0
                for e in range(in_start[k], in_start[k + 1]):
                    value = log_alpha[t - 1, in_source[e]]
                    if value > -np.inf:
                        terms[count] = value + in_weight[e]
                        count += 1
                log_alpha[t, k] = log_emission[m, t, k] + _log_sum(terms, count)
        for k in range(n_states):
            log_beta[length - 1, k] = 0.0
        for t in range(length - 2, -1, -1):
            for h in range(n_states):
                count = 0
                for e in range(out_start[h], out_start[h + 1]):
                    k = out_target[e]
                    value = log_emission[m, t + 1, k] + log_beta[t + 1, k]
                    if value > -np.inf:
                        terms[count] = value + out_weight[e]
                        count += 1
                log_beta[t, h] = _log_sum(terms, count)
        for k in range(n_states):
            terms[k] = log_alpha[length - 1, k]
        total = _log_sum(terms, n_states)
        log_likelihood[m] = total
        for t in range(length):
            for k in range(n_states):
                value = log_alpha[t, k] + log_beta[t, k]
                if value > -np.inf:
                    gamma[m, t, k] = math.exp(value - total)
        for t in range(length - 1):
            for h in range(n_states):
                if log_alpha[t, h] == -np.inf:
                    continue
                for e in range(out_start[h], out_start[h + 1]):
                    k = out_target[e]
                    value = log_alpha[t, h] + out_weight[e] + (log_emission[m, t + 1, k] + log_beta[t + 1, k])
                    if value > -np.inf:
                        zeta[in_index[e]] += math.exp(value - total)
    return gamma, zeta, log_likelihood


@njit(cache=True)
def components(by_frame, weights, previous_means, floor, karcher_steps, regularization):
    """Weighted Karcher means (warm-started Gauss–Newton) and covariances of K components in P frames.

    Args:
        by_frame: ``(P, N, 8)``; weights: ``(K, N)`` non-negative, every row with positive mass.
        previous_means: ``(K, P, 8)`` the warm start; floor: weights below ``floor`` times a row's
            largest are skipped; karcher_steps: Gauss–Newton steps ``μ ← Exp_μ(Σ_n w_n Log_μ(x_n))``
            (positions and the gripper take their weighted average, exact in one step).
        regularization: ``(7,)`` added to the covariance diagonal.
    Returns:
        means ``(K, P, 8)``, covariances ``(K, P, 7, 7)`` (``Σ_n w_n e_n e_nᵀ + diag(λ)``, ``e_n = Log_μ(x_n)``).
    """
    n_frames, n_samples, n = by_frame.shape
    n_components = weights.shape[0]
    d = n - 1
    means = np.empty((n_components, n_frames, n))
    covariances = np.zeros((n_components, n_frames, d, d))
    samples = np.empty(n_samples, np.int64)
    normalized = np.empty(n_samples)
    error = np.empty(d)
    step = np.empty(d)
    moved = np.empty(n)
    for k in range(n_components):
        total, largest = 0.0, 0.0
        for i in range(n_samples):
            total += weights[k, i]
            largest = max(largest, weights[k, i])
        threshold = floor * (largest / total)
        count, kept = 0, 0.0
        for i in range(n_samples):
            w = weights[k, i] / total
            if w >= threshold:
                samples[count] = i
                normalized[count] = w
                kept += w
                count += 1
        for c in range(count):
            normalized[c] /= kept
        for p in range(n_frames):
            mean = means[k, p]
            for j in range(n):
                mean[j] = previous_means[k, p, j]
            for j in (0, 1, 2):
                mean[j] = 0.0
            for j in range(7, n):
                mean[j] = 0.0
            for c in range(count):
                x = by_frame[p, samples[c]]
                for j in (0, 1, 2):
                    mean[j] += normalized[c] * x[j]
                for j in range(7, n):
                    mean[j] += normalized[c] * x[j]
            for _ in range(karcher_steps):
                for j in range(d):
                    step[j] = 0.0
                for c in range(count):
                    log_into(mean, by_frame[p, samples[c]], error)
                    for j in (3, 4, 5):
                        step[j] += normalized[c] * error[j]
                for j in (0, 1, 2):
                    step[j] = 0.0
                for j in range(6, d):
                    step[j] = 0.0
                exp_into(mean, step, moved)
                for j in range(3, 7):
                    mean[j] = moved[j]
            covariance = covariances[k, p]
            for c in range(count):
                log_into(mean, by_frame[p, samples[c]], error)
                for a in range(d):
                    for b in range(a + 1):
                        covariance[a, b] += normalized[c] * error[a] * error[b]
            for a in range(d):
                for b in range(a):
                    covariance[b, a] = covariance[a, b]
                covariance[a, a] += regularization[a]
    return means, covariances
