"""Riemannian linear quadratic tracking on R³ × S³ × R¹ (paper §V-A.2, math.md §12).

Given the global Gaussians ``(μ̂_t, Σ̂_t)`` of a component sequence (one per time step) and the start
state ``x_1``, find accelerations ``u_1 … u_{T−1}`` minimizing

    J = Σ_{t=1}^{T} Log_{x_t}(μ̂_t)ᵀ Q̂_t Log_{x_t}(μ̂_t) + Σ_{t=1}^{T−1} u_tᵀ R u_t + v_Tᵀ Q_{v,T} v_T,
    Q̂_t = Γ_{μ̂_t→x_t} Σ̂_t⁻¹ Γ_{μ̂_t→x_t}ᵀ,   R = r I₇,   Q_{v,T} = q_v I₇,

subject to the tangent-space double integrator ``A = [[I, Δt I], [0, I]]``, ``B = [[b₁ I], [Δt I]]``
(``b₁ = 0`` as printed in the paper, ``b_mode="paper"``; ``b₁ = ½Δt²`` for ``b_mode="exact"``) and the
manifold update

    x_{t+1} = Exp_{x_t}(Δt v_t + b₁ u_t),    v_{t+1} = Γ_{x_t→x_{t+1}}(v_t + Δt u_t).

Because the tracking term is a Mahalanobis distance, ``Log_x(μ)ᵀ Q̂ Log_x(μ) = Log_μ(x)ᵀ Σ̂⁻¹ Log_μ(x)``
(``Γ_{x→μ} Log_x(μ) = −Log_μ(x)``, Γ orthogonal): J is the negative log-likelihood of the reference
under the component sequence, up to constants, plus the control effort.

Two solvers:

* :func:`track` — the library's solver (math.md §12.1): Riccati recursions iterated along a nominal
  trajectory, with every precision, velocity and value function parallel-transported between the
  tangent spaces of consecutive nominal points, and an exact closed-loop rollout on the manifold after
  every pass. The first pass is the ordinary LQT in ``T_{x_1}``.
* :func:`track_batch` — the batch least-squares solution in the single tangent space ``T_{x_1}``
  (math.md §12.3). Memory ``O(T²)``; it is a test oracle for the Riccati recursion, not a planner.

Units: positions and the gripper in metres, orientations in S³-radians (half the rotation angle,
math.md §2.2), time in seconds. Velocities are in m/s and S³-rad/s, controls (accelerations) in m/s²
and S³-rad/s², all in left-trivialized (body) tangent coordinates of the current pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.linalg import cho_factor, cho_solve, lapack

from skillseq import validation
from skillseq.errors import InvalidInput, NumericalError
from skillseq.geometry import manifold

DIM = 7
"""Tangent dimension of R³ × S³ × R¹."""

STATE_DIM = 2 * DIM
"""Size of the tangent-space LQ state ``[position error; velocity]``."""

DEFAULT_DT = 0.02
"""Sampling period in seconds (50 Hz, paper §VI-A)."""

DEFAULT_CONTROL_WEIGHT = 1.0
"""Default ``r`` of ``R = r I₇`` (per step, in (m/s²)⁻² and (S³-rad/s²)⁻²).

With the double integrator, tracking precision ``λ`` against ``r`` gives a closed loop of natural
frequency about ``(λ / r)^{1/4}`` (the continuous-time LQR of ``ë = u``). For typical skill covariances
— position std 1 cm (λ = 10⁴ m⁻²), orientation std 0.05 S³-rad (λ = 400) — ``r = 1`` gives about
10 rad/s in position and 4.5 rad/s in orientation: the reference filters the steps between
consecutive components (each lasts a few to a few tens of 20 ms steps) into a smooth motion with
peak accelerations of about 2 m/s², and it still ends within a fraction of a standard deviation of a
last component held for ~0.3–0.5 s (2–3 time constants). math.md §12's placeholder ``r = 1e-3`` gives
56 rad/s: the reference jumps to each component mean within a step or two, with accelerations of
10–80 m/s². Tighter covariances (e.g. 1 mm at a goal) make the tracking stiffer where it matters.
See bench/planning.py and tests/planning/test_lqt.py.
"""

DEFAULT_TERMINAL_VELOCITY_WEIGHT = 0.0
"""Default ``q_v`` of ``Q_{v,T} = q_v I₇`` (in (m/s)⁻², (S³-rad/s)⁻²): the final velocity is free, as
in the paper, which omits the velocity from the cost. When the last component is held for a few
tenths of a second the reference nearly stops anyway (~1 cm/s). To bring it to rest, use e.g.
``q_v = 1e4``: then a final 1 cm/s costs as much as a 1-std tracking error at 1 cm std, and the final
velocity drops by about 50× (bench and tests)."""

DEFAULT_MAX_PASSES = 15
DEFAULT_TOL = 1e-4
"""Default convergence threshold on the nominal change ``max_t ‖Log_{x̄_t}(x_t)‖`` between passes.

math.md §12.1 suggests 1e-6. The iteration converges linearly at a rate of about 1e-2 per pass and
each pass returns the *new* rollout, so stopping at a change of 1e-4 (0.1 mm, 1e-4 S³-rad) leaves the
reference within about 1e-6 of the fixed point (measured: at most 4e-7 at the paper's Table II
sizes, bench/planning.py) — far below the millimetres an impedance controller tracks — and saves one
of the usual four passes. Pass ``tol=1e-6`` for the stricter criterion.
"""

COST_RTOL = 1e-5
"""A pass is rejected when it raises J above ``(1 + COST_RTOL)`` times the lowest J seen so far.

Why not a strict decrease (math.md §12.1): the transported linearization replaces the differentials of
Log and Exp on S³ by parallel transports, which agree only to first order in the tracking error. The
fixed point of the iteration is therefore not exactly the minimizer of J, and in its last passes J may
creep up by ~1e-10–1e-6 relative while the nominal converges (largest for slow tracking, i.e. large
``r``, and large rotations). A diverging linearization raises J by orders of magnitude more.
"""

STEP_SIZES = (1.0, 0.5, 0.25, 0.125, 0.0625)
"""Backtracking of a pass whose full step raises J: the feed-forward is scaled by these factors in turn
(see :func:`_damped`; α = 0 would reproduce the previous rollout). The first that does not raise J is
accepted; if none does, the previous pass is kept and the iteration stops (math.md §12.1: "accept a
pass only if J decreases"). Only a full step (α = 1) can signal convergence."""

_AUG = STATE_DIM + 1  # the LQ state augmented with a constant 1 carries the affine terms
_S3 = manifold.TANGENT_ORIENTATION
_B_MODES = ("paper", "exact")


def _positive(value: object, name: str, allow_zero: bool = False) -> float:
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InvalidInput(f"{name}: expected a real number, got {value!r}") from None
    if not math.isfinite(number) or number < 0 or (number == 0 and not allow_zero):
        bound = "≥ 0" if allow_zero else "> 0"
        raise InvalidInput(f"{name}: expected a finite number {bound}, got {value!r}")
    return number


@dataclass(frozen=True)
class TrackingOptions:
    """How :func:`track` weighs tracking against effort, and how long it iterates.

    Attributes:
        control_weight: ``r > 0`` of ``R = r I₇`` (default 1.0, see :data:`DEFAULT_CONTROL_WEIGHT`).
        terminal_velocity_weight: ``q_v ≥ 0`` of ``Q_{v,T} = q_v I₇`` (default 0: free final velocity).
        b_mode: ``"paper"`` (``B = [0; Δt I]``, as printed) or ``"exact"`` (``B = [½Δt² I; Δt I]``).
        max_passes: at most this many Riccati passes (≥ 1).
        tol: convergence threshold on the nominal change (see :data:`DEFAULT_TOL`).
    """

    control_weight: float = DEFAULT_CONTROL_WEIGHT
    terminal_velocity_weight: float = DEFAULT_TERMINAL_VELOCITY_WEIGHT
    b_mode: str = "paper"
    max_passes: int = DEFAULT_MAX_PASSES
    tol: float = DEFAULT_TOL

    def __post_init__(self) -> None:
        object.__setattr__(self, "control_weight", _positive(self.control_weight, "control_weight"))
        object.__setattr__(self, "terminal_velocity_weight",
                           _positive(self.terminal_velocity_weight, "terminal_velocity_weight", allow_zero=True))
        if self.b_mode not in _B_MODES:
            raise InvalidInput(f"b_mode: expected one of {_B_MODES}, got {self.b_mode!r}")
        if isinstance(self.max_passes, bool) or not isinstance(self.max_passes, (int, np.integer)) \
                or self.max_passes < 1:
            raise InvalidInput(f"max_passes: expected an integer ≥ 1, got {self.max_passes!r}")
        object.__setattr__(self, "tol", _positive(self.tol, "tol"))


@dataclass(frozen=True)
class LQTResult:
    """Solution of :func:`track`.

    Attributes:
        poses: ``(T, 8)`` reference robot states ``x_1 … x_T`` (unit quaternions); ``poses[0]`` is the start.
        velocities: ``(T, 7)`` ``v_t`` in the tangent space of ``poses[t]``.
        controls: ``(T−1, 7)`` accelerations ``u_t`` in the tangent space of ``poses[t]``.
        feedback_gains: ``(T−1, 7, 14)`` ``K_t`` of the affine feedback law
            ``u = Γ_{x̂_t→x}(−K_t z + k_t)``, ``z = [Log_{x̂_t}(x); Γ_{x→x̂_t} v]`` about the reference
            ``x̂_t = poses[t]`` (Riccati gains of the last accepted pass).
        feedforward: ``(T−1, 7)`` ``k_t`` of that law, chosen so that the reference itself is reproduced
            exactly: ``controls[t] = −K_t [0; velocities[t]] + k_t``. It differs from the Riccati
            feed-forward only by ``K_t`` times the last nominal change (≤ ``tol`` when converged).
        cost: J of the returned reference (manifold rollout, see module docstring).
        n_passes: number of Riccati passes run (a last, rejected pass included).
        converged: the nominal trajectory moved less than ``tol`` in the last pass run.
        cost_history: ``(n_accepted,)`` J after each accepted pass; never above
            ``(1 + COST_RTOL)`` times its running minimum.
        nominal_change: ``max_t ‖Log_{x̄_t}(x_t)‖`` of the last pass run (metres and S³-rad mixed).
    """

    poses: np.ndarray
    velocities: np.ndarray
    controls: np.ndarray
    feedback_gains: np.ndarray
    feedforward: np.ndarray
    cost: float
    n_passes: int
    converged: bool
    cost_history: np.ndarray
    nominal_change: float


@dataclass(frozen=True)
class BatchLQTResult:
    """Solution of :func:`track_batch` (single tangent space ``T_{x_1}``, open loop).

    Attributes:
        controls: ``(T−1, 7)`` optimal ``u_t`` in ``T_{x_1}``.
        tangent_states: ``(T, 14)`` ``z_t = [Log_{x_1}(x_t); v_t]`` predicted by the linear model in ``T_{x_1}``.
        poses: ``(T, 8)`` ``Exp_{x_1}`` of the predicted position errors (exact only in Euclidean cases).
        cost: the quadratic cost of the linear problem in ``T_{x_1}`` at the optimum.
    """

    controls: np.ndarray
    tangent_states: np.ndarray
    poses: np.ndarray
    cost: float


class _Problem(NamedTuple):
    means: np.ndarray        # (T, 8)
    precisions: np.ndarray   # (T, 7, 7) Σ̂_t⁻¹ in T_{μ̂_t}
    start: np.ndarray        # (8,)
    start_velocity: np.ndarray  # (7,) in T_{x_1}
    dt: float
    control_weight: float
    terminal_velocity_weight: float
    b1: float                # position row of B: 0 (paper) or ½Δt² (exact)


# --------------------------------------------------------------------------------------------------
# public entry points


def track(means: np.ndarray, covariances: np.ndarray, start: np.ndarray,
          start_velocity: np.ndarray | None = None, dt: float = DEFAULT_DT,
          options: TrackingOptions = TrackingOptions()) -> LQTResult:
    """Riemannian LQT by Riccati recursions iterated along a nominal trajectory (math.md §12.1).

    Pass ``i`` linearizes the manifold dynamics about the nominal ``x̄`` (pass 1: ``x̄_t = x_1``), with
    the local state ``z_t = [Log_{x̄_t}(x_t); Γ_{x_t→x̄_t} v_t] ∈ T_{x̄_t} × T_{x̄_t}``:

        z_{t+1} ≈ G_t (A z_t + B u_t − c_t),  G_t = I₂ ⊗ Γ_{x̄_t→x̄_{t+1}},  c_t = [Log_{x̄_t}(x̄_{t+1}); 0],

    with cost ``(z_t − ρ_t)ᵀ Q_t (z_t − ρ_t)``, ``ρ_t = [Log_{x̄_t}(μ̂_t); 0]``,
    ``Q_t = blockdiag(Γ_{μ̂_t→x̄_t} Σ̂_t⁻¹ Γᵀ, Q_v)`` (``Q_v = 0`` except ``Q_{v,T}``). The backward
    Riccati recursion gives ``u = −K_t z + k_t``; the controls are then applied on the manifold (exact
    update, closed loop, ``u_t = Γ_{x̄_t→x_t}(−K_t z_t + k_t)``) and the rollout becomes the next
    nominal. A pass is accepted only if it does not raise J (beyond the margin :data:`COST_RTOL`);
    when the full step would, its feed-forward is backtracked (:data:`STEP_SIZES`) before giving up.
    Iteration stops when a full step moves the nominal less than ``tol`` (``max_t ‖Log_{x̄_t}(x_t)‖``),
    when no step lowers J (the previous pass is kept), or after ``max_passes`` passes.

    [decision] In the rollout the S³ part of ``Log_{x̄_t}(x_t)`` is taken without the hemisphere flip
    of math.md §2.2 (both quaternion sequences are continuous from the same start): otherwise the
    feedback error jumps when a rollout overshoots half a turn away from its nominal — typically the
    first pass towards a target rotated by almost 180° — and the iteration can settle on a spinning,
    wrong reference. It equals the library's Log whenever the two are less than half a turn apart.

    Each pass costs ``O(T · 15³)``: the backward recursion is sequential over 15×22 matrices, the
    rollout sequential over the manifold update; the transports are computed batched beforehand.
    Typical skills converge in 3–4 passes; targets far (≳ 2 rad) from a slowly tracking reference
    need more, and near-antipodal ones may stop unconverged (``converged`` is False; the last
    accepted pass is returned, which has reached the targets in the cases tested).

    Args:
        means: ``(T, 8)`` component means ``μ̂_t`` (robot states ``[x, y, z, qw, qx, qy, qz, g]``).
        covariances: ``(T, 7, 7)`` SPD covariances ``Σ̂_t`` in ``T_{μ̂_t}`` (m², S³-rad², m²).
        start: ``(8,)`` start state ``x_1``.
        start_velocity: ``(7,)`` ``v_1`` in ``T_{x_1}`` (default zero, as in the paper).
        dt: sampling period Δt in seconds (default 0.02, 50 Hz).
        options: the weights, the input matrix B and the iteration's limits (:class:`TrackingOptions`).

    Returns:
        :class:`LQTResult` of the last accepted pass (at convergence, the fixed point).

    Raises:
        InvalidInput: naming the offending argument (and index) for wrong shapes, non-finite values,
            non-unit quaternions, non-SPD covariances or invalid options.
        NumericalError: if a Riccati step meets a non-positive-definite control Hessian.
    """
    problem = _validated(means, covariances, start, start_velocity, dt, options)
    max_passes, tol = options.max_passes, options.tol
    n_steps = problem.means.shape[0]
    if n_steps == 1:
        return _trivial_result(problem)

    nominal = np.broadcast_to(problem.start, (n_steps, 8)).copy()
    best: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
    best_cost = lowest_cost = math.inf
    history: list[float] = []
    converged = False
    change = full_change = math.inf
    n_passes = 0
    for n_passes in range(1, max_passes + 1):
        gains = _backward(*_local_problem(problem, nominal), problem.control_weight)
        accepted = False
        # Pass 1 has no previous rollout to fall back on; later passes backtrack on J (see STEP_SIZES).
        for step in STEP_SIZES if best is not None else (1.0,):
            trial = gains if step == 1.0 else _damped(gains, best, step)
            poses, velocities, controls, change = _rollout(problem, nominal, trial)
            cost = _cost(problem, poses, velocities, controls)
            if step == 1.0:
                full_change = change
            if best is None or cost <= lowest_cost * (1.0 + COST_RTOL):
                accepted = True
                break
        if not accepted:
            # No step lowers J: keep the previous pass. If the full step barely moved the nominal,
            # the previous pass was at the fixed point (up to the linearization): converged.
            converged = full_change < tol
            change = full_change
            break
        best, best_cost = (poses, velocities, controls, trial), cost
        lowest_cost = min(lowest_cost, cost)
        history.append(cost)
        if step == 1.0 and change < tol:
            converged = True
            break
        nominal = poses
    assert best is not None
    poses, velocities, controls, gains = best
    feedback = np.ascontiguousarray(gains[:, :, :STATE_DIM])
    # Feed-forward about the returned reference: z = [0; v_t] must reproduce controls[t].
    feedforward = controls + np.einsum("tij,tj->ti", feedback[:, :, DIM:], velocities[:-1])
    return LQTResult(poses=poses, velocities=velocities, controls=controls, feedback_gains=feedback,
                     feedforward=feedforward, cost=float(best_cost), n_passes=n_passes,
                     converged=bool(converged), cost_history=np.array(history), nominal_change=change)


def track_batch(means: np.ndarray, covariances: np.ndarray, start: np.ndarray,
                start_velocity: np.ndarray | None = None, dt: float = DEFAULT_DT,
                options: TrackingOptions = TrackingOptions()) -> BatchLQTResult:
    """Batch least-squares LQT in the single tangent space ``T_{x_1}`` (math.md §12.3) — a test oracle.

    With ``z = [Log_{x_1}(x); v]`` stacked over time, ``z = S_x z_1 + S_u u`` where
    ``S_x = [I; A; …; A^{T−1}]`` and ``S_u`` is block lower-triangular with block ``(t, s) = A^{t−s−1} B``
    (``A^n = [[I, nΔt I], [0, I]]``). The minimizer of ``(z − ρ)ᵀ Q (z − ρ) + uᵀ (I ⊗ R) u`` with
    ``ρ_t = [Log_{x_1}(μ̂_t); 0]``, ``Q_t = blockdiag(Γ_{μ̂_t→x_1} Σ̂_t⁻¹ Γᵀ, Q_v)`` is

        u* = (S_uᵀ Q S_u + I ⊗ R)⁻¹ S_uᵀ Q (ρ − S_x z_1)      (Cholesky solve).

    It equals the first pass of :func:`track` whenever that pass's manifold rollout matches the linear
    model (e.g. all quaternions equal, orientation uncoupled). Memory and time are ``O(T²)`` and
    ``O(T³)``: use it for tests and short horizons only.

    Args: as :func:`track` (``options.max_passes`` and ``options.tol`` are not used: there is no iteration).

    Returns:
        :class:`BatchLQTResult`.
    """
    problem = _validated(means, covariances, start, start_velocity, dt, options)
    n_steps = problem.means.shape[0]
    h, b1 = problem.dt, problem.b1
    weights, targets = _tracking_terms(problem, np.broadcast_to(problem.start, (n_steps, 8)))
    steps = np.arange(n_steps, dtype=float)
    # Free response S_x z_1: the position error grows linearly with the start velocity.
    free = np.concatenate([steps[:, None] * h * problem.start_velocity,
                           np.tile(problem.start_velocity, (n_steps, 1))], axis=1)
    if n_steps == 1:
        cost = _quadratic_cost(free, targets, weights)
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
    states = free + np.einsum("tin,n->ti", s_u, controls)
    cost = _quadratic_cost(states, targets, weights) + problem.control_weight * float(controls @ controls)
    poses = manifold.exp(problem.start, states[:, :DIM])
    return BatchLQTResult(controls.reshape(n_steps - 1, DIM), states, poses, float(cost))


# --------------------------------------------------------------------------------------------------
# validation




def _precisions(covariances: np.ndarray) -> np.ndarray:
    """Σ⁻¹ of SPD covariances ``(T, 7, 7)`` via Cholesky; raises naming the first bad index.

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
    precisions = np.swapaxes(inverse_factor, -1, -2) @ inverse_factor  # L⁻ᵀ L⁻¹, exactly symmetric
    return precisions[np.cumsum(first) - 1]


def _validated(means: object, covariances: object, start: object, start_velocity: object, dt: object,
               options: TrackingOptions) -> _Problem:
    means = validation.robot_states(means, "means", ndim=2)
    n_steps = means.shape[0]
    if n_steps < 1:
        raise InvalidInput("means: expected at least one time step, got shape (0, 8)")
    covariances = validation.as_array(covariances, "covariances", (DIM, DIM), ndim=3)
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
    h = _positive(dt, "dt")
    return _Problem(means=means, precisions=_precisions(covariances), start=start, start_velocity=velocity,
                    dt=h, control_weight=options.control_weight,
                    terminal_velocity_weight=options.terminal_velocity_weight,
                    b1=0.0 if options.b_mode == "paper" else 0.5 * h * h)


def _trivial_result(problem: _Problem) -> LQTResult:
    """T = 1: nothing to control; the reference is the start."""
    poses = problem.start[None].copy()
    velocities = problem.start_velocity[None].copy()
    cost = _cost(problem, poses, velocities, np.zeros((0, DIM)))
    return LQTResult(poses=poses, velocities=velocities, controls=np.zeros((0, DIM)),
                     feedback_gains=np.zeros((0, DIM, STATE_DIM)), feedforward=np.zeros((0, DIM)),
                     cost=float(cost), n_passes=0, converged=True, cost_history=np.array([cost]),
                     nominal_change=0.0)


# --------------------------------------------------------------------------------------------------
# one pass: local LQ problem, backward Riccati recursion, closed-loop rollout on the manifold


def _damped(gains: np.ndarray, previous: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
            step: float) -> np.ndarray:
    """Gains whose law moves only ``step`` of the way from the previous rollout to the new LQ solution.

    The nominal of this pass is the previous rollout, with velocities ``v̄_t`` and controls ``ū_t``
    in ``T_{x̄_t}``; on it ``z̄_t = [0; v̄_t; 1]``. The law ``u = −K̄_t z̄ − (1 − α) Δ_t`` with
    ``Δ_t = −K̄_t [0; v̄_t; 1] − ū_t`` is the new law for ``α = 1`` and reproduces the previous rollout
    exactly for ``α = 0`` (iLQR's line search on the feed-forward). Returns ``(T−1, 7, 15)``.
    """
    _, velocities, controls, _ = previous
    shift = -np.einsum("tij,tj->ti", gains[:, :, DIM:STATE_DIM], velocities[:-1]) - gains[:, :, STATE_DIM] - controls
    damped = gains.copy()
    damped[:, :, STATE_DIM] += (1.0 - step) * shift
    return damped


def _tracking_terms(problem: _Problem, base: np.ndarray,
                    log_to_means: np.ndarray | None = None,
                    rotation_to_base: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """State weights ``Q_t`` ``(T, 14, 14)`` and targets ``ρ_t`` ``(T, 14)`` in ``T_{base_t}``.

    ``Q_t``'s position block is ``Γ_{μ̂_t→x̄_t} Σ̂_t⁻¹ Γᵀ``, its velocity block ``Q_{v,T}`` at the last step
    and zero before; ``ρ_t = [Log_{x̄_t}(μ̂_t); 0]``. ``log_to_means`` and ``rotation_to_base`` (the S³ block
    of ``Γ_{μ̂_t→x̄_t}``) may be passed when already computed.
    """
    n_steps = base.shape[0]
    if log_to_means is None:
        log_to_means = manifold.log(base, problem.means)
    if rotation_to_base is None:
        # Γ_{μ̂→x̄} = Γ_{x̄→μ̂}ᵀ = Rot(−Log_{x̄}(μ̂))ᵀ = Rot(+Log_{x̄}(μ̂)) on the S³ block.
        rotation_to_base = manifold.rotation_exp(log_to_means[:, _S3])
    gamma = np.broadcast_to(np.eye(DIM), (n_steps, DIM, DIM)).copy()
    gamma[:, _S3, _S3] = rotation_to_base
    weights = np.zeros((n_steps, STATE_DIM, STATE_DIM))
    weights[:, :DIM, :DIM] = gamma @ problem.precisions @ np.swapaxes(gamma, -1, -2)
    weights[-1, DIM:, DIM:] = problem.terminal_velocity_weight * np.eye(DIM)
    targets = np.zeros((n_steps, STATE_DIM))
    targets[:, :DIM] = log_to_means
    return weights, targets


def _local_problem(problem: _Problem, nominal: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The LQ problem of one pass in augmented form, batched over time.

    With ``z̄ = [z; 1]`` (15-vector) the affine dynamics and the tracking cost become homogeneous:

        z̄_{t+1} = Ā_t z̄_t + B̄_t u_t,  Ā_t = [[G_t A, −G_t c_t], [0, 1]],  B̄_t = [[G_t B], [0]],
        (z_t − ρ_t)ᵀ Q_t (z_t − ρ_t) = z̄_tᵀ Q̄_t z̄_t,  Q̄_t = [[Q_t, −Q_t ρ_t], [−ρ_tᵀ Q_t, ρ_tᵀ Q_t ρ_t]],

    so that math.md §12.1's two recursions (for ``P_t`` and ``p_t``) are one Riccati recursion on
    ``P̄_t = [[P_t, −p_t], [−p_tᵀ, ·]]``. ``G_t = I₂ ⊗ Γ_t`` and ``A, B`` are Kronecker products with I₇,
    so ``G_t A = [[Γ_t, Δt Γ_t], [0, Γ_t]]`` and ``G_t B = [b₁ Γ_t; Δt Γ_t]``.

    All logs and transports of the pass (consecutive nominal points, and nominal to means) come from
    one batched :func:`manifold.log` and one :func:`manifold.rotation_exp` call.

    Returns:
        per step ``t``: ``C_t = [Ā_t | B̄_t]`` ``(15, 22)``, ``T − 1`` of them, and ``Q̄_t`` ``(15, 15)``,
        ``T`` of them.
    """
    h, b1 = problem.dt, problem.b1
    n_steps = nominal.shape[0]
    n_controls = n_steps - 1
    logs = manifold.log(np.concatenate([nominal[:-1], nominal]), np.concatenate([nominal[1:], problem.means]))
    # Γ_{x̄_t→x̄_{t+1}} = Rot(−c_t) on S³; Γ_{μ̂_t→x̄_t} = Rot(+ρ_t) (see _tracking_terms).
    signs = np.concatenate([-np.ones(n_controls), np.ones(n_steps)])[:, None]
    rotations = manifold.rotation_exp(signs * logs[:, _S3])
    offset, step_rotation = logs[:n_controls], rotations[:n_controls]
    gamma = np.broadcast_to(np.eye(DIM), (n_controls, DIM, DIM)).copy()
    gamma[:, _S3, _S3] = step_rotation
    m = STATE_DIM
    stacked = np.zeros((n_controls, _AUG, _AUG + DIM))
    stacked[:, :DIM, :DIM] = gamma
    stacked[:, :DIM, DIM:m] = h * gamma
    stacked[:, DIM:m, DIM:m] = gamma
    stacked[:, :DIM, m] = -(gamma @ offset[:, :, None])[:, :, 0]
    stacked[:, m, m] = 1.0
    stacked[:, :DIM, _AUG:] = b1 * gamma
    stacked[:, DIM:m, _AUG:] = h * gamma
    weights, targets = _tracking_terms(problem, nominal, logs[n_controls:], rotations[n_controls:])
    weighted_targets = (weights @ targets[:, :, None])[:, :, 0]
    augmented = np.zeros((n_steps, _AUG, _AUG))
    augmented[:, :m, :m] = weights
    augmented[:, :m, m] = -weighted_targets
    augmented[:, m, :m] = -weighted_targets
    augmented[:, m, m] = np.sum(targets * weighted_targets, axis=1)
    # Lists of per-step 2-D arrays: indexing a list is cheaper than a 3-D array in the sequential loop.
    return list(stacked), list(augmented)


def _backward(stacked: list[np.ndarray], augmented: list[np.ndarray], control_weight: float) -> np.ndarray:
    """Backward Riccati recursion on the augmented state; returns ``K̄_t = [K_t, −k_t]`` ``(T−1, 7, 15)``.

    ``P̄_T = Q̄_T``; for ``t = T−1 … 1`` with ``S = [Ā_t B̄_t]ᵀ P̄_{t+1} [Ā_t B̄_t]``:
    ``H = R + B̄ᵀ P̄ B̄``, ``K̄_t = H⁻¹ B̄ᵀ P̄ Ā``, ``P̄_t = Q̄_t + Āᵀ P̄ Ā − (B̄ᵀ P̄ Ā)ᵀ K̄_t`` (symmetrized),
    which is math.md §12.1's ``K_t, k_t, P_t, p_t`` (``u = −K̄_t z̄``). The loop is inherently
    sequential; the matrices are so small that numpy's per-call overhead dominates, so each step is
    kept to two products for ``S``, one LAPACK Cholesky solve (``dposv``) and one product for ``P̄``.
    """
    n_controls = len(stacked)
    gains: list[np.ndarray] = [None] * n_controls  # type: ignore[list-item]
    control_hessian = control_weight * np.eye(DIM)
    value = augmented[-1]
    posv, dot = lapack.dposv, np.dot  # np.dot on 2-D arrays has less call overhead than `@`
    half = np.empty((_AUG, _AUG + DIM))
    block = np.empty((_AUG + DIM, _AUG + DIM))
    correction = np.empty((_AUG, _AUG))
    for t in range(n_controls - 1, -1, -1):
        step = stacked[t]
        dot(value, step, half)
        dot(step.T, half, block)
        cross = block[_AUG:, :_AUG]
        _, gain, info = posv(block[_AUG:, _AUG:] + control_hessian, cross)
        if info != 0:
            raise NumericalError(f"Riccati step {t}: control Hessian R + BᵀPB is not positive definite "
                                 f"(LAPACK dposv info {info})")
        gains[t] = gain
        dot(cross.T, gain, correction)
        value = augmented[t] + block[:_AUG, :_AUG]
        value -= correction
        value += value.T  # symmetrize: round-off would otherwise make P̄ drift from symmetric
        value *= 0.5
    return np.array(gains)


def _rodrigues_coefficients(theta2: float) -> tuple[float, float]:
    """``(sinc θ, 2 sin²(θ/2)/θ²)`` from ``θ²``, so that ``Rot(r) v = v + a r × v + b r × (r × v)``."""
    if theta2 < 1e-16:  # series; the first neglected terms are O(θ⁴) ≤ 1e-32 relative
        return 1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0
    theta = math.sqrt(theta2)
    half = math.sin(0.5 * theta)
    return math.sin(theta) / theta, 2.0 * half * half / theta2


def _quat_log(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """``Log_e(q)`` with the hemisphere ``w ≥ 0`` (as :func:`manifold.quat_log`), in floats."""
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        scale = 1.0 / w if w > 0.0 else 1.0
    else:
        scale = math.atan2(s, w) / s
    return scale * x, scale * y, scale * z


def _rollout(problem: _Problem, nominal: np.ndarray,
             gains: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Closed-loop rollout on the manifold with ``u_t = Γ_{x̄_t→x_t}(−K̄_t [z_t; 1])``.

    ``z_t = [Log_{x̄_t}(x_t); Γ_{x_t→x̄_t} v_t]``; then ``x_{t+1} = Exp_{x_t}(Δt v_t + b₁ u_t)``,
    ``v_{t+1} = Γ_{x_t→x_{t+1}}(v_t + Δt u_t)``. Only the S³ block is curved (transports are identities
    on position and gripper), and with ``e = Log_{q̄}(q)`` the transports are ``Γ_{x→x̄} = Rot(e)`` and
    ``Γ_{x̄→x} = Rot(−e)``; ``Γ_{x_t→x_{t+1}} = Rot(−Log_{q_t}(q_{t+1}))``. The loop works on Python
    floats, which for 3- and 4-vectors is several times faster than numpy calls; only the 7×15 gain
    product uses numpy.

    Returns:
        poses ``(T, 8)``, velocities ``(T, 7)``, controls ``(T−1, 7)`` and the nominal change
        ``max_t ‖Log_{x̄_t}(x_t)‖`` (with the unwrapped S³ Log, see the loop).
    """
    h, b1 = problem.dt, problem.b1
    n_steps = nominal.shape[0]
    negative_gains = list(-gains)
    nominal_list = nominal.tolist()
    px, py, pz, qw, qx, qy, qz, g = problem.start.tolist()
    v0, v1, v2, v3, v4, v5, v6 = problem.start_velocity.tolist()
    poses = [(px, py, pz, qw, qx, qy, qz, g)]
    velocities = [(v0, v1, v2, v3, v4, v5, v6)]
    controls = []
    local = np.empty(_AUG)
    local[STATE_DIM] = 1.0
    quarter_pi2 = 0.25 * math.pi * math.pi
    dot, sqrt, sin, cos, atan2 = np.dot, math.sqrt, math.sin, math.cos, math.atan2
    change2 = 0.0
    for t in range(n_steps - 1):
        nx, ny, nz, nw, na, nb, nc, ng = nominal_list[t]
        # e = Log_{x̄}(x); its S³ part is the sphere Log of q̄* ⊗ q *without* the hemisphere flip of
        # manifold.quat_log: both quaternion sequences are continuous from the same start, so e stays
        # continuous in t even if the rollout passes half a turn away from the nominal (equal to the
        # library's Log otherwise, i.e. whenever q̄*·q ≥ 0).
        rw = nw * qw + na * qx + nb * qy + nc * qz
        rx = nw * qx - na * qw - nb * qz + nc * qy
        ry = nw * qy + na * qz - nb * qw - nc * qx
        rz = nw * qz - na * qy + nb * qx - nc * qw
        sine = sqrt(rx * rx + ry * ry + rz * rz)
        if sine < 1e-12 and rw > 0.0:
            scale = 1.0 / rw
            e0, e1, e2 = scale * rx, scale * ry, scale * rz
            e2norm = e0 * e0 + e1 * e1 + e2 * e2
            a, b = 1.0 - e2norm / 6.0, 0.5 - e2norm / 24.0  # Rodrigues coefficients, series
        else:
            angle = atan2(sine, rw)
            scale = angle / sine
            e0, e1, e2 = scale * rx, scale * ry, scale * rz
            e2norm = angle * angle
            half = sin(0.5 * angle)
            a, b = sin(angle) / angle, 2.0 * half * half / e2norm  # Rot(e) = I + a[e]× + b[e]×²
        d0, d1, d2, d6 = px - nx, py - ny, pz - nz, g - ng
        change2 = max(change2, d0 * d0 + d1 * d1 + d2 * d2 + d6 * d6 + e2norm)
        # w = Rot(e) v (velocity transported to the nominal's tangent space)
        c0, c1, c2 = e1 * v5 - e2 * v4, e2 * v3 - e0 * v5, e0 * v4 - e1 * v3
        local[:STATE_DIM] = (d0, d1, d2, e0, e1, e2, d6, v0, v1, v2,
                             v3 + a * c0 + b * (e1 * c2 - e2 * c1),
                             v4 + a * c1 + b * (e2 * c0 - e0 * c2),
                             v5 + a * c2 + b * (e0 * c1 - e1 * c0), v6)
        u0, u1, u2, l3, l4, l5, u6 = dot(negative_gains[t], local).tolist()
        # u = Rot(−e) (−K̄ z̄) back in the tangent space of x_t
        c0, c1, c2 = e1 * l5 - e2 * l4, e2 * l3 - e0 * l5, e0 * l4 - e1 * l3
        u3 = l3 - a * c0 + b * (e1 * c2 - e2 * c1)
        u4 = l4 - a * c1 + b * (e2 * c0 - e0 * c2)
        u5 = l5 - a * c2 + b * (e0 * c1 - e1 * c0)
        controls.append((u0, u1, u2, u3, u4, u5, u6))
        # x_{t+1} = Exp_{x_t}(s), s = Δt v + b₁ u
        px += h * v0 + b1 * u0
        py += h * v1 + b1 * u1
        pz += h * v2 + b1 * u2
        g += h * v6 + b1 * u6
        s0, s1, s2 = h * v3 + b1 * u3, h * v4 + b1 * u4, h * v5 + b1 * u5
        theta2 = s0 * s0 + s1 * s1 + s2 * s2
        if theta2 < 1e-16:
            sinc, ew, b = 1.0 - theta2 / 6.0, 1.0 - 0.5 * theta2, 0.5 - theta2 / 24.0
        else:
            theta = sqrt(theta2)
            half = sin(0.5 * theta)
            sinc, ew, b = sin(theta) / theta, cos(theta), 2.0 * half * half / theta2
        ea, eb, ec = sinc * s0, sinc * s1, sinc * s2
        qw, qx, qy, qz = (qw * ew - qx * ea - qy * eb - qz * ec,
                          qw * ea + qx * ew + qy * ec - qz * eb,
                          qw * eb - qx * ec + qy * ew + qz * ea,
                          qw * ec + qx * eb - qy * ea + qz * ew)
        norm = sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw, qx, qy, qz = qw / norm, qx / norm, qy / norm, qz / norm
        # v_{t+1} = Rot(−Log_{q_t}(q_{t+1})) (v + Δt u); that Log is s itself while ‖s‖ ≤ π/2, so
        # Rot(−s) reuses the coefficients of Exp_e(s): sinc ‖s‖ and 2 sin²(‖s‖/2)/‖s‖².
        a = sinc
        if theta2 > quarter_pi2:  # > (π/2)²: a step of more than a half turn, never in practice
            s0, s1, s2 = _quat_log(ew, ea, eb, ec)
            a, b = _rodrigues_coefficients(s0 * s0 + s1 * s1 + s2 * s2)
        y0, y1, y2 = v3 + h * u3, v4 + h * u4, v5 + h * u5
        c0, c1, c2 = s1 * y2 - s2 * y1, s2 * y0 - s0 * y2, s0 * y1 - s1 * y0
        v3 = y0 - a * c0 + b * (s1 * c2 - s2 * c1)
        v4 = y1 - a * c1 + b * (s2 * c0 - s0 * c2)
        v5 = y2 - a * c2 + b * (s0 * c1 - s1 * c0)
        v0, v1, v2, v6 = v0 + h * u0, v1 + h * u1, v2 + h * u2, v6 + h * u6
        poses.append((px, py, pz, qw, qx, qy, qz, g))
        velocities.append((v0, v1, v2, v3, v4, v5, v6))
    # The last step's distance to the nominal, with the same unwrapped S³ Log as in the loop.
    nx, ny, nz, nw, na, nb, nc, ng = nominal_list[-1]
    rx = nw * qx - na * qw - nb * qz + nc * qy
    ry = nw * qy + na * qz - nb * qw - nc * qx
    rz = nw * qz - na * qy + nb * qx - nc * qw
    angle = atan2(sqrt(rx * rx + ry * ry + rz * rz), nw * qw + na * qx + nb * qy + nc * qz)
    change2 = max(change2, (px - nx) ** 2 + (py - ny) ** 2 + (pz - nz) ** 2 + (g - ng) ** 2 + angle * angle)
    return (np.array(poses), np.array(velocities), np.array(controls).reshape(n_steps - 1, DIM),
            math.sqrt(change2))


def _cost(problem: _Problem, poses: np.ndarray, velocities: np.ndarray, controls: np.ndarray) -> float:
    """J on the manifold: ``Σ Log_μ̂(x)ᵀ Σ̂⁻¹ Log_μ̂(x) + r Σ ‖u‖² + q_v ‖v_T‖²`` (no transport needed)."""
    errors = manifold.log(problem.means, poses)
    tracking = float(np.einsum("ti,tij,tj->", errors, problem.precisions, errors))
    effort = problem.control_weight * float(np.sum(controls * controls))
    final = problem.terminal_velocity_weight * float(velocities[-1] @ velocities[-1])
    return tracking + effort + final


def _quadratic_cost(states: np.ndarray, targets: np.ndarray, weights: np.ndarray) -> float:
    """``Σ_t (z_t − ρ_t)ᵀ Q_t (z_t − ρ_t)`` for states and targets ``(T, 14)``, weights ``(T, 14, 14)``."""
    residual = states - targets
    return float(np.einsum("ti,tij,tj->", residual, weights, residual))
