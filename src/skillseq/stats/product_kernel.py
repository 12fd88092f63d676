"""The product of Gaussians on R³ × S³ × Rᵐ (eq. (1)) compiled with numba, one component at a time.

    means, covariances, unconverged = products(factor_means, factor_covariances, mask, max_iterations, tol)

The same backtracked Gauss–Newton iteration as :func:`skillseq.stats.product.gaussian_product` (its plain
numpy form, the reference; see that module for the maths), written per component: the numpy form advances
all K components together and pays its per-call overhead on every iteration until the slowest one has
converged, while here each component stops on its own.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from skillseq.geometry.manifold_kernel import exp_into, log_into, transport_rotation


@njit(cache=True)
def _objective(mean, means, precisions, count, error):
    """``J(μ) = Σ_i Log_{μ_i}(μ)ᵀ Λ_i Log_{μ_i}(μ)``."""
    d = error.size
    total = 0.0
    for i in range(count):
        log_into(means[i], mean, error)
        for a in range(d):
            row = 0.0
            for b in range(d):
                row += precisions[i, a, b] * error[b]
            total += error[a] * row
    return total


@njit(cache=True)
def _weighted_step(mean, means, precisions, count, total, rhs, error, work, rotation, half):
    """``total = Σ_i Γ_i Λ_i Γ_iᵀ`` and ``rhs = Σ_i Γ_i Λ_i Γ_iᵀ Log_μ(μ_i)`` with ``Γ_i = Γ_{μ_i→μ}``."""
    d = error.size
    total[:, :] = 0.0
    rhs[:] = 0.0
    for i in range(count):
        transport_rotation(means[i], mean, work, rotation)
        # half = Γ Λ: rows 3..5 rotated
        for b in range(d):
            for a in range(d):
                half[a, b] = precisions[i, a, b]
            x0, x1, x2 = precisions[i, 3, b], precisions[i, 4, b], precisions[i, 5, b]
            for a in range(3):
                half[3 + a, b] = rotation[a, 0] * x0 + rotation[a, 1] * x1 + rotation[a, 2] * x2
        # moved = half Γᵀ: columns 3..5 rotated, accumulated into total
        log_into(mean, means[i], error)
        for a in range(d):
            y0, y1, y2 = half[a, 3], half[a, 4], half[a, 5]
            for b in range(d):
                if 3 <= b < 6:
                    value = rotation[b - 3, 0] * y0 + rotation[b - 3, 1] * y1 + rotation[b - 3, 2] * y2
                else:
                    value = half[a, b]
                total[a, b] += value
                rhs[a] += value * error[b]


@njit(cache=True)
def _distance(x, y, error):
    log_into(x, y, error)
    return math.sqrt(np.sum(error * error))


@njit(cache=True)
def products(factor_means, factor_covariances, factor_precisions, certainty, mask, max_iterations, tol):
    """Products of the masked factors of K components: ``means (K, n)``, ``covariances (K, d, d)`` and
    ``unconverged (K,)`` (True where the last change after ``max_iterations`` was above 1e-6).

    ``factor_precisions`` ``(K, P, d, d)`` are the factors' Σ⁻¹ and ``certainty`` ``(K, P)`` their log det Σ
    (+inf for padding): the iteration starts at the most certain factor.
    """
    n_products, n_factors, n = factor_means.shape
    d = n - 1
    out_means = np.empty((n_products, n))
    out_covariances = np.empty((n_products, d, d))
    unconverged = np.zeros(n_products, np.bool_)
    means = np.empty((n_factors, n))
    precisions = np.empty((n_factors, d, d))
    total, half = np.empty((d, d)), np.empty((d, d))
    rhs, error, work, trial = np.empty(d), np.empty(d), np.empty(3), np.empty(n)
    rotation = np.empty((3, 3))
    for k in range(n_products):
        count, start, lowest = 0, 0, np.inf
        for p in range(n_factors):
            if mask[k, p]:
                means[count] = factor_means[k, p]
                precisions[count] = factor_precisions[k, p]
                if certainty[k, p] < lowest:
                    start, lowest = count, certainty[k, p]
                count += 1
        if count == 1:
            out_means[k] = means[0]
            for p in range(n_factors):
                if mask[k, p]:
                    out_covariances[k] = factor_covariances[k, p]
            continue
        mean = means[start].copy()
        objective = _objective(mean, means, precisions, count, error)
        change = np.inf
        converged = False
        for _ in range(max_iterations):
            _weighted_step(mean, means, precisions, count, total, rhs, error, work, rotation, half)
            step = np.linalg.solve(total, rhs)
            scale, improved = 1.0, False
            for _ in range(30):
                exp_into(mean, scale * step, trial)
                value = _objective(trial, means, precisions, count, error)
                if value <= objective:
                    objective, improved = value, True
                    break
                scale *= 0.5
            if improved:
                change = _distance(mean, trial, error)
                mean[:] = trial
            else:
                change = 0.0
            if change < tol or not improved:
                converged = True
                break
        if not converged and change > 1e-6:
            unconverged[k] = True
        _weighted_step(mean, means, precisions, count, total, rhs, error, work, rotation, half)
        covariance = np.linalg.inv(total)
        out_means[k] = mean
        out_covariances[k] = 0.5 * (covariance + covariance.T)
    return out_means, out_covariances, unconverged
