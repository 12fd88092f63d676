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

**On a cut locus.** Where the start lies half a turn from a factor's orientation (the pose product's
mode can lie there: :mod:`skillseq.stats.product_cut`), J jumps across, and Gauss–Newton cannot move: its
step crosses the jump. There the search continues along that cut, from both sides of the jump: factor
c's S³ error held at a branch ``±(π/2) n``, the orientation moved by ``δ ⊥ n`` only (which keeps it on
the cut) and the rest as before, by Newton ``Δ = −Q H⁻¹ Qᵀ g`` (Q a basis of the allowed directions, H
the Gauss–Newton matrix with its two orientation columns by central differences of the gradient along the
cut, Gauss–Newton where that is not positive definite) with the same line search, until the gradient
along the cut is within tol; the lower result is returned ``1e-10`` S³-rad onto its side (``on_cut``),
if J there is below the start's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skillseq.geometry import manifold, quaternion
from skillseq.geometry.manifold import ORIENTATION, TANGENT_ORIENTATION
from skillseq.stats import product_cut

DIM = 7
_ARMIJO = 1e-4
_MAX_HALVINGS = 30
_CURVATURE_STEP = 1e-5


@dataclass(frozen=True)
class BundleProductReport:
    """How the search ended, per product ``(K,)``: ``objective`` J, ``gradient_norm`` ‖∇J‖ (tangent
    coordinates at the mode and velocity; on a cut locus along the cut), ``iterations`` Gauss–Newton
    steps taken, ``on_cut`` whether the mode lies next to a jump of J on a factor's cut locus."""

    objective: np.ndarray
    gradient_norm: np.ndarray
    iterations: np.ndarray
    on_cut: np.ndarray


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
    on_cut = np.zeros(n_products, dtype=bool)
    along = np.full(n_products, np.nan)
    errors = np.linalg.norm(manifold.log(means, point[:, None, :])[..., TANGENT_ORIENTATION], axis=-1)
    stuck = (np.linalg.norm(gradient, axis=-1) > tol) & ((errors > product_cut.HALF_TURN - 1e-8)
                                                         & precisions.any(axis=(-1, -2))).any(axis=1)
    for k in np.flatnonzero(stuck):
        cut = int(np.argmax(np.where(precisions[k].any(axis=(-1, -2)), errors[k], -1.0)))
        best = objective[k]
        for branch in (1.0, -1.0):          # both sides of the jump: q and −q are the same orientation
            start = point[k].copy()
            start[ORIENTATION] *= branch
            moved, moved_velocity, norm, steps = _along_cut(start, velocity[k], means[k], velocity_means[k],
                                                            precisions[k], cut, max_iterations, tol)
            value = _objective(moved[None], moved_velocity[None], means[k:k + 1], velocity_means[k:k + 1],
                               precisions[k:k + 1])[0]
            # Kept only where J at the returned point is lower (where two cuts meet it need not be).
            if value < best:
                best, point[k], velocity[k], along[k], on_cut[k] = value, moved, moved_velocity, norm, True
                iterations[k] += steps
    objective, gradient, normal = _terms(point, velocity, means, velocity_means, precisions)
    inverse = np.linalg.inv(normal)
    covariance = 0.5 * (inverse + np.swapaxes(inverse, -1, -2))
    gradient_norm = np.where(on_cut, along, 2.0 * np.linalg.norm(gradient, axis=-1))
    report = BundleProductReport(objective=objective, gradient_norm=gradient_norm, iterations=iterations,
                                 on_cut=on_cut)
    return point, velocity, covariance, report


def _along_cut(point, velocity, means, velocity_means, precisions, cut, max_iterations, tol):
    """Projected Gauss–Newton along factor ``cut``'s cut locus from ``(point (8,), velocity (7,))`` (module
    docstring); returns the point moved 1e-10 S³-rad onto the lower side, the velocity, ‖∇J‖ along the
    cut and the steps taken."""
    factor = means[cut, ORIENTATION]
    # Onto the cut on the side (the branch) of the start's quaternion sign.
    relative = quaternion.multiply(quaternion.conjugate(factor), point[ORIENTATION])
    relative[0] = 0.0
    x = np.concatenate([point[:3], quaternion.multiply(factor, relative / np.linalg.norm(relative)), point[7:]])

    def _moved(x, step):
        """``Exp_x(step)`` (step ⊥ n in its S³ block) kept on the cut exactly, on the same branch."""
        moved = manifold.exp(x, step)
        moved[ORIENTATION] = product_cut.moved_on_cut(x[None, ORIENTATION], step[None, TANGENT_ORIENTATION],
                                                      factor[None])[0]
        return moved

    def terms(x, v):
        residuals = _residuals(x[None], v[None], means[None], velocity_means[None])[0]          # (P, 14)
        relative = quaternion.multiply(quaternion.conjugate(factor), x[ORIENTATION])
        n = relative[1:] / np.linalg.norm(relative[1:])
        residuals[cut, TANGENT_ORIENTATION] = product_cut.HALF_TURN * n
        jacobian = np.broadcast_to(np.eye(2 * DIM), residuals.shape + (2 * DIM,)).copy()
        jacobian[:, TANGENT_ORIENTATION, TANGENT_ORIENTATION] = manifold.quat_log_jacobian(
            residuals[:, TANGENT_ORIENTATION])
        weighted = (precisions @ residuals[..., None])[..., 0]
        transposed = np.swapaxes(jacobian, -1, -2)
        basis = np.zeros((2 * DIM, 2 * DIM - 1))      # position, two directions along the cut, the rest
        basis[0:3, 0:3] = np.eye(3)
        basis[TANGENT_ORIENTATION, 3:5] = product_cut.tangent_basis(n[None])[0]
        basis[6:, 5:] = np.eye(2 * DIM - 6)
        full = (transposed @ weighted[..., None]).sum(axis=0)[:, 0]
        normal = basis.T @ (transposed @ precisions @ jacobian).sum(axis=0) @ basis
        return np.sum(residuals * weighted), basis.T @ full, normal, basis, n, full

    def hessian(x, v, normal, basis):
        """Gauss–Newton matrix with its two orientation columns (and rows) by central differences of the
        gradient along the cut (the curvature of Log and of the cut itself; the rest is linear)."""
        columns = []
        for k in (3, 4):
            pair = []
            for sign in (1.0, -1.0):
                step = sign * _CURVATURE_STEP * basis[:DIM, k]
                moved = _moved(x, step)
                full = terms(moved, v)[5].copy()
                full[TANGENT_ORIENTATION] = manifold.quat_exp_jacobian(step[TANGENT_ORIENTATION]).T @ full[TANGENT_ORIENTATION]
                pair.append(basis.T @ full)
            columns.append((pair[0] - pair[1]) / (2 * _CURVATURE_STEP))
        matrix = normal.copy()
        matrix[:, 3:5] = np.column_stack(columns)
        matrix[3:5, :] = matrix[:, 3:5].T
        matrix[3:5, 3:5] = 0.5 * (matrix[3:5, 3:5] + matrix[3:5, 3:5].T)
        return matrix if np.linalg.eigvalsh(matrix)[0] > 0 else normal

    v = velocity.copy()
    objective, gradient, normal, basis, n, _ = terms(x, v)
    steps = 0
    for _ in range(max_iterations):
        if np.linalg.norm(gradient) <= tol:
            break
        matrix = hessian(x, v, normal, basis)
        step = basis @ -np.linalg.solve(matrix, gradient)
        slope = -gradient @ np.linalg.solve(matrix, gradient)
        # Within J's rounding a line search sees noise: there the full step if it lowers the gradient.
        fine = -slope <= 64 * np.finfo(float).eps * (objective + np.abs(x).max() * np.abs(gradient).max())
        scale, moved = 1.0, False
        for _ in range(_MAX_HALVINGS):
            trial = _moved(x, scale * step[:DIM])
            trial_velocity = v + scale * step[DIM:]
            value = terms(trial, trial_velocity)
            if (np.linalg.norm(value[1]) < np.linalg.norm(gradient) if fine
                    else value[0] <= objective + _ARMIJO * scale * slope):
                x, v, moved = trial, trial_velocity, True
                objective, gradient, normal, basis, n, _ = value
                break
            if fine:
                break
            scale *= 0.5
        if not moved:
            break
        steps += 1
    tangent = np.zeros(DIM)
    tangent[TANGENT_ORIENTATION] = -n
    return manifold.exp(x, 1e-10 * tangent), v, 2.0 * np.linalg.norm(gradient), steps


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
