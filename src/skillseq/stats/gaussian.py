"""Riemannian Gaussians on R³ × S³ × Rᵐ (docs/theory.md §3, §4).

A Gaussian is a pair ``(μ, Σ)``: a mean point ``μ (n,)`` (n = 8 for robot states, 7 for object
poses) and a covariance ``Σ (d, d)`` (d = n − 1) in the tangent space at μ, in the left-trivialized
coordinates of :mod:`skillseq.geometry.manifold`. Its log-density is

    log N_M(x | μ, Σ) = −½ (d log 2π + log det Σ + eᵀ Σ⁻¹ e),   e = Log_μ(x),

without curvature correction (as in all cited sources).
"""

from __future__ import annotations

import warnings

import numpy as np

from skillseq.errors import InvalidInput, NumericalError
from skillseq.geometry import frames, manifold, quaternion
from skillseq.geometry.manifold import ORIENTATION, POSITION

TRAJECTORY_REGULARIZATION = np.array([1e-6] * 3 + [1e-5] * 3 + [1e-6])
"""Default per-coordinate variance floor of trajectory models: m², S³-rad², m (gripper)."""

CONDITION_REGULARIZATION = np.array([1e-4] * 3 + [1e-3] * 3 + [1e-4])
"""Default per-coordinate variance floor of condition models (few samples each)."""

COVARIANCE_EIGENVALUE_RANGE = (1e-12, 1e12)
"""Eigenvalues every stored covariance must lie within: positive definite and far from float64 overflow
(learning floors them at 1e-6, condition models at 1e-4)."""

_LOG_2PI = np.log(2.0 * np.pi)


def regularization_for(dim: int, regularization: np.ndarray = TRAJECTORY_REGULARIZATION) -> np.ndarray:
    """The first ``dim`` entries of a per-coordinate regularization (7 for robot states, 6 for poses)."""
    return np.asarray(regularization, dtype=float)[:dim]


def cholesky(covariance: np.ndarray) -> np.ndarray:
    """Lower Cholesky factors of covariances ``(..., d, d)``, with a regularized retry (docs/theory.md §3).

    Failing matrices get ``10⁻¹⁰ · tr(Σ)/d · I`` added, ×10 each retry, at most 6 times; then
    :class:`NumericalError` is raised.
    """
    covariance = np.asarray(covariance, dtype=float)
    try:
        return np.linalg.cholesky(covariance)
    except np.linalg.LinAlgError:
        pass
    d = covariance.shape[-1]
    flat = covariance.reshape(-1, d, d)
    factors = np.empty_like(flat)
    for i, matrix in enumerate(flat):
        jitter = 1e-10 * max(np.trace(matrix) / d, 1e-300)
        for _ in range(7):
            try:
                factors[i] = np.linalg.cholesky(matrix)
                break
            except np.linalg.LinAlgError:
                matrix = matrix + jitter * np.eye(d)
                jitter *= 10.0
        else:
            raise NumericalError(f"covariance {i} of {len(flat)} is not positive definite even after "
                                 f"regularization (eigenvalues {np.linalg.eigvalsh(flat[i])})")
    return factors.reshape(covariance.shape)


def precision(covariance: np.ndarray) -> np.ndarray:
    """``Σ⁻¹`` of covariances ``(..., d, d)`` through their Cholesky factors, symmetrized."""
    factor_inverse = np.linalg.inv(cholesky(covariance))
    result = np.swapaxes(factor_inverse, -1, -2) @ factor_inverse
    return 0.5 * (result + np.swapaxes(result, -1, -2))


def log_det(covariance: np.ndarray) -> np.ndarray:
    """``log det Σ = 2 Σ log diag L`` of covariances ``(..., d, d)`` → ``(...)``."""
    return 2.0 * np.sum(np.log(np.diagonal(cholesky(covariance), axis1=-2, axis2=-1)), axis=-1)


def log_density(x: np.ndarray, mean: np.ndarray, covariance: np.ndarray) -> np.ndarray:
    """``log N_M(x | μ, Σ)`` of points ``x (..., n)`` under one Gaussian ``μ (n,)``, ``Σ (d, d)`` → ``(...)``."""
    return log_density_table(np.atleast_2d(x).reshape(-1, np.shape(x)[-1]), np.asarray(mean)[None],
                             np.asarray(covariance)[None])[:, 0].reshape(np.shape(x)[:-1])


def log_density_table(x: np.ndarray, means: np.ndarray, covariances: np.ndarray) -> np.ndarray:
    """Log-densities of N points under K Gaussians: ``x (N, n)``, ``means (K, n)``, ``covariances (K, d, d)`` → ``(N, K)``."""
    x = np.asarray(x, dtype=float)
    means = np.asarray(means, dtype=float)
    factors = cholesky(covariances)                                     # (K, d, d)
    d = factors.shape[-1]
    errors = _all_pairs_log(means, x)                                   # (K, N, d)
    whitened = errors @ np.swapaxes(np.linalg.inv(factors), -1, -2)      # (L⁻¹ e)ᵀ: K small inverses beat N solves
    mahalanobis = np.sum(whitened**2, axis=-1)                          # (K, N)
    log_dets = 2.0 * np.sum(np.log(np.diagonal(factors, axis1=-2, axis2=-1)), axis=-1)
    return (-0.5 * (d * _LOG_2PI + log_dets[:, None] + mahalanobis)).T


def _all_pairs_log(means: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``Log_{μ_k}(x_n)`` for all pairs, ``(K, n)``, ``(N, n)`` → ``(K, N, d)``, as :func:`manifold.log`.

    The relative quaternions ``μ_k* ⊗ x_n`` of all pairs are one matrix product ``QL(μ_k*) x_n`` instead of
    an elementwise Hamilton product over K·N pairs (the hot spot of every E-step and every plan).
    """
    n_components, n_points = len(means), len(x)
    left = quaternion.left_matrix(quaternion.conjugate(means[:, ORIENTATION])).reshape(4 * n_components, 4)
    relative = (x[:, ORIENTATION] @ left.T).reshape(n_points, n_components, 4)       # contiguous (N, K, 4)
    errors = np.empty((n_components, n_points, means.shape[-1] - 1))
    errors[..., POSITION] = x[None, :, POSITION] - means[:, None, POSITION]
    errors[..., 3:6] = np.swapaxes(manifold.quat_log(relative), 0, 1)
    errors[..., 6:] = x[None, :, 7:] - means[:, None, 7:]
    return errors


def karcher_mean(points: np.ndarray, weights: np.ndarray | None = None, initial: np.ndarray | None = None,
                 max_iterations: int = 100, tol: float = 1e-10) -> np.ndarray:
    """Weighted Karcher (Fréchet) mean by Gauss–Newton: ``μ ← Exp_μ(Σ_n w_n Log_μ(x_n))`` (docs/theory.md §3).

    Args:
        points: ``(N, n)`` points; weights: ``(N,)`` non-negative (normalized here; default uniform);
        initial: warm start ``(n,)`` (default: the point of largest weight).
    Returns:
        The mean ``(n,)``. Warns (does not fail) when ``max_iterations`` is reached.
    """
    points = np.asarray(points, dtype=float)
    weights = np.ones(len(points)) if weights is None else np.asarray(weights, dtype=float)
    initial = None if initial is None else np.asarray(initial, dtype=float)[None]
    return karcher_means(points, weights[None], initial, max_iterations, tol)[0]


def karcher_means(points: np.ndarray, weights: np.ndarray, initial: np.ndarray | None = None,
                  max_iterations: int = 100, tol: float = 1e-10, warn: bool = True) -> np.ndarray:
    """K weighted Karcher means of the same points at once (the M-step of EM).

    ``points (N, n)``, ``weights (K, N)`` (each row normalized here), ``initial (K, n)`` (default: each
    row's largest-weight point) → ``(K, n)``. Gauss–Newton as :func:`karcher_mean`, stopped when every
    step is below ``tol``. Weights below 1e-12 of their row's maximum are skipped (EM posteriors are
    concentrated, so this visits a few samples per component instead of all K·N pairs).
    """
    pairs = _WeightedPairs(weights)
    means = points[np.argmax(weights, axis=1)] if initial is None else np.array(initial, dtype=float)
    # The Euclidean blocks have their weighted average as exact mean; only S³ needs Gauss–Newton.
    means[:, POSITION] = pairs.sum(points[pairs.sample, POSITION])
    means[:, 7:] = pairs.sum(points[pairs.sample, 7:])
    orientations = points[pairs.sample, ORIENTATION]
    for _ in range(max_iterations):
        relative = quaternion.multiply(quaternion.conjugate(means[pairs.component, ORIENTATION]), orientations)
        step = pairs.sum(manifold.quat_log(relative))
        means[:, ORIENTATION] = quaternion.normalize(quaternion.multiply(means[:, ORIENTATION], manifold.quat_exp(step)))
        if np.max(np.linalg.norm(step, axis=-1)) < tol:
            return means
    if warn:
        warnings.warn(f"Karcher mean did not converge in {max_iterations} iterations "
                      f"(last step {np.max(np.linalg.norm(step, axis=-1)):.2e})", RuntimeWarning, stacklevel=2)
    return means


WEIGHT_FLOOR = 1e-12
"""Weights below this fraction of their row's largest are skipped by the weighted means and covariances."""


class _WeightedPairs:
    """The (component, sample) pairs of a ``(K, N)`` weight table that matter, grouped by component."""

    def __init__(self, weights: np.ndarray, relative_floor: float = WEIGHT_FLOOR) -> None:
        weights = np.asarray(weights, dtype=float)
        weights = weights / weights.sum(axis=1, keepdims=True)
        self.component, self.sample = np.nonzero(weights >= relative_floor * weights.max(axis=1, keepdims=True))
        self.weight = weights[self.component, self.sample]
        self.weight = self.weight / np.bincount(self.component, self.weight)[self.component]
        self.starts = np.flatnonzero(np.diff(self.component, prepend=-1))

    def sum(self, values: np.ndarray) -> np.ndarray:
        """``Σ_n w_kn v_kn`` for every component k: per-pair values ``(P, ...)`` → ``(K, ...)``."""
        weighted = values * self.weight.reshape((-1,) + (1,) * (values.ndim - 1))
        return np.add.reduceat(weighted, self.starts, axis=0)


def weighted_covariance(points: np.ndarray, mean: np.ndarray, weights: np.ndarray | None = None,
                        regularization: np.ndarray = TRAJECTORY_REGULARIZATION) -> np.ndarray:
    """``Σ = Σ_n w_n e_n e_nᵀ + diag(λ)``, ``e_n = Log_μ(x_n)`` (ML, no Bessel factor), symmetrized.

    ``points (N, n)``, ``mean (n,)``, ``weights (N,)`` (normalized here), ``regularization`` per tangent
    coordinate (its first ``d`` entries are used) → ``(d, d)``.
    """
    points = np.asarray(points, dtype=float)
    weights = np.ones(len(points)) if weights is None else np.asarray(weights, dtype=float)
    return weighted_covariances(points, np.asarray(mean, dtype=float)[None], weights[None], regularization)[0]


def weighted_covariances(points: np.ndarray, means: np.ndarray, weights: np.ndarray,
                         regularization: np.ndarray = TRAJECTORY_REGULARIZATION) -> np.ndarray:
    """K weighted covariances of the same points about K means: ``(N, n)``, ``(K, n)``, ``(K, N)`` → ``(K, d, d)``."""
    pairs = _WeightedPairs(weights)
    errors = manifold.log(means[pairs.component], points[pairs.sample])           # (P, d)
    covariances = pairs.sum(errors[:, :, None] * errors[:, None, :])
    covariances = 0.5 * (covariances + np.swapaxes(covariances, 1, 2))
    return covariances + np.diag(regularization_for(errors.shape[-1], regularization))


def fit(points: np.ndarray, weights: np.ndarray | None = None, regularization: np.ndarray = TRAJECTORY_REGULARIZATION,
        initial: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Maximum-likelihood Gaussian ``(μ (n,), Σ (d, d))`` of weighted points ``(N, n)`` (Karcher mean + covariance)."""
    mean = karcher_mean(points, weights, initial)
    return mean, weighted_covariance(points, mean, weights, regularization)


def transform(mean: np.ndarray, covariance: np.ndarray, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Push a Gaussian forward by a frame: ``(μ, Σ) ⊗ X = (f_X(μ), A_X Σ A_Xᵀ)`` (docs/theory.md §4, paper eq. (1)).

    ``mean (..., n)``, ``covariance (..., d, d)``, ``frame (..., 7)`` (broadcast) → the world Gaussian.
    """
    jacobian = frames.tangent_jacobian(frame, np.shape(mean)[-1])
    return frames.to_world(frame, mean), jacobian @ covariance @ np.swapaxes(jacobian, -1, -2)


def transform_velocities(velocity_mean: np.ndarray, cross: np.ndarray, velocity_covariance: np.ndarray,
                         frame: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The velocity block of a tangent-bundle Gaussian pushed forward by a frame (docs/theory.md §6.7):
    ``(A_X v̄, A_X C A_Xᵀ, A_X Σ_v A_Xᵀ)``; with :func:`transform` of the pose part this is the joint
    push-forward ``Ã Σ̃ Ãᵀ``, ``Ã = blockdiag(A_X, A_X)``.

    ``velocity_mean (..., d)``, ``cross (..., d, d)`` (``C = Cov(ξ̇, Log_μ ξ)``), ``velocity_covariance (..., d, d)``,
    ``frame (..., 7)`` (broadcast).
    """
    jacobian = frames.tangent_jacobian(frame, np.shape(velocity_mean)[-1] + 1)
    transposed = np.swapaxes(jacobian, -1, -2)
    return ((jacobian @ np.asarray(velocity_mean)[..., None])[..., 0], jacobian @ cross @ transposed,
            jacobian @ velocity_covariance @ transposed)


def to_local(mean: np.ndarray, covariance: np.ndarray, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Express a world Gaussian in a frame: ``(f_X⁻¹(μ), A_Xᵀ Σ A_X)``; shapes as :func:`transform`."""
    return transform(mean, covariance, frames.inverse(frame))


def seen_from(base: np.ndarray, mean: np.ndarray, covariance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A Gaussian seen from the tangent space at ``base``: offset ``Log_b(μ)`` and ``Γ_{μ→b} Σ Γ_{μ→b}ᵀ``.

    ``base (..., n)``, ``mean (..., n)``, ``covariance (..., d, d)`` → ``(..., d)``, ``(..., d, d)``.
    """
    gamma = manifold.transport(mean, base)
    return manifold.log(base, mean), gamma @ covariance @ np.swapaxes(gamma, -1, -2)


def check_covariances(covariances: np.ndarray, where: str) -> None:
    """Raise :class:`InvalidInput` unless every ``(..., n, n)`` matrix is symmetric with eigenvalues in
    :data:`COVARIANCE_EIGENVALUE_RANGE` (float64 expected)."""
    if covariances.size == 0:
        return
    low, high = COVARIANCE_EIGENVALUE_RANGE
    if not np.allclose(covariances, np.swapaxes(covariances, -1, -2), atol=1e-9):
        raise InvalidInput(f"{where} is not symmetric positive definite (not symmetric)")
    eigenvalues = np.linalg.eigvalsh(covariances)
    if np.any(eigenvalues[..., 0] < low) or np.any(eigenvalues[..., -1] > high):
        raise InvalidInput(f"{where} is not symmetric positive definite within the limits (eigenvalues "
                           f"{eigenvalues.min():.3g}..{eigenvalues.max():.3g}, accepted {low:g}..{high:g})")



VELOCITY_REGULARIZATION = np.array([1e-4] * 3 + [1e-3] * 3 + [1e-4])
"""Default per-coordinate variance floor of the velocity block of a tangent-bundle trajectory model:
(m/s)² ×3, (S³-rad/s)² ×3, (m/s)² — 1 cm/s, 0.03 S³-rad/s and 1 cm/s of gripper rate."""


def joint_covariances(covariances: np.ndarray, cross: np.ndarray, velocity_covariances: np.ndarray) -> np.ndarray:
    """The joint covariance ``[[Σ, Cᵀ], [C, Σ_v]]`` ``(..., 2d, 2d)`` of a point's tangent error and its velocity
    from ``Σ (..., d, d)``, ``C = Cov(v, e) (..., d, d)`` and ``Σ_v (..., d, d)`` (docs/theory.md §6.7)."""
    top = np.concatenate([covariances, np.swapaxes(cross, -1, -2)], axis=-1)
    bottom = np.concatenate([cross, velocity_covariances], axis=-1)
    return np.concatenate([top, bottom], axis=-2)


def bundle_log_density_table(x: np.ndarray, velocities: np.ndarray, means: np.ndarray, velocity_means: np.ndarray,
                             joint: np.ndarray) -> np.ndarray:
    """Log-densities of N points with their velocities under K tangent-bundle Gaussians: ``x (N, n)``,
    ``velocities (N, d)``, ``means (K, n)``, ``velocity_means (K, d)``, ``joint (K, 2d, 2d)`` → ``(N, K)``.

    ``log N([Log_μ(x); v − v̄] | 0, Σ_joint)``: the velocity is compared in body coordinates (docs/theory.md §6.7).
    """
    x = np.asarray(x, dtype=float)
    means = np.asarray(means, dtype=float)
    factors = cholesky(joint)                                             # (K, 2d, 2d)
    d2 = factors.shape[-1]
    errors = np.concatenate([_all_pairs_log(means, x),
                             np.asarray(velocities, dtype=float)[None] - np.asarray(velocity_means)[:, None]], axis=-1)
    whitened = errors @ np.swapaxes(np.linalg.inv(factors), -1, -2)
    mahalanobis = np.sum(whitened**2, axis=-1)
    log_dets = 2.0 * np.sum(np.log(np.diagonal(factors, axis1=-2, axis2=-1)), axis=-1)
    return (-0.5 * (d2 * _LOG_2PI + log_dets[:, None] + mahalanobis)).T


def weighted_bundle_statistics(points: np.ndarray, velocities: np.ndarray, means: np.ndarray, weights: np.ndarray,
                               regularization: np.ndarray = TRAJECTORY_REGULARIZATION,
                               velocity_regularization: np.ndarray = VELOCITY_REGULARIZATION
                               ) -> tuple[np.ndarray, np.ndarray]:
    """K weighted velocity means ``(K, d)`` and joint covariances ``(K, 2d, 2d)`` of the same points
    ``(N, n)`` with velocities ``(N, d)`` about the K (Karcher) means ``(K, n)``, weights ``(K, N)``:
    ``v̄ = Σ w v``, ``Σ_joint = Σ w r rᵀ + diag(λ, λ_v)`` with ``r = [Log_μ(x); v − v̄]``."""
    pairs = _WeightedPairs(weights)
    velocities = np.asarray(velocities, dtype=float)
    velocity_means = pairs.sum(velocities[pairs.sample])
    errors = np.concatenate([manifold.log(means[pairs.component], points[pairs.sample]),
                             velocities[pairs.sample] - velocity_means[pairs.component]], axis=-1)
    joint = pairs.sum(errors[:, :, None] * errors[:, None, :])
    joint = 0.5 * (joint + np.swapaxes(joint, 1, 2))
    d = velocities.shape[-1]
    floor = np.concatenate([regularization_for(d, regularization), regularization_for(d, velocity_regularization)])
    return velocity_means, joint + np.diag(floor)
