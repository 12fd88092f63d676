"""One Riccati pass of the LQT: the LQ problem linearized about a nominal, and its backward recursion.

    stacked, augmented = local_problem(problem, nominal)      # [Ā_t | B̄_t], Q̄_t
    gains = backward(stacked, augmented, problem.control_weight)   # K̄_t, u = −K̄_t [z; 1]

The local state about the nominal ``x̄`` is ``z_t = [Log_{x̄_t}(x_t); Γ_{x_t→x̄_t} v_t]`` and the dynamics

    z_{t+1} ≈ G_t (A z_t + B u_t − c_t),  G_t = I₂ ⊗ Γ_{x̄_t→x̄_{t+1}},  c_t = [Log_{x̄_t}(x̄_{t+1}); 0],

with ``A = [[I, Δt I], [0, I]]``, ``B = [[b₁ I], [Δt I]]`` (docs/theory.md, "Riemannian LQT").
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

from skillseq.errors import NumericalError
from skillseq.geometry import manifold
from skillseq.planning.lqt.options import AUGMENTED_DIM, DIM, STATE_DIM
from skillseq.planning.lqt.problem import S3, Problem, tracking_terms


def local_problem(problem: Problem, nominal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`local_problem_reference` by the compiled kernel (:func:`skillseq.planning.lqt.kernel.local_problem`):
    same arguments and result up to round-off."""
    from skillseq.planning.lqt import kernel

    if problem.velocity_means is not None:      # velocity targets: the numpy reference (full 14×14 weights)
        return local_problem_reference(problem, nominal)
    return kernel.local_problem(np.ascontiguousarray(problem.means), np.ascontiguousarray(problem.precisions),
                                np.ascontiguousarray(nominal, dtype=float), float(problem.dt), float(problem.b1),
                                float(problem.terminal_velocity_weight))


def local_problem_reference(problem: Problem, nominal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The LQ problem of one pass in augmented form, batched over time.

    With ``z̄ = [z; 1]`` (15-vector) the affine dynamics and the tracking cost become homogeneous:

        z̄_{t+1} = Ā_t z̄_t + B̄_t u_t,  Ā_t = [[G_t A, −G_t c_t], [0, 1]],  B̄_t = [[G_t B], [0]],
        (z_t − ρ_t)ᵀ Q_t (z_t − ρ_t) = z̄_tᵀ Q̄_t z̄_t,  Q̄_t = [[Q_t, −Q_t ρ_t], [−ρ_tᵀ Q_t, ρ_tᵀ Q_t ρ_t]],

    so that the recursions for ``P_t`` and ``p_t`` are one Riccati recursion on ``P̄_t = [[P_t, −p_t], [−p_tᵀ, ·]]``.
    ``G_t = I₂ ⊗ Γ_t`` and ``A, B`` are Kronecker products with I₇, so ``G_t A = [[Γ_t, Δt Γ_t], [0, Γ_t]]`` and
    ``G_t B = [b₁ Γ_t; Δt Γ_t]``. All logs and transports of the pass (consecutive nominal points, and nominal
    to means) come from one batched :func:`manifold.log` and one :func:`manifold.rotation_exp` call.

    Returns:
        ``C_t = [Ā_t | B̄_t]`` ``(T − 1, 15, 22)`` and ``Q̄_t`` ``(T, 15, 15)``.
    """
    h, b1 = problem.dt, problem.b1
    n_steps = nominal.shape[0]
    n_controls = n_steps - 1
    logs = manifold.log(np.concatenate([nominal[:-1], nominal]), np.concatenate([nominal[1:], problem.means]))
    # Γ_{x̄_t→x̄_{t+1}} = Rot(−c_t) on S³; Γ_{μ̂_t→x̄_t} = Rot(+ρ_t) (see tracking_terms).
    signs = np.concatenate([-np.ones(n_controls), np.ones(n_steps)])[:, None]
    rotations = manifold.rotation_exp(signs * logs[:, S3])
    offset, step_rotation = logs[:n_controls], rotations[:n_controls]
    gamma = np.broadcast_to(np.eye(DIM), (n_controls, DIM, DIM)).copy()
    gamma[:, S3, S3] = step_rotation
    m = STATE_DIM
    stacked = np.zeros((n_controls, AUGMENTED_DIM, AUGMENTED_DIM + DIM))
    stacked[:, :DIM, :DIM] = gamma
    stacked[:, :DIM, DIM:m] = h * gamma
    stacked[:, DIM:m, DIM:m] = gamma
    stacked[:, :DIM, m] = -(gamma @ offset[:, :, None])[:, :, 0]
    stacked[:, m, m] = 1.0
    stacked[:, :DIM, AUGMENTED_DIM:] = b1 * gamma
    stacked[:, DIM:m, AUGMENTED_DIM:] = h * gamma
    weights, targets = tracking_terms(problem, nominal, logs[n_controls:], rotations[n_controls:])
    weighted_targets = (weights @ targets[:, :, None])[:, :, 0]
    augmented = np.zeros((n_steps, AUGMENTED_DIM, AUGMENTED_DIM))
    augmented[:, :m, :m] = weights
    augmented[:, :m, m] = -weighted_targets
    augmented[:, m, :m] = -weighted_targets
    augmented[:, m, m] = np.sum(targets * weighted_targets, axis=1)
    return stacked, augmented


def backward(stacked: np.ndarray, augmented: np.ndarray, control_weight: float) -> np.ndarray:
    """:func:`backward_reference` by the compiled kernel (:func:`skillseq.planning.lqt.kernel.backward`):
    same arguments and result up to round-off.

    Raises:
        NumericalError: a control Hessian ``R + B̄ᵀ P̄ B̄`` is not positive definite.
    """
    from skillseq.planning.lqt import kernel

    gains, failed = kernel.backward(np.ascontiguousarray(stacked), np.ascontiguousarray(augmented),
                                    float(control_weight))
    if failed:
        raise NumericalError(f"Riccati step {failed - 1}: control Hessian R + BᵀPB is not positive definite")
    return gains


def backward_reference(stacked: np.ndarray, augmented: np.ndarray, control_weight: float) -> np.ndarray:
    """Backward Riccati recursion on the augmented state; returns ``K̄_t = [K_t, −k_t]`` ``(T−1, 7, 15)``.

    ``P̄_T = Q̄_T``; for ``t = T−1 … 1`` with ``S = [Ā_t B̄_t]ᵀ P̄_{t+1} [Ā_t B̄_t]``:
    ``H = R + B̄ᵀ P̄ B̄``, ``K̄_t = H⁻¹ B̄ᵀ P̄ Ā``, ``P̄_t = Q̄_t + Āᵀ P̄ Ā − (B̄ᵀ P̄ Ā)ᵀ K̄_t`` (symmetrized),
    and ``u = −K̄_t z̄``. The loop is sequential and its matrices small, so numpy's per-call overhead
    dominates: each step is two products for ``S``, one LAPACK Cholesky solve (``dposv``) and one product.

    Raises:
        NumericalError: a control Hessian ``R + B̄ᵀ P̄ B̄`` is not positive definite.
    """
    stacked, augmented = list(stacked), list(augmented)   # indexing a list is cheaper in the sequential loop
    n_controls = len(stacked)
    gains: list[np.ndarray] = [None] * n_controls  # type: ignore[list-item]
    control_hessian = control_weight * np.eye(DIM)
    value = augmented[-1]
    posv, dot = lapack.dposv, np.dot  # np.dot on 2-D arrays has less call overhead than `@`
    half = np.empty((AUGMENTED_DIM, AUGMENTED_DIM + DIM))
    block = np.empty((AUGMENTED_DIM + DIM, AUGMENTED_DIM + DIM))
    correction = np.empty((AUGMENTED_DIM, AUGMENTED_DIM))
    for t in range(n_controls - 1, -1, -1):
        step = stacked[t]
        dot(value, step, half)
        dot(step.T, half, block)
        cross = block[AUGMENTED_DIM:, :AUGMENTED_DIM]
        _, gain, info = posv(block[AUGMENTED_DIM:, AUGMENTED_DIM:] + control_hessian, cross)
        if info != 0:
            raise NumericalError(f"Riccati step {t}: control Hessian R + BᵀPB is not positive definite "
                                 f"(LAPACK dposv info {info})")
        gains[t] = gain
        dot(cross.T, gain, correction)
        value = augmented[t] + block[:AUGMENTED_DIM, :AUGMENTED_DIM]
        value -= correction
        value += value.T  # symmetrize: round-off would otherwise make P̄ drift from symmetric
        value *= 0.5
    return np.array(gains)


def damped(gains: np.ndarray, velocities: np.ndarray, controls: np.ndarray, step: float) -> np.ndarray:
    """Gains whose law moves only ``step`` of the way from the previous rollout to the new LQ solution.

    The nominal of this pass is the previous rollout, with velocities ``v̄_t`` ``(T, 7)`` and controls ``ū_t``
    ``(T−1, 7)`` in ``T_{x̄_t}``; on it ``z̄_t = [0; v̄_t; 1]``. The law ``u = −K̄_t z̄ − (1 − α) Δ_t`` with
    ``Δ_t = −K̄_t [0; v̄_t; 1] − ū_t`` is the new law for ``α = 1`` and reproduces the previous rollout
    exactly for ``α = 0`` (iLQR's line search on the feed-forward). Returns ``(T−1, 7, 15)``.
    """
    shift = -np.einsum("tij,tj->ti", gains[:, :, DIM:STATE_DIM], velocities[:-1]) - gains[:, :, STATE_DIM] - controls
    result = gains.copy()
    result[:, :, STATE_DIM] += (1.0 - step) * shift
    return result
