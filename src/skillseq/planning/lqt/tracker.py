"""The LQT solver: Riccati passes iterated along a nominal trajectory, each rolled out on the manifold.

    result = track(means, covariances, start, dt=0.02, options=TrackingOptions())
    result.states        # (T, 8) the reference robot states x_1 … x_T
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from skillseq import validation
from skillseq.errors import InvalidInput
from skillseq.planning.lqt import riccati
from skillseq.planning.lqt.options import COST_RTOL, DEFAULT_DT, DIM, STATE_DIM, STEP_SIZES, TrackingOptions
from skillseq.planning.lqt.problem import Problem, cost, tracking_problem
from skillseq.planning.lqt.rollout import rollout


@dataclass(frozen=True)
class LQTResult:
    """Solution of :func:`track`.

    Attributes:
        states: ``(T, 8)`` reference robot states ``x_1 … x_T`` (unit quaternions); ``states[0]`` is the start.
        velocities: ``(T, 7)`` ``v_t`` in the tangent space of ``states[t]``.
        controls: ``(T−1, 7)`` accelerations ``u_t`` in the tangent space of ``states[t]``.
        feedback_gains: ``(T−1, 7, 14)`` ``K_t`` of the affine feedback law
            ``u = Γ_{x̂_t→x}(−K_t z + k_t)``, ``z = [Log_{x̂_t}(x); Γ_{x→x̂_t} v]`` about the reference
            ``x̂_t = states[t]`` (Riccati gains of the last accepted pass).
        feedforward: ``(T−1, 7)`` ``k_t`` of that law, chosen so that the reference itself is reproduced
            exactly: ``controls[t] = −K_t [0; velocities[t]] + k_t``. It differs from the Riccati
            feed-forward only by ``K_t`` times the last nominal change (≤ ``tol`` when converged).
        cost: J of the returned reference (:func:`skillseq.planning.lqt.problem.cost`).
        n_passes: number of Riccati passes run (a last, rejected pass included).
        converged: the nominal trajectory moved less than ``tol`` in the last pass run.
        cost_history: ``(n_accepted,)`` J after each accepted pass; never above
            ``(1 + COST_RTOL)`` times its running minimum.
        nominal_change: ``max_t ‖Log_{x̄_t}(x_t)‖`` of the last pass run (metres and S³-rad mixed).
        first_nominal: the nominal of pass 1 of the returned run: ``"start"`` (``x̄_t = x_1``), ``"means"``
            (``x̄_t = μ̂_t``) or ``"warm"`` (the given ``warm_start``).
    """

    states: np.ndarray
    velocities: np.ndarray
    controls: np.ndarray
    feedback_gains: np.ndarray
    feedforward: np.ndarray
    cost: float
    n_passes: int
    converged: bool
    cost_history: np.ndarray
    nominal_change: float
    first_nominal: str = "start"


def track(means: np.ndarray, covariances: np.ndarray, start: np.ndarray,
          start_velocity: np.ndarray | None = None, dt: float = DEFAULT_DT,
          options: TrackingOptions = TrackingOptions(), warm_start: np.ndarray | None = None,
          velocity_means: np.ndarray | None = None, pose_only_steps: int = 0) -> LQTResult:
    """Riemannian LQT by Riccati recursions iterated along a nominal trajectory (docs/theory.md).

    Pass ``i`` linearizes the manifold dynamics about the nominal ``x̄`` (pass 1: ``x̄_t = x_1``, the
    ordinary LQT in ``T_{x_1}``; or ``x̄_t = μ̂_t``, the tracked means; or both, keeping the lower J of the
    two runs: ``options.first_nominal``; :mod:`.riccati`), solves the backward Riccati recursion for the law
    ``u = −K_t z + k_t``, and applies it on the manifold in closed loop (:mod:`.rollout`); the rollout becomes
    the next nominal. A pass is accepted only if it does not raise J (beyond rounding, :data:`COST_RTOL`);
    when the full step would, its feed-forward is backtracked (:data:`STEP_SIZES`) before giving up.
    Iteration stops when a full step moves the nominal less than ``tol`` (``max_t ‖Log_{x̄_t}(x_t)‖``),
    when no step lowers J (the previous pass is kept), or after ``max_passes`` passes.

    Each pass costs ``O(T · 15³)``. Typical skills converge in 3–4 passes; targets far (≳ 2 rad) from a
    slowly tracking reference need more, and near-antipodal ones may stop unconverged (``converged`` is
    False; the last accepted pass is returned).

    Args:
        means: ``(T, 8)`` component means ``μ̂_t`` (robot states ``[x, y, z, qw, qx, qy, qz, g]``).
        covariances: ``(T, 7, 7)`` SPD covariances ``Σ̂_t`` in ``T_{μ̂_t}`` (m², S³-rad², m²).
        start: ``(8,)`` start state ``x_1``.
        start_velocity: ``(7,)`` ``v_1`` in ``T_{x_1}`` (default zero, as in the paper).
        dt: sampling period Δt in seconds (default 0.02, 50 Hz).
        options: the weights, the input matrix B and the iteration's limits (:class:`TrackingOptions`).
        warm_start: ``(T, 8)`` the nominal of pass 1 instead of ``x̄_t = x_1``, e.g. the rest of the
            reference being replaced when replanning (a nominal near the solution saves passes).
        velocity_means: ``(T, 7)`` velocity targets ``v̂_t`` in ``T_{μ̂_t}`` (m/s, S³-rad/s; a model with velocity
            features, docs/theory.md §12.5); then ``covariances`` are the joint ``(T, 14, 14)`` of
            ``[Log_{μ̂_t}(x); v − v̂_t]``. Default None: the paper's position-only tracking.
        pose_only_steps: with velocity targets, the first this many steps track the pose marginal only
            (precision ``blockdiag(Σ̂_pp⁻¹, 0)``), e.g. while the robot has not reached its first component.
    Returns:
        :class:`LQTResult` of the last accepted pass (at convergence, the fixed point).
    Raises:
        InvalidInput: naming the offending argument (and index) for wrong shapes, non-finite values,
            non-unit quaternions, non-SPD covariances or options that are not :class:`TrackingOptions`.
        NumericalError: if a Riccati step meets a non-positive-definite control Hessian.
    """
    problem = tracking_problem(means, covariances, start, start_velocity, dt, options, velocity_means, pose_only_steps)
    if problem.n_steps == 1:
        return _trivial_result(problem)
    if warm_start is not None:
        nominal = validation.robot_states(warm_start, "warm_start", ndim=2)
        if nominal.shape[0] != problem.n_steps:
            raise InvalidInput(f"warm_start: expected {problem.n_steps} robot states (one per row of means), "
                               f"got shape {nominal.shape}")
        return _iterate(problem, nominal, options, "warm")
    first = options.first_nominal
    if first == "auto":
        first = "start" if problem.velocity_means is None else "best"
    runs = []
    if first in ("start", "best"):
        runs.append(_iterate(problem, np.broadcast_to(problem.start, (problem.n_steps, 8)).copy(), options, "start"))
    if first in ("means", "best"):
        runs.append(_iterate(problem, _continuous(problem.means, problem.start), options, "means"))
    # The lowest J wins; ties keep the start's run (the paper's pass 1 in T_{x_1}).
    return min(runs, key=lambda run: run.cost)


def _continuous(means: np.ndarray, start: np.ndarray) -> np.ndarray:
    """``means (T, 8)`` with each quaternion's sign chosen nearest the previous one's (the first nearest
    ``start``'s): the rollout compares with its nominal by the sphere's Log without the hemisphere choice
    (:mod:`.rollout`), so a nominal must not jump between q and −q."""
    nominal = means.copy()
    previous = start[3:7]
    for t in range(len(nominal)):
        if nominal[t, 3:7] @ previous < 0:
            nominal[t, 3:7] *= -1.0
        previous = nominal[t, 3:7]
    return nominal


def _iterate(problem: Problem, nominal: np.ndarray, options: TrackingOptions, first_nominal: str) -> LQTResult:
    """The Riccati passes of :func:`track` from the nominal ``(T, 8)`` of pass 1."""
    best: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
    best_cost = lowest_cost = math.inf
    history: list[float] = []
    converged = False
    change = full_change = math.inf
    n_passes = 0
    for n_passes in range(1, options.max_passes + 1):
        gains = riccati.backward(*riccati.local_problem(problem, nominal), problem.control_weight)
        accepted = False
        # Pass 1 has no previous rollout to fall back on; later passes backtrack on J (see STEP_SIZES).
        for step in STEP_SIZES if best is not None else (1.0,):
            trial = gains if step == 1.0 else riccati.damped(gains, best[1], best[2], step)
            states, velocities, controls, change = rollout(problem, nominal, trial)
            trial_cost = cost(problem, states, velocities, controls)
            if step == 1.0:
                full_change = change
            if best is None or trial_cost <= lowest_cost * (1.0 + COST_RTOL):
                accepted = True
                break
        if not accepted:
            # No step lowers J: keep the previous pass. If the full step barely moved the nominal,
            # the previous pass was at the fixed point (up to the linearization): converged.
            converged = full_change < options.tol
            change = full_change
            break
        best, best_cost = (states, velocities, controls, trial), trial_cost
        lowest_cost = min(lowest_cost, trial_cost)
        history.append(trial_cost)
        if step == 1.0 and change < options.tol:
            converged = True
            break
        nominal = states
    assert best is not None
    states, velocities, controls, gains = best
    feedback = np.ascontiguousarray(gains[:, :, :STATE_DIM])
    # Feed-forward about the returned reference: z = [0; v_t] must reproduce controls[t].
    feedforward = controls + np.einsum("tij,tj->ti", feedback[:, :, DIM:], velocities[:-1])
    return LQTResult(states=states, velocities=velocities, controls=controls, feedback_gains=feedback,
                     feedforward=feedforward, cost=float(best_cost), n_passes=n_passes,
                     converged=bool(converged), cost_history=np.array(history), nominal_change=change,
                     first_nominal=first_nominal)


def _trivial_result(problem: Problem) -> LQTResult:
    """T = 1: nothing to control; the reference is the start."""
    states = problem.start[None].copy()
    velocities = problem.start_velocity[None].copy()
    start_cost = cost(problem, states, velocities, np.zeros((0, DIM)))
    return LQTResult(states=states, velocities=velocities, controls=np.zeros((0, DIM)),
                     feedback_gains=np.zeros((0, DIM, STATE_DIM)), feedforward=np.zeros((0, DIM)),
                     cost=float(start_cost), n_passes=0, converged=True, cost_history=np.array([start_cost]),
                     nominal_change=0.0)
