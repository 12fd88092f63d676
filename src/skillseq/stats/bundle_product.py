"""Product of Gaussians on the tangent bundle: eq. (1) for a pose and its velocity (docs/theory.md §6.7).

Each factor i (already in the world frame) is a joint Gaussian of a robot state and its velocity: a mean
``μ_i (8,)``, a velocity mean ``w_i (7,)`` (body coordinates) and a precision ``Λ_i (14, 14)`` of the
residual ``r_i = [Log_{μ_i}(x); v − w_i]``. The product's mode minimizes

    J(x, v) = Σ_i r_iᵀ Λ_i r_i,

and its covariance is the inverse of the precisions moved to the mode, ``(Σ_i D̃_iᵀ Λ_i D̃_i)⁻¹`` with
``D̃_i = blockdiag(D_i, I₇)`` and ``D_i`` the derivative of ``Log_{μ_i}`` of the pose product
(:mod:`skillseq.stats.product`). J is quadratic in v, so for a fixed x the best velocity is closed form,

    v*(x) = (Σ_i Λ_i^{vv})⁻¹ Σ_i (Λ_i^{vv} w_i − Λ_i^{vx} e_i),   e_i = Log_{μ_i}(x);

the search starts at the mode of the pose marginals' product (which the pose product finds globally,
with its multi-start) and v*(that point), then runs Gauss–Newton on ``(x ⊗ Exp(δ), v + Δv)`` with an
Armijo line search until ``‖∇J‖ ≤ tol`` or J cannot be lowered. The velocities of the factors are compared
in body coordinates without transport **[decision]**: a frame acts on them by the constant ``A_X``, so the
product commutes with a common frame action exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skillseq.geometry import manifold
from skillseq.geometry.manifold import TANGENT_ORIENTATION

DIM = 7
_ARMIJO = 1e-4
_MAX_HALVINGS = 30


@dataclass(frozen=True)
class BundleProductReport:
    """How the search ended, per product ``(K,)``: ``objective`` J, ``gradient_norm`` ‖∇J‖ (tangent
    coordinates at the mode and velocity), ``iterations`` Gauss–Newton steps taken."""

    objective: np.ndarray
    gradient_norm: np.ndarray
    iterations: np.ndarray


def bundle_product(means: np.ndarray, velocity_means: np.ndarray, precisions: np.ndarray, mask: np.ndarray,
                   start: np.ndarray, max_iterations: int = 100, tol: float = 1e-10
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, BundleProductReport]:
    """Modes and covariances of K products of P tangent-bundle factors (see the module docstring).

    Args:
        means: ``(K, P, 8)`` factor means in the world; velocity_means: ``(K, P, 7)``;
        precisions: ``(K, P, 14, 14)`` the factors' Λ_i (may be singular, e.g. a goal factor on the pose
            only, as long as their sum is positive definite); mask: ``(K, P)`` which factors take part;
        start: ``(K, 8)`` the start of the search (the mode of the pose marginals' product).
    Returns:
        ``mean (K, 8)``, ``velocity (K, 7)``, ``covariance (K, 14, 14)`` and a :class:`BundleProductReport`.
    """
    means = np.asarray(means, dtype=float)
    velocity_means = np.asarray(velocity_means, dtype=float)
    precisions = np.where(np.asarray(mask, bool)[..., None, None], np.asarray(precisions, dtype=float), 0.0)
    point = np.array(start, dtype=float)
    velocity = _best_velocity(point, means, velocity_means, precisions)
    objective, gradient, normal = _terms(point, velocity, means, velocity_means, precisions)
    n_products = len(point)
    iterations = np.zeros(n_products, dtype=int)
    active = np.linalg.norm(gradient, axis=-1) > tol
    for _ in range(max_iterations):
        if not active.any():
            break
        rows = np.flatnonzero(active)
        step = -np.linalg.solve(normal[rows], gradient[rows][..., None])[..., 0]          # (R, 14)
        slope = np.sum(gradient[rows] * step, axis=-1)
        scale = np.ones(len(rows))
        accepted = np.zeros(len(rows), dtype=bool)
        trial_point, trial_velocity = point[rows].copy(), velocity[rows].copy()
        trial_objective = objective[rows].copy()
        for _ in range(_MAX_HALVINGS):
            pending = ~accepted
            if not pending.any():
                break
            candidate_point = manifold.exp(point[rows][pending], scale[pending, None] * step[pending, :DIM])
            candidate_velocity = velocity[rows][pending] + scale[pending, None] * step[pending, DIM:]
            value = _objective(candidate_point, candidate_velocity, means[rows][pending],
                               velocity_means[rows][pending], precisions[rows][pending])
            good = value <= objective[rows][pending] + _ARMIJO * scale[pending] * slope[pending]
            where = np.flatnonzero(pending)[good]
            trial_point[where], trial_velocity[where], trial_objective[where] = \
                candidate_point[good], candidate_velocity[good], value[good]
            accepted[where] = True
            scale[pending & ~np.isin(np.arange(len(rows)), where)] *= 0.5
        iterations[rows[accepted]] += 1
        point[rows[accepted]], velocity[rows[accepted]] = trial_point[accepted], trial_velocity[accepted]
        objective[rows], gradient[rows], normal[rows] = _terms(point[rows], velocity[rows], means[rows],
                                                               velocity_means[rows], precisions[rows])
        # Stop where the gradient is small or where no step lowers J any more (floating-point floor).
        active[rows] = accepted & (np.linalg.norm(gradient[rows], axis=-1) > tol)
    inverse = np.linalg.inv(normal)
    covariance = 0.5 * (inverse + np.swapaxes(inverse, -1, -2))
    report = BundleProductReport(objective=objective, gradient_norm=2.0 * np.linalg.norm(gradient, axis=-1),
                                 iterations=iterations)
    return point, velocity, covariance, report


def _residuals(point, velocity, means, velocity_means):
    """``r_i (K, P, 14)`` and the pose errors' S³ blocks."""
    errors = manifold.log(means, point[:, None, :])                                  # (K, P, 7)
    return np.concatenate([errors, velocity[:, None, :] - velocity_means], axis=-1)


def _objective(point, velocity, means, velocity_means, precisions):
    residuals = _residuals(point, velocity, means, velocity_means)
    return np.einsum("kpi,kpij,kpj->k", residuals, precisions, residuals)


def _terms(point, velocity, means, velocity_means, precisions):
    """J ``(K,)``, half its gradient ``Σ D̃ᵀ Λ r`` ``(K, 14)`` and the Gauss–Newton matrix ``Σ D̃ᵀ Λ D̃`` ``(K, 14, 14)``."""
    residuals = _residuals(point, velocity, means, velocity_means)
    jacobian = np.broadcast_to(np.eye(2 * DIM), residuals.shape + (2 * DIM,)).copy()
    jacobian[..., TANGENT_ORIENTATION, TANGENT_ORIENTATION] = manifold.quat_log_jacobian(
        residuals[..., TANGENT_ORIENTATION])
    weighted = (precisions @ residuals[..., None])[..., 0]
    transposed = np.swapaxes(jacobian, -1, -2)
    objective = np.sum(residuals * weighted, axis=(-1, -2))
    gradient = (transposed @ weighted[..., None]).sum(axis=1)[..., 0]
    normal = (transposed @ precisions @ jacobian).sum(axis=1)
    return objective, gradient, normal


def _best_velocity(point, means, velocity_means, precisions):
    """``v*(x)`` ``(K, 7)`` for fixed points (closed form, see the module docstring)."""
    errors = manifold.log(means, point[:, None, :])
    vv, vx = precisions[..., DIM:, DIM:], precisions[..., DIM:, :DIM]
    right = (vv @ velocity_means[..., None] - vx @ errors[..., None]).sum(axis=1)[..., 0]
    return np.linalg.solve(vv.sum(axis=1), right[..., None])[..., 0]
