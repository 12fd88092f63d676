"""Product of Gaussians on R³ × S³ × Rᵐ: the paper's eq. (1) made Riemannian (docs/theory.md §5).

For factors ``(μ_i, Σ_i)`` already in the world frame, iterate at the current estimate μ:

    Λ̃_i = Γ_{μ_i→μ} Σ_i⁻¹ Γᵀ,   e_i = Log_μ(μ_i),   Δ = (Σ_i Λ̃_i)⁻¹ Σ_i Λ̃_i e_i,   μ ← Exp_μ(Δ)

until μ moves less than 1e-10, then ``Σ̂ = (Σ_i Λ̃_i)⁻¹`` at the final μ. In Euclidean space this is
eq. (1) in one iteration. The start is the factor with the smallest ``log det Σ_i`` (the most certain one).

Each step is backtracked (α = 1, ½, ¼, …) so that it never increases
``J(μ) = Σ_i Log_{μ_i}(μ)ᵀ Σ_i⁻¹ Log_{μ_i}(μ)``, −2 log of the product density: with broad factors far
apart (seen with the robot frame "r" early in a skill) full steps overshoot and cycle. The result is
therefore the mode of the product density, which equals the plain iteration's fixed point up to the
curvature terms Gauss–Newton neglects.
"""

from __future__ import annotations

import warnings

import numpy as np

from skillseq.geometry import manifold
from skillseq.stats.gaussian import log_det, precision


def gaussian_product(means: np.ndarray, covariances: np.ndarray, mask: np.ndarray | None = None,
                     max_iterations: int = 100, tol: float = 1e-10, precisions: np.ndarray | None = None,
                     log_dets: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Products of P factors for K Gaussians at once (eq. (1)), by the compiled kernel
    (:mod:`skillseq.stats.product_kernel`): the iteration of :func:`gaussian_product_reference`, run per
    component (same arguments and results up to round-off).

    ``precisions`` ``(K, P, d, d)`` (the factors' Σ⁻¹) and ``log_dets`` ``(K, P)`` (log det Σ) may be passed
    when known, e.g. rotated from a model's cached local ones (a rigid frame change keeps log det Σ).
    """
    from skillseq.stats import product_kernel

    means = np.asarray(means, dtype=float)
    covariances = np.asarray(covariances, dtype=float)
    single = means.ndim == 2
    if single:
        means, covariances = means[None], covariances[None]
        precisions = None if precisions is None else np.asarray(precisions)[None]
        log_dets = None if log_dets is None else np.asarray(log_dets)[None]
    mask = np.ones(means.shape[:2], bool) if mask is None else np.asarray(mask, bool)
    if precisions is None or log_dets is None:
        padded = np.where(mask[..., None, None], covariances, np.eye(covariances.shape[-1]))
        precisions, log_dets = precision(padded), log_det(padded)
    certainty = np.where(mask, log_dets, np.inf)
    mean, covariance, unconverged = product_kernel.products(
        np.ascontiguousarray(means), np.ascontiguousarray(covariances), np.ascontiguousarray(precisions),
        np.ascontiguousarray(certainty), np.ascontiguousarray(mask), int(max_iterations), float(tol))
    if unconverged.any():
        warnings.warn(f"Gaussian product did not converge in {max_iterations} iterations for "
                      f"{int(unconverged.sum())} of {len(mean)} components", RuntimeWarning, stacklevel=2)
    return (mean[0], covariance[0]) if single else (mean, covariance)


def gaussian_product_reference(means: np.ndarray, covariances: np.ndarray, mask: np.ndarray | None = None,
                               max_iterations: int = 100, tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """Products of P factors for K Gaussians at once (eq. (1)), in plain numpy (the reference of
    :func:`gaussian_product`).

    Args:
        means: ``(K, P, n)`` world-frame factor means (or ``(P, n)`` for a single product).
        covariances: ``(K, P, d, d)`` (or ``(P, d, d)``).
        mask: ``(K, P)`` bool, which factors take part (default all); padding factors are ignored.
    Returns:
        ``(μ̂ (K, n), Σ̂ (K, d, d))`` (or ``(n,)``, ``(d, d)``). A single factor is returned exactly.
    """
    means = np.asarray(means, dtype=float)
    covariances = np.asarray(covariances, dtype=float)
    single = means.ndim == 2
    if single:
        means, covariances = means[None], covariances[None]
    n_products, n_factors = means.shape[:2]
    mask = np.ones((n_products, n_factors), bool) if mask is None else np.asarray(mask, bool)
    precisions = np.where(mask[..., None, None], precision(np.where(mask[..., None, None], covariances,
                                                                    np.eye(covariances.shape[-1]))), 0.0)
    certainty = np.where(mask, log_det(np.where(mask[..., None, None], covariances, np.eye(covariances.shape[-1]))), np.inf)
    start = np.argmin(certainty, axis=1)
    mean = means[np.arange(n_products), start]
    alone = mask.sum(axis=1) == 1
    active = ~alone                     # rows still iterating; a single factor is its own product
    objective = _objective(mean, means, precisions)
    for _ in range(max_iterations):
        if not active.any():
            break
        rows = np.flatnonzero(active)
        _, step = _weighted_step(mean[rows], means[rows], precisions[rows])
        moved, value, improved = _line_search(mean[rows], step, objective[rows], means[rows], precisions[rows])
        # Measure the change on the manifold, not the step: a step of length π on S³ maps q to −q, the
        # same orientation, and would otherwise look like a non-converging iteration.
        change = manifold.distance(mean[rows], moved)
        mean[rows], objective[rows] = moved, value
        active[rows[(change < tol) | ~improved]] = False
    else:
        # Gauss–Newton neglects the curvature terms, so strongly curved products (broad factors far
        # apart) converge only linearly; a last change below 1e-6 (a micrometre, a micro-radian) is
        # converged for every use of the product.
        if active.any() and change.max() > 1e-6:
            warnings.warn(f"Gaussian product did not converge in {max_iterations} iterations for "
                          f"{int(active.sum())} of {n_products} components (last change {change.max():.1e})",
                          RuntimeWarning, stacklevel=2)
    total, _ = _weighted_step(mean, means, precisions)
    covariance = np.linalg.inv(total)
    covariance = 0.5 * (covariance + np.swapaxes(covariance, -1, -2))
    covariance[alone] = covariances[alone, start[alone]]
    mean[alone] = means[alone, start[alone]]
    return (mean[0], covariance[0]) if single else (mean, covariance)


def _objective(mean: np.ndarray, means: np.ndarray, precisions: np.ndarray) -> np.ndarray:
    """``J(μ) = Σ_i Log_{μ_i}(μ)ᵀ Λ_i Log_{μ_i}(μ)`` ``(K,)``: −2 log of the product density at μ, up to a constant."""
    errors = manifold.log(means, mean[:, None, :])                             # (K, P, d)
    return np.einsum("kpi,kpij,kpj->k", errors, precisions, errors)


def _line_search(mean: np.ndarray, step: np.ndarray, objective: np.ndarray, means: np.ndarray,
                 precisions: np.ndarray, max_halvings: int = 30) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``Exp_μ(α Δ)`` with the largest α ∈ {1, ½, ¼, …} that does not increase J.

    Returns the new means, their J and whether J could still be lowered (False: μ is stationary to
    machine precision). Needed when broad factors lie far apart: the transported precisions then change
    along a step and full Gauss–Newton steps overshoot and cycle.
    """
    scale = np.ones(len(mean))
    result, value = mean.copy(), objective.copy()
    pending = np.ones(len(mean), bool)
    for _ in range(max_halvings):
        rows = np.flatnonzero(pending)
        trial = manifold.exp(mean[rows], scale[rows, None] * step[rows])
        trial_value = _objective(trial, means[rows], precisions[rows])
        accepted = trial_value <= objective[rows]
        result[rows[accepted]], value[rows[accepted]] = trial[accepted], trial_value[accepted]
        pending[rows[accepted]] = False
        if not pending.any():
            break
        scale[pending] *= 0.5
    return result, value, ~pending


def _weighted_step(mean: np.ndarray, means: np.ndarray, precisions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Transported precision sum ``Σ_i Λ̃_i (K, d, d)`` and the Gauss–Newton step ``(K, d)`` at ``mean (K, n)``."""
    gamma = manifold.transport(means, mean[:, None, :])                       # (K, P, d, d)
    moved = gamma @ precisions @ np.swapaxes(gamma, -1, -2)
    offsets = manifold.log(mean[:, None, :], means)                           # (K, P, d)
    total = moved.sum(axis=1)
    rhs = np.einsum("kpij,kpj->ki", moved, offsets)
    return total, np.linalg.solve(total, rhs[..., None])[..., 0]
