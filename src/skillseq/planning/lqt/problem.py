"""The tracking problem of the LQT: validated inputs, the weights and targets of a tangent space, and J.

    problem = tracking_problem(means, covariances, start, start_velocity, dt, options)
    weights, targets = tracking_terms(problem, base)     # Q_t, ρ_t in T_{base_t}
    cost(problem, states, velocities, controls)          # J on the manifold

J (docs/theory.md, "Riemannian LQT"; the paper's §V-A.2):

    J = Σ_{t=1}^{T} Log_{μ̂_t}(x_t)ᵀ Σ̂_t⁻¹ Log_{μ̂_t}(x_t) + Σ_{t=1}^{T−1} u_tᵀ R u_t + v_Tᵀ Q_{v,T} v_T.

With velocity targets v̂_t (a model with velocity features, docs/theory.md §12.5) the tracking term is the
joint Mahalanobis distance ``r_tᵀ Λ_t r_t``, ``r_t = [Log_{μ̂_t}(x_t); Γ_{x_t→μ̂_t} v_t − v̂_t]``, Λ_t ``(14, 14)``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from skillseq import validation
from skillseq.errors import InvalidInput
from skillseq.geometry import manifold
from skillseq.planning.lqt.options import DIM, STATE_DIM, TrackingOptions

S3 = manifold.TANGENT_ORIENTATION


class Problem(NamedTuple):
    """Validated inputs of one LQT problem.

    Attributes:
        means: ``(T, 8)`` μ̂_t; precisions: ``(T, 7, 7)`` Σ̂_t⁻¹ in ``T_{μ̂_t}``.
        start: ``(8,)`` x_1; start_velocity: ``(7,)`` v_1 in ``T_{x_1}``.
        dt: Δt in seconds; control_weight: r; terminal_velocity_weight: q_v.
        b1: position row of B: 0 (``b_mode="paper"``) or ½Δt² (``"exact"``).
        velocity_means: ``(T, 7)`` velocity targets v̂_t in ``T_{μ̂_t}``, or None (the paper's LQT); with them
            ``precisions`` are the joint ``(T, 14, 14)``.
    """

    means: np.ndarray
    precisions: np.ndarray
    start: np.ndarray
    start_velocity: np.ndarray
    dt: float
    control_weight: float
    terminal_velocity_weight: float
    b1: float
    velocity_means: np.ndarray = None  # type: ignore[assignment]  (None: no velocity targets)

    @property
    def n_steps(self) -> int:
        """T."""
        return self.means.shape[0]


def tracking_problem(means: object, covariances: object, start: object, start_velocity: object, dt: object,
                     options: TrackingOptions, velocity_means: object = None, pose_only_steps: int = 0) -> Problem:
    """Check the inputs of :func:`skillseq.planning.lqt.track` and invert the covariances.

    With velocity targets, the first ``pose_only_steps`` steps get the precision of the pose marginal only,
    ``blockdiag(Σ̂_pp⁻¹, 0)``: their velocity targets do not pull.

    Raises:
        InvalidInput: naming the offending argument (and index) for wrong shapes, non-finite values,
            non-unit quaternions, non-SPD covariances or options that are not :class:`TrackingOptions`.
    """
    means = validation.robot_states(means, "means", ndim=2)
    n_steps = means.shape[0]
    if n_steps < 1:
        raise InvalidInput("means: expected at least one time step, got shape (0, 8)")
    size = DIM if velocity_means is None else STATE_DIM
    covariances = validation.as_array(covariances, f"covariances{'' if velocity_means is None else ' (with velocity targets)'}",
                                      (size, size), ndim=3)
    if covariances.shape[0] != n_steps:
        raise InvalidInput(f"covariances: expected {n_steps} matrices (one per row of means), "
                           f"got shape {covariances.shape}")
    start = validation.robot_states(start, "start", ndim=1)
    if start_velocity is None:
        velocity = np.zeros(DIM)
    else:
        velocity = validation.as_array(start_velocity, "start_velocity", (DIM,), ndim=1)
    if not isinstance(options, TrackingOptions):
        raise InvalidInput(f"options: expected a skillseq.planning.lqt.TrackingOptions, got {type(options).__name__}")
    h = validation.positive_number(dt, "dt")
    if velocity_means is not None:
        velocity_means = validation.as_array(velocity_means, "velocity_means", (n_steps, DIM), ndim=2)
    weights = precisions(covariances)
    if pose_only_steps:
        if velocity_means is None or not 0 <= pose_only_steps <= n_steps:
            raise InvalidInput(f"pose_only_steps: expected 0..{n_steps} with velocity targets, got {pose_only_steps}"
                               f"{'' if velocity_means is not None else ' without velocity targets'}")
        weights[:pose_only_steps] = 0.0
        weights[:pose_only_steps, :DIM, :DIM] = precisions(np.ascontiguousarray(covariances[:pose_only_steps, :DIM, :DIM]))
    return Problem(means=means, precisions=weights, start=start, start_velocity=velocity, dt=h,
                   control_weight=options.control_weight, terminal_velocity_weight=options.terminal_velocity_weight,
                   b1=0.0 if options.b_mode == "paper" else 0.5 * h * h, velocity_means=velocity_means)


def precisions(covariances: np.ndarray) -> np.ndarray:
    """Σ⁻¹ of SPD covariances ``(T, d, d)`` via Cholesky; raises naming the first bad index.

    A component sequence repeats each component's covariance over its duration, so only the first of
    every run of identical consecutive matrices is checked and inverted.
    """
    n_steps = covariances.shape[0]
    first = np.ones(n_steps, dtype=bool)
    first[1:] = np.any(covariances[1:] != covariances[:-1], axis=(1, 2))
    unique_index = np.flatnonzero(first)
    unique = covariances[unique_index]
    asymmetry = np.max(np.abs(unique - np.swapaxes(unique, -1, -2)), axis=(-2, -1))
    scale = np.max(np.abs(unique), axis=(-2, -1))
    bad = np.flatnonzero(asymmetry > 1e-9 * scale)
    if bad.size:
        index = unique_index[bad[0]]
        raise InvalidInput(f"covariances[{index}] is not symmetric (max |Σ − Σᵀ| = {asymmetry[bad[0]]:.3g})")
    unique = 0.5 * (unique + np.swapaxes(unique, -1, -2))
    eigenvalues = np.linalg.eigvalsh(unique)
    # A covariance conditioned beyond 1e14 cannot be inverted meaningfully in double precision.
    bad = np.flatnonzero(eigenvalues[:, 0] <= 1e-14 * np.maximum(eigenvalues[:, -1], 0.0))
    if bad.size:
        index, values = unique_index[bad[0]], eigenvalues[bad[0]]
        raise InvalidInput(f"covariances[{index}] is not symmetric positive definite "
                           f"(eigenvalues from {values[0]:.3g} to {values[-1]:.3g})")
    try:
        inverse_factor = np.linalg.inv(np.linalg.cholesky(unique))
    except np.linalg.LinAlgError:  # only at the edge of the conditioning test above
        raise InvalidInput("covariances: a matrix is numerically singular (Cholesky failed)") from None
    result = np.swapaxes(inverse_factor, -1, -2) @ inverse_factor  # L⁻ᵀ L⁻¹, exactly symmetric
    return result[np.cumsum(first) - 1]


def tracking_terms(problem: Problem, base: np.ndarray, log_to_means: np.ndarray | None = None,
                   rotation_to_base: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """State weights ``Q_t`` ``(T, 14, 14)`` and targets ``ρ_t`` ``(T, 14)`` in ``T_{base_t}``.

    ``Q_t``'s position block is ``Γ_{μ̂_t→x̄_t} Σ̂_t⁻¹ Γᵀ``, its velocity block ``Q_{v,T}`` at the last step
    and zero before; ``ρ_t = [Log_{x̄_t}(μ̂_t); 0]``. With velocity targets ``Q_t = G Λ_t Gᵀ`` (G = I₂ ⊗ Γ_{μ̂_t→x̄_t},
    plus ``Q_{v,T}`` at the last step) and ``ρ_t = [Log_{x̄_t}(μ̂_t); Γ_{μ̂_t→x̄_t} v̂_t]``. ``log_to_means`` and
    ``rotation_to_base`` (the S³ block of ``Γ_{μ̂_t→x̄_t}``) may be passed when already computed.
    """
    n_steps = base.shape[0]
    if log_to_means is None:
        log_to_means = manifold.log(base, problem.means)
    if rotation_to_base is None:
        # Γ_{μ̂→x̄} = Γ_{x̄→μ̂}ᵀ = Rot(−Log_{x̄}(μ̂))ᵀ = Rot(+Log_{x̄}(μ̂)) on the S³ block.
        rotation_to_base = manifold.rotation_exp(log_to_means[:, S3])
    gamma = np.broadcast_to(np.eye(DIM), (n_steps, DIM, DIM)).copy()
    gamma[:, S3, S3] = rotation_to_base
    weights = np.zeros((n_steps, STATE_DIM, STATE_DIM))
    targets = np.zeros((n_steps, STATE_DIM))
    targets[:, :DIM] = log_to_means
    if problem.velocity_means is None:
        weights[:, :DIM, :DIM] = gamma @ problem.precisions @ np.swapaxes(gamma, -1, -2)
    else:
        doubled = np.zeros((n_steps, STATE_DIM, STATE_DIM))
        doubled[:, :DIM, :DIM] = doubled[:, DIM:, DIM:] = gamma
        weights[:] = doubled @ problem.precisions @ np.swapaxes(doubled, -1, -2)
        targets[:, DIM:] = (gamma @ problem.velocity_means[:, :, None])[:, :, 0]
    weights[-1, DIM:, DIM:] += problem.terminal_velocity_weight * np.eye(DIM)
    return weights, targets


def cost(problem: Problem, states: np.ndarray, velocities: np.ndarray, controls: np.ndarray) -> float:
    """:func:`cost_reference` by the compiled kernel (:func:`skillseq.planning.lqt.kernel.cost`); with velocity
    targets by :func:`cost_reference` itself."""
    from skillseq.planning.lqt import kernel

    if problem.velocity_means is not None:
        return cost_reference(problem, states, velocities, controls)
    return float(kernel.cost(np.ascontiguousarray(problem.means), np.ascontiguousarray(problem.precisions),
                             np.ascontiguousarray(states, dtype=float), np.ascontiguousarray(velocities, dtype=float),
                             np.ascontiguousarray(controls, dtype=float).reshape(-1, DIM), float(problem.control_weight),
                             float(problem.terminal_velocity_weight)))


def cost_reference(problem: Problem, states: np.ndarray, velocities: np.ndarray, controls: np.ndarray) -> float:
    """J on the manifold: ``Σ Log_μ̂(x)ᵀ Σ̂⁻¹ Log_μ̂(x) + r Σ ‖u‖² + q_v ‖v_T‖²`` (no transport needed); with
    velocity targets the tracking residual is ``[Log_μ̂(x); Γ_{x→μ̂} v − v̂]`` (module docstring)."""
    errors = manifold.log(problem.means, states)
    if problem.velocity_means is not None:
        moved = (manifold.transport(states, problem.means) @ np.asarray(velocities)[:, :, None])[:, :, 0]
        errors = np.concatenate([errors, moved - problem.velocity_means], axis=1)
    tracking = float(np.einsum("ti,tij,tj->", errors, problem.precisions, errors))
    effort = problem.control_weight * float(np.sum(controls * controls))
    final = problem.terminal_velocity_weight * float(velocities[-1] @ velocities[-1])
    return tracking + effort + final


def quadratic_cost(states: np.ndarray, targets: np.ndarray, weights: np.ndarray) -> float:
    """``Σ_t (z_t − ρ_t)ᵀ Q_t (z_t − ρ_t)`` for states and targets ``(T, 14)``, weights ``(T, 14, 14)``."""
    residual = states - targets
    return float(np.einsum("ti,tij,tj->", residual, weights, residual))
