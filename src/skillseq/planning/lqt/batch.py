"""The batch least-squares LQT in the single tangent space ``T_{x_1}``: a test oracle for the Riccati pass.

    batch = track_batch(means, covariances, start, options=TrackingOptions())
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from skillseq.errors import NumericalError
from skillseq.geometry import manifold
from skillseq.planning.lqt.options import DEFAULT_DT, DIM, STATE_DIM, TrackingOptions
from skillseq.planning.lqt.problem import quadratic_cost, tracking_problem, tracking_terms


@dataclass(frozen=True)
class BatchLQTResult:
    """Solution of :func:`track_batch` (single tangent space ``T_{x_1}``, open loop).

    Attributes:
        controls: ``(T−1, 7)`` optimal ``u_t`` in ``T_{x_1}``.
        tangent_states: ``(T, 14)`` ``z_t = [Log_{x_1}(x_t); v_t]`` predicted by the linear model in ``T_{x_1}``.
        states: ``(T, 8)`` ``Exp_{x_1}`` of the predicted position errors (exact only in Euclidean cases).
        cost: the quadratic cost of the linear problem in ``T_{x_1}`` at the optimum.
    """

    controls: np.ndarray
    tangent_states: np.ndarray
    states: np.ndarray
    cost: float


def track_batch(means: np.ndarray, covariances: np.ndarray, start: np.ndarray,
                start_velocity: np.ndarray | None = None, dt: float = DEFAULT_DT,
                options: TrackingOptions = TrackingOptions()) -> BatchLQTResult:
    """Batch least-squares LQT in the single tangent space ``T_{x_1}`` — a test oracle.

    With ``z = [Log_{x_1}(x); v]`` stacked over time, ``z = S_x z_1 + S_u u`` where
    ``S_x = [I; A; …; A^{T−1}]`` and ``S_u`` is block lower-triangular with block ``(t, s) = A^{t−s−1} B``
    (``A^n = [[I, nΔt I], [0, I]]``). The minimizer of ``(z − ρ)ᵀ Q (z − ρ) + uᵀ (I ⊗ R) u`` with
    ``ρ_t = [Log_{x_1}(μ̂_t); 0]``, ``Q_t = blockdiag(Γ_{μ̂_t→x_1} Σ̂_t⁻¹ Γᵀ, Q_v)`` is

        u* = (S_uᵀ Q S_u + I ⊗ R)⁻¹ S_uᵀ Q (ρ − S_x z_1)      (Cholesky solve).

    It equals the first pass of :func:`skillseq.planning.lqt.track` whenever that pass's manifold rollout matches the linear
    model (e.g. all quaternions equal, orientation uncoupled). Memory and time are ``O(T²)`` and
    ``O(T³)``: use it for tests and short horizons only.

    Args: as :func:`skillseq.planning.lqt.track` (``options.max_passes`` and ``options.tol`` are not used: there is no iteration).

    Returns:
        :class:`BatchLQTResult`.
    """
    problem = tracking_problem(means, covariances, start, start_velocity, dt, options)
    n_steps = problem.means.shape[0]
    h, b1 = problem.dt, problem.b1
    weights, targets = tracking_terms(problem, np.broadcast_to(problem.start, (n_steps, 8)))
    steps = np.arange(n_steps, dtype=float)
    # Free response S_x z_1: the position error grows linearly with the start velocity.
    free = np.concatenate([steps[:, None] * h * problem.start_velocity,
                           np.tile(problem.start_velocity, (n_steps, 1))], axis=1)
    if n_steps == 1:
        cost = quadratic_cost(free, targets, weights)
        return BatchLQTResult(np.zeros((0, DIM)), free, problem.start[None].copy(), cost)
    # Scalar pattern of S_u (A and B are Kronecker products with I₇): rows (t, position/velocity), columns s.
    lag = steps[:, None] - np.arange(n_steps - 1, dtype=float)[None, :]  # t − s
    causal = lag >= 1
    pattern = np.zeros((n_steps, 2, n_steps - 1))
    pattern[:, 0, :] = np.where(causal, b1 + (lag - 1) * h * h, 0.0)
    pattern[:, 1, :] = np.where(causal, h, 0.0)
    s_u = np.kron(pattern.reshape(2 * n_steps, n_steps - 1), np.eye(DIM)).reshape(n_steps, STATE_DIM, -1)
    weighted = np.einsum("tij,tjn->tin", weights, s_u)
    hessian = np.einsum("tim,tin->mn", s_u, weighted) + problem.control_weight * np.eye(s_u.shape[-1])
    gradient = np.einsum("tin,ti->n", weighted, targets - free)
    try:
        controls = cho_solve(cho_factor(hessian, lower=True), gradient)
    except np.linalg.LinAlgError as exc:  # pragma: no cover - R ≻ 0 keeps the Hessian SPD
        raise NumericalError(f"track_batch: condensed Hessian is not positive definite ({exc})") from None
    tangent_states = free + np.einsum("tin,n->ti", s_u, controls)
    cost = quadratic_cost(tangent_states, targets, weights) + problem.control_weight * float(controls @ controls)
    states = manifold.exp(problem.start, tangent_states[:, :DIM])
    return BatchLQTResult(controls.reshape(n_steps - 1, DIM), tangent_states, states, float(cost))
