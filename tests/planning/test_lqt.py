"""Riemannian LQT (docs/theory.md §12, check 13 of §16) and its defaults, errors and invariances."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skillseq.errors import InvalidInput
from skillseq.geometry import frames, manifold, quaternion
from skillseq.planning import lqt
from skillseq.planning.lqt import problem as problem_module
from skillseq.planning.lqt import riccati, rollout
from tests.conftest import poses, random_spd

DT = 0.02


def block_covariance(rng: np.random.Generator, position_std: float = 0.01, orientation_std: float = 0.05,
                     gripper_std: float = 0.002, coupled: bool = True) -> np.ndarray:
    """A 7×7 covariance with the given standard deviations and random correlations.

    ``coupled=False`` keeps the S³ block uncorrelated with position and gripper, so that targets with
    the start's orientation never make the orientation move (an exactly Euclidean problem).
    """
    std = np.array([position_std] * 3 + [orientation_std] * 3 + [gripper_std])
    raw = random_spd(rng, 7)
    if not coupled:
        raw[3:6, [0, 1, 2, 6]] = 0.0
        raw[[0, 1, 2, 6], 3:6] = 0.0
    scale = np.sqrt(np.diag(raw))
    return raw / np.outer(scale, scale) * np.outer(std, std)


def hold(values: np.ndarray, n_steps: int) -> np.ndarray:
    """Repeat K items over T steps in equal consecutive runs (a component sequence)."""
    index = np.minimum(np.arange(n_steps) * len(values) // n_steps, len(values) - 1)
    return values[index]


def robot_state(position, quat=(1.0, 0.0, 0.0, 0.0), gripper=0.04) -> np.ndarray:
    return np.concatenate([position, quaternion.normalize(np.asarray(quat, float)), [gripper]])


def rotated(angle: float, axis) -> np.ndarray:
    """Unit quaternion of a rotation by ``angle`` radians (the S³ tangent is half of it)."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return manifold.quat_exp(0.5 * angle * axis)


def euclidean_problem(rng: np.random.Generator, n_steps: int, n_targets: int = 4):
    """All quaternions identity, orientation uncoupled: the manifold problem is exactly linear."""
    means = np.array([robot_state(rng.normal(scale=0.1, size=3), gripper=rng.uniform(0, 0.08))
                      for _ in range(n_targets)])
    covariances = np.array([block_covariance(rng, coupled=False) for _ in range(n_targets)])
    start = robot_state(rng.normal(scale=0.1, size=3), gripper=0.04)
    return hold(means, n_steps), hold(covariances, n_steps), start


def three_targets(rng: np.random.Generator, n_steps: int, angles=(1.0, 2.0, 1.5)):
    """Three targets rotated by the given angles (radians) from the start, 10 cm scatter."""
    start = robot_state([0.4, 0.0, 0.3], quaternion.normalize(rng.normal(size=4)))
    means = np.array([robot_state(start[:3] + rng.normal(scale=0.1, size=3),
                                  quaternion.multiply(start[3:7], rotated(angle, rng.normal(size=3))), 0.02 * k)
                      for k, angle in enumerate(angles)])
    covariances = np.array([block_covariance(rng) for _ in angles])
    return hold(means, n_steps), hold(covariances, n_steps), start


def path_sequence(rng: np.random.Generator, n_components: int, n_steps: int):
    """A decoded-s*-like sequence: components along a smooth 0.3 m path turning 1.5 rad, last held longer."""
    start = robot_state([0.45, 0.0, 0.35], [0.0, 1.0, 0.0, 0.0])
    direction = rng.normal(size=3)
    direction *= 0.3 / np.linalg.norm(direction)
    axis = rng.normal(size=3)
    s = (np.arange(n_components) + 1) / n_components
    progress = 10 * s**3 - 15 * s**4 + 6 * s**5
    means = np.array([robot_state(start[:3] + p * direction + 0.002 * rng.normal(size=3),
                                  quaternion.multiply(start[3:7], rotated(1.5 * p, axis)), 0.04 * (1 - p))
                      for p in progress])
    covariances = np.array([block_covariance(rng) for _ in range(n_components)])
    durations = np.ones(n_components)
    durations[-1] = 2.0
    ends = np.round(np.cumsum(durations) / durations.sum() * n_steps).astype(int)
    sequence = np.minimum(np.searchsorted(ends, np.arange(n_steps), side="right"), n_components - 1)
    return means[sequence], covariances[sequence], start


# ------------------------------------------------------------------------------------------------
# check 13 (a): Riccati == batch in the Euclidean case; the recursion itself in a curved tangent space


def _euclidean_lqt(means, covariances, start, velocity, dt, r, q_v, b1):
    """The LQT of the paper written out for a Euclidean problem (identity orientations), by dense least
    squares over all controls: z = [x; v] ∈ R¹⁴, z_{t+1} = A z_t + B u_t with A = [[I, Δt I], [0, I]],
    B = [b1 I; Δt I]; J = Σ_{t=1..T} (x_t − μ_t)ᵀ Σ_t⁻¹ (x_t − μ_t) + r Σ_{t<T} ‖u_t‖² + q_v ‖v_T‖², where
    x − μ is the 7-vector of position, zero S³ and gripper differences. Returns controls, z and J."""
    n_steps = len(means)
    eye = np.eye(7)
    a = np.block([[eye, dt * eye], [np.zeros((7, 7)), eye]])
    b = np.vstack([b1 * eye, dt * eye])
    z1 = np.concatenate([np.zeros(7), velocity])
    targets = np.concatenate([np.r_[m[:3] - start[:3], 0, 0, 0, m[7] - start[7]] for m in means]).reshape(n_steps, 7)
    # z_t = A^{t−1} z_1 + Σ_{s<t} A^{t−1−s} B u_s: stack the maps from u (7(T−1)) to every z_t
    powers = [np.eye(14)]
    for _ in range(n_steps):
        powers.append(a @ powers[-1])
    free = np.array([powers[t] @ z1 for t in range(n_steps)])
    lifted = np.zeros((n_steps, 14, 7 * (n_steps - 1)))
    for t in range(n_steps):
        for s_ in range(t):
            lifted[t, :, 7 * s_:7 * s_ + 7] = powers[t - 1 - s_] @ b
    precisions = np.linalg.inv(covariances)
    weights = np.zeros((n_steps, 14, 14))
    weights[:, :7, :7] = precisions
    weights[-1, 7:, 7:] = q_v * eye
    goal = np.concatenate([targets, np.zeros((n_steps, 7))], axis=1)
    hessian = np.einsum("tim,tij,tjn->mn", lifted, weights, lifted) + r * np.eye(7 * (n_steps - 1))
    gradient = np.einsum("tim,tij,tj->m", lifted, weights, goal - free)
    u = np.linalg.solve(hessian, gradient)
    z = free + lifted @ u
    residual = z - goal
    cost = np.einsum("ti,tij,tj->", residual, weights, residual) + r * u @ u
    return u.reshape(n_steps - 1, 7), z, cost


@pytest.mark.parametrize("b_mode", ["paper", "exact"])
def test_euclidean_riccati_one_pass_equals_the_least_squares_lqt(rng, b_mode):
    means, covariances, start = euclidean_problem(rng, 30)
    velocity = np.concatenate([rng.normal(scale=0.1, size=3), np.zeros(3), [0.01]])
    options = lqt.TrackingOptions(control_weight=0.5, terminal_velocity_weight=10.0, b_mode=b_mode)
    riccati = lqt.track(means, covariances, start, velocity, options=dataclasses.replace(options, max_passes=1))
    b1 = 0.0 if b_mode == "paper" else 0.5 * DT**2
    controls, z, cost = _euclidean_lqt(means, covariances, start, velocity, DT, 0.5, 10.0, b1)
    np.testing.assert_allclose(riccati.controls, controls, rtol=0, atol=1e-8)
    np.testing.assert_allclose(riccati.states[:, :3], start[:3] + z[:, :3], rtol=0, atol=1e-10)
    np.testing.assert_allclose(riccati.states[:, 7], start[7] + z[:, 6], rtol=0, atol=1e-10)
    np.testing.assert_allclose(riccati.velocities, z[:, 7:], rtol=0, atol=1e-10)
    assert riccati.cost == pytest.approx(cost, rel=1e-10)
    np.testing.assert_array_equal(riccati.states[:, 3:7], np.tile([1.0, 0, 0, 0], (30, 1)))
    # The problem is linear, so iterating cannot change the solution.
    iterated = lqt.track(means, covariances, start, velocity, options=options)
    assert iterated.converged
    np.testing.assert_allclose(iterated.controls, controls, rtol=0, atol=1e-8)


def _linear_model(problem, nominal):
    """Ã_t, B̃_t, d_t of docs/theory.md §12.1 about ``nominal``, built directly from G_t and c_t."""
    h, b1 = problem.dt, problem.b1
    eye = np.eye(7)
    a = np.block([[eye, h * eye], [np.zeros((7, 7)), eye]])
    b = np.vstack([b1 * eye, h * eye])
    models = []
    for t in range(len(nominal) - 1):
        g = np.kron(np.eye(2), manifold.transport(nominal[t], nominal[t + 1]))
        c = np.concatenate([manifold.log(nominal[t], nominal[t + 1]), np.zeros(7)])
        models.append((g @ a, g @ b, -g @ c))
    return models


def _tracking_weights(problem, covariances, nominal):
    """Q_t and ρ_t of one pass (docs/theory.md §12) from the formulas: the Gaussian (μ̂_t, Σ̂_t) seen from
    T_{x̄_t}, target ρ_t = [Log_{x̄_t}(μ̂_t); 0], weight blockdiag(Γ_{μ̂_t→x̄_t} Σ̂_t⁻¹ Γᵀ, Q_v at t = T)."""
    n_steps = len(nominal)
    weights = np.zeros((n_steps, 14, 14))
    targets = np.zeros((n_steps, 14))
    for t in range(n_steps):
        gamma = manifold.transport(problem.means[t], nominal[t])
        weights[t, :7, :7] = gamma @ np.linalg.inv(covariances[t]) @ gamma.T
        targets[t, :7] = manifold.log(nominal[t], problem.means[t])
    weights[-1, 7:, 7:] = problem.terminal_velocity_weight * np.eye(7)
    return weights, targets


def _dense_lq(problem, covariances, nominal, z1):
    """Open-loop optimum of the time-varying LQ problem of one pass, by least squares over all controls."""
    models = _linear_model(problem, nominal)
    weights, targets = _tracking_weights(problem, covariances, nominal)
    n_controls = len(models)

    def simulate(u):
        z, states = z1, [z1]
        for (at, bt, dt), ut in zip(models, u.reshape(n_controls, 7)):
            z = at @ z + bt @ ut + dt
            states.append(z)
        return np.array(states)

    offset = simulate(np.zeros(7 * n_controls))
    columns = [simulate(np.eye(7 * n_controls)[j]) - offset for j in range(7 * n_controls)]
    s_u = np.stack(columns, axis=-1)  # (T, 14, 7(T−1))
    hessian = np.einsum("tim,tij,tjn->mn", s_u, weights, s_u) + problem.control_weight * np.eye(7 * n_controls)
    gradient = np.einsum("tim,tij,tj->m", s_u, weights, targets - offset)
    u = np.linalg.solve(hessian, gradient)
    return u.reshape(n_controls, 7), simulate(u)


@pytest.mark.parametrize("b_mode", ["paper", "exact"])
def test_riccati_recursion_matches_dense_solution_with_transports(rng, b_mode):
    """The backward recursion solves the transported LQ problem exactly (curved nominal, coupled Σ)."""
    n_steps = 12
    means, covariances, start = three_targets(rng, n_steps)
    problem = problem_module.tracking_problem(means, covariances, start, None, DT, lqt.TrackingOptions(0.3, 5.0, b_mode))
    # A curved nominal that does not satisfy the dynamics (non-zero gaps c_t), as in any pass.
    nominal = manifold.exp(start, np.linspace(0, 1, n_steps)[:, None] * manifold.log(start, means[-1]))
    nominal[1:, :3] += 0.01 * rng.normal(size=(n_steps - 1, 3))
    z1 = np.concatenate([manifold.log(nominal[0], start), np.zeros(7)])
    expected_u, expected_z = _dense_lq(problem, covariances, nominal, z1)
    gains = riccati.backward(*riccati.local_problem(problem, nominal), problem.control_weight)
    z, controls = z1, []
    for (at, bt, dt), gain in zip(_linear_model(problem, nominal), gains):
        u = -gain @ np.append(z, 1.0)
        controls.append(u)
        z = at @ z + bt @ u + dt
    np.testing.assert_allclose(np.array(controls), expected_u, rtol=0, atol=1e-8 * np.abs(expected_u).max())
    np.testing.assert_allclose(z, expected_z[-1], rtol=0, atol=1e-10)


def test_first_pass_in_start_tangent_space_matches_the_dense_lq(rng):
    """Pass 1 is plain LQT in T_{x_1}: its recursion predicts the least-squares optimum (curved problem)."""
    means, covariances, start = three_targets(rng, 25)
    problem = problem_module.tracking_problem(means, covariances, start, None, DT, lqt.TrackingOptions(1.0, 0.0, "paper"))
    nominal = np.tile(start, (25, 1))
    gains = riccati.backward(*riccati.local_problem(problem, nominal), 1.0)
    expected_u, expected_z = _dense_lq(problem, covariances, nominal, np.zeros(14))
    a = np.block([[np.eye(7), DT * np.eye(7)], [np.zeros((7, 7)), np.eye(7)]])
    b = np.vstack([np.zeros((7, 7)), DT * np.eye(7)])
    z = np.zeros(14)
    for t, gain in enumerate(gains):
        u = -gain @ np.append(z, 1.0)
        np.testing.assert_allclose(u, expected_u[t], rtol=0, atol=1e-8 * np.abs(expected_u).max())
        z = a @ z + b @ u
    np.testing.assert_allclose(z, expected_z[-1], atol=1e-10)


# ------------------------------------------------------------------------------------------------
# check 13 (b), (c)


def test_single_static_target_is_reached_and_quaternions_stay_unit():
    start = robot_state([0.4, 0.0, 0.3], rotated(0.3, [0, 1, 0]), 0.08)
    target = robot_state([0.5, -0.05, 0.2], quaternion.multiply(start[3:7], rotated(1.5, [1, 1, 0])), 0.0)
    n_steps = 400
    covariance = block_covariance(np.random.default_rng(3))
    result = lqt.track(np.tile(target, (n_steps, 1)), np.tile(covariance, (n_steps, 1, 1)), start)
    assert result.converged
    error = manifold.log(target, result.states[-1])
    assert np.linalg.norm(error[:3]) < 1e-4
    assert np.linalg.norm(error[3:6]) < 1e-4
    assert abs(error[6]) < 1e-4
    np.testing.assert_allclose(np.linalg.norm(result.states[:, 3:7], axis=1), 1.0, rtol=0, atol=1e-12)


@pytest.mark.parametrize("control_weight", [1e-3, lqt.DEFAULT_CONTROL_WEIGHT])
def test_iteration_converges_on_three_targets_with_large_rotations(rng, control_weight):
    means, covariances, start = three_targets(rng, 150, angles=(1.2, 2.0, 0.8))
    assert max(manifold.orientation_angle(start, m) for m in means) > 1.9
    result = lqt.track(means, covariances, start, options=lqt.TrackingOptions(control_weight=control_weight, tol=1e-6))   # check 13c's criterion
    assert result.converged
    assert result.nominal_change < 1e-6
    assert result.n_passes > 2  # the rotation really is curved: the T_{x_1} pass is not enough
    history = result.cost_history
    assert np.all(np.diff(history) <= 0)
    # Beyond the first passes J changes only at the linearization-mismatch level; with stiff tracking
    # (small r) it is non-increasing up to round-off.
    if control_weight < 1e-2:
        assert np.all(np.diff(history) <= 1e-12 * history[0])
    assert result.cost == pytest.approx(history[-1], rel=0)
    assert history[-1] < history[0]
    # The reported cost is J of the returned reference.
    recomputed = problem_module.cost(problem_module.tracking_problem(means, covariances, start, None, DT, lqt.TrackingOptions(control_weight, 0.0, "paper")),
                           result.states, result.velocities, result.controls)
    assert result.cost == pytest.approx(recomputed, rel=1e-12)


@pytest.mark.parametrize("angle", [2.5, 3.1, 3.13])
def test_target_almost_half_a_turn_away_is_reached_without_spinning(angle):
    """Regression: with the hemisphere-flipping Log in the rollout, overshooting half a turn away from
    the first nominal flipped the feedback error and the iteration settled on a spinning reference
    0.43 rad off the target (docs/theory.md §2's flip is for orientations, not for a rollout's coordinates)."""
    start = robot_state([0.4, 0.0, 0.3], rotated(0.2, [0, 0, 1]))
    target = robot_state([0.45, 0.05, 0.25], quaternion.multiply(start[3:7], rotated(angle, [1, 0.3, 0])))
    covariance = np.diag([1e-4] * 3 + [2.5e-5] * 3 + [1e-6])
    result = lqt.track(np.tile(target, (150, 1)), np.tile(covariance, (150, 1, 1)), start)
    assert result.converged
    assert manifold.orientation_angle(target, result.states[-1]) < 1e-6
    assert np.abs(result.velocities[:, 3:6]).max() < 12.0  # S³-rad/s; the spinning solution exceeds 14
    remaining = manifold.orientation_angle(target, result.states)
    assert remaining[30:].max() < 0.1  # arrives within 0.6 s and stays (a small overshoot only)


def test_cost_never_increases_over_the_accepted_passes():
    """J after each accepted pass is at most the lowest J before it, up to J's rounding (bounded by 1e-12
    relative: evaluations in other orders and in extended precision differ by < 1e-14). With a slack
    of 1e-5, 15 of these 40 problems accept a pass that raises J."""
    for seed in range(40):
        rng = np.random.default_rng(seed)
        if seed % 2:
            means, covariances, start = path_sequence(rng, 12, 200)
        else:
            means, covariances, start = three_targets(rng, 150, angles=(1.2, 2.0, 0.8))
        history = lqt.track(means, covariances, start).cost_history
        assert np.all(history[1:] <= np.minimum.accumulate(history)[:-1] * (1 + 1e-12)), (seed, history)


def test_damped_step_interpolates_between_previous_rollout_and_new_solution(rng):
    means, covariances, start = three_targets(rng, 60)
    problem = problem_module.tracking_problem(means, covariances, start, None, DT, lqt.TrackingOptions(1.0, 0.0, "paper"))
    first_nominal = np.tile(start, (60, 1))
    previous = rollout.rollout(problem, first_nominal, riccati.backward(*riccati.local_problem(problem, first_nominal), 1.0))
    nominal = previous[0]
    gains = riccati.backward(*riccati.local_problem(problem, nominal), 1.0)
    frozen = rollout.rollout(problem, nominal, riccati.damped(gains, previous[1], previous[2], 0.0))
    np.testing.assert_allclose(frozen[0], nominal, rtol=0, atol=1e-12)
    assert frozen[3] < 1e-12
    full = rollout.rollout(problem, nominal, riccati.damped(gains, previous[1], previous[2], 1.0))
    np.testing.assert_array_equal(full[0], rollout.rollout(problem, nominal, gains)[0])
    half = rollout.rollout(problem, nominal, riccati.damped(gains, previous[1], previous[2], 0.5))
    assert 0.3 * full[3] < half[3] < 0.7 * full[3]


def test_pass_limit_is_respected_and_reported():
    rng = np.random.default_rng(7)
    means, covariances, start = three_targets(rng, 60)
    result = lqt.track(means, covariances, start, options=lqt.TrackingOptions(max_passes=1))
    assert result.n_passes == 1
    assert not result.converged
    assert result.cost_history.shape == (1,)


# ------------------------------------------------------------------------------------------------
# the manifold rollout, outputs and options


@pytest.mark.parametrize("b_mode", ["paper", "exact"])
def test_outputs_satisfy_the_manifold_dynamics(rng, b_mode):
    means, covariances, start = three_targets(rng, 80)
    velocity = np.concatenate([rng.normal(scale=0.05, size=3), rng.normal(scale=0.3, size=3), [0.0]])
    result = lqt.track(means, covariances, start, start_velocity=velocity, options=lqt.TrackingOptions(b_mode=b_mode))
    x, v, u = result.states, result.velocities, result.controls
    b1 = 0.0 if b_mode == "paper" else 0.5 * DT**2
    assert x.shape == (80, 8) and v.shape == (80, 7) and u.shape == (79, 7)
    assert result.feedback_gains.shape == (79, 7, 14) and result.feedforward.shape == (79, 7)
    np.testing.assert_array_equal(x[0], start)
    np.testing.assert_array_equal(v[0], velocity)
    np.testing.assert_allclose(x[1:], manifold.exp(x[:-1], DT * v[:-1] + b1 * u), rtol=0, atol=1e-13)
    transported = np.einsum("tij,tj->ti", manifold.transport(x[:-1], x[1:]), v[:-1] + DT * u)
    np.testing.assert_allclose(v[1:], transported, rtol=0, atol=1e-12)
    # The affine law about the reference reproduces the reference controls.
    on_reference = np.concatenate([np.zeros((79, 7)), v[:-1]], axis=1)
    np.testing.assert_allclose(-np.einsum("tij,tj->ti", result.feedback_gains, on_reference) + result.feedforward,
                               u, rtol=0, atol=1e-9)


@pytest.mark.parametrize("b_mode", ["paper", "exact"])
def test_rollout_applies_the_feedback_law_with_transports(rng, b_mode):
    """The float-level rollout equals docs/theory.md §12.1's law written with the manifold functions."""
    means, covariances, start = three_targets(rng, 40)
    velocity = np.concatenate([rng.normal(scale=0.05, size=3), rng.normal(scale=0.5, size=3), [0.01]])
    problem = problem_module.tracking_problem(means, covariances, start, velocity, DT, lqt.TrackingOptions(0.1, 0.0, b_mode))
    # A nominal far from the rollout, so that every transport in the law matters.
    nominal = manifold.exp(start, np.linspace(0, 1, 40)[:, None] * manifold.log(start, means[-1]))
    gains = riccati.backward(*riccati.local_problem(problem, nominal), problem.control_weight)
    x, v, u, change = rollout.rollout(problem, nominal, gains)
    z = np.concatenate([manifold.log(nominal, x), np.einsum("tij,tj->ti", manifold.transport(x, nominal), v)], axis=1)
    local_u = -np.einsum("tij,tj->ti", gains, np.concatenate([z[:-1], np.ones((39, 1))], axis=1))
    expected = np.einsum("tij,tj->ti", manifold.transport(nominal[:-1], x[:-1]), local_u)
    np.testing.assert_allclose(u, expected, rtol=0, atol=1e-9 * np.abs(u).max())
    assert change == pytest.approx(np.max(manifold.distance(nominal, x)), rel=1e-12)
    assert change > 0.1


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), b_mode=st.sampled_from(["paper", "exact"]),
       spin=st.sampled_from([0.0, 0.5, 90.0]))
def test_fast_rollout_agrees_with_the_numpy_reference(seed, b_mode, spin):
    """The float-unrolled rollout and the one written with the manifold functions give the same states,
    velocities, controls and nominal change, also for a nominal far from the rollout and for steps of more
    than half a turn on S³ (``spin``: S³-rad/s of the start velocity; 90 · 0.02 s = 1.8 > π/2)."""
    rng = np.random.default_rng(seed)
    means, covariances, start = three_targets(rng, 30, angles=tuple(rng.uniform(0.2, 3.0, 3)))
    velocity = np.concatenate([rng.normal(scale=0.05, size=3), spin * quaternion.normalize(rng.normal(size=4))[1:],
                               [0.01]])
    problem = problem_module.tracking_problem(means, covariances, start, velocity, DT,
                                              lqt.TrackingOptions(control_weight=rng.uniform(0.01, 2.0),
                                                                  b_mode=b_mode))
    nominal = manifold.exp(start, np.linspace(0, 1, 30)[:, None] * manifold.log(start, means[-1]))
    gains = riccati.backward(*riccati.local_problem(problem, nominal), problem.control_weight)
    gains = gains * rng.uniform(0.9, 1.1, size=gains.shape)     # a law that is not the optimal one
    fast = rollout.rollout(problem, nominal, gains)
    reference = rollout.rollout_reference(problem, nominal, gains)
    scale = max(1.0, np.abs(reference[1]).max())
    np.testing.assert_allclose(fast[0], reference[0], rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(fast[1], reference[1], rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(fast[2], reference[2], rtol=0, atol=1e-9 * max(1.0, np.abs(reference[2]).max()))
    assert fast[3] == pytest.approx(reference[3], rel=1e-9)


def test_exact_b_mode_differs_slightly_from_the_paper_mode(rng):
    means, covariances, start = path_sequence(rng, 12, 175)
    paper = lqt.track(means, covariances, start)
    exact = lqt.track(means, covariances, start, options=lqt.TrackingOptions(b_mode="exact"))
    assert paper.converged and exact.converged
    difference = np.abs(exact.states[:, :3] - paper.states[:, :3]).max()
    assert 0 < difference < 5e-3  # ½Δt² u is a 0.2 mm term per step at 1 m/s²


def test_default_reference_is_smooth_and_reaches_the_last_component(rng):
    means, covariances, start = path_sequence(rng, 12, 175)
    result = lqt.track(means, covariances, start)
    assert result.converged
    acceleration = np.linalg.norm(result.controls[:, :3], axis=1)
    angular_acceleration = np.linalg.norm(result.controls[:, 3:6], axis=1)
    jerk = np.linalg.norm(np.diff(result.controls[:, :3], axis=0), axis=1) / DT
    assert acceleration.max() < 5.0          # m/s²
    assert angular_acceleration.max() < 5.0  # S³-rad/s²
    assert jerk.max() < 200.0                # m/s³
    error = manifold.log(means[-1], result.states[-1])
    assert np.linalg.norm(error[:3]) < 0.005   # half the 1 cm std of the last component
    assert np.linalg.norm(error[3:6]) < 0.025  # half its 0.05 S³-rad std
    # A small r = 1e-3 (docs/theory.md §12.4) snaps to each component: much larger accelerations.
    stiff = lqt.track(means, covariances, start, options=lqt.TrackingOptions(control_weight=1e-3))
    assert np.linalg.norm(stiff.controls[:, :3], axis=1).max() > 3 * acceleration.max()


def test_terminal_velocity_weight_brings_the_reference_to_rest(rng):
    means, covariances, start = path_sequence(rng, 12, 110)
    free = lqt.track(means, covariances, start)
    resting = lqt.track(means, covariances, start, options=lqt.TrackingOptions(terminal_velocity_weight=1e4))
    assert resting.converged
    assert np.linalg.norm(resting.velocities[-1]) < 1e-3
    assert np.linalg.norm(resting.velocities[-1]) < 0.1 * np.linalg.norm(free.velocities[-1])


def test_quaternion_signs_of_the_inputs_do_not_matter(rng):
    means, covariances, start = three_targets(rng, 50)
    flipped_means, flipped_start = means.copy(), start.copy()
    flipped_means[::2, 3:7] *= -1
    flipped_start[3:7] *= -1
    a = lqt.track(means, covariances, start)
    b = lqt.track(flipped_means, covariances, flipped_start)
    np.testing.assert_allclose(b.controls, a.controls, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.abs(np.sum(a.states[:, 3:7] * b.states[:, 3:7], axis=1)), 1.0, atol=1e-12)


def test_one_and_two_step_horizons(rng):
    covariance = block_covariance(rng)
    start = robot_state([0.1, 0.2, 0.3])
    target = robot_state([0.2, 0.2, 0.3])
    one = lqt.track(target[None], covariance[None], start)
    assert one.states.shape == (1, 8) and one.controls.shape == (0, 7) and one.feedback_gains.shape == (0, 7, 14)
    np.testing.assert_array_equal(one.states[0], start)
    two = lqt.track(np.tile(target, (2, 1)), np.tile(covariance, (2, 1, 1)), start)
    assert two.controls.shape == (1, 7)
    # With B = [0; Δt I] the second pose only depends on the start velocity (zero here).
    np.testing.assert_allclose(two.states[1], start, atol=1e-15)


# ------------------------------------------------------------------------------------------------
# check 13 (d): a frame action on the whole problem moves the solution with it


def _act(frame, means, covariances, start, velocity):
    jacobian = frames.tangent_jacobian(frame)
    return (frames.to_world(frame, means), jacobian @ covariances @ jacobian.T,
            frames.to_world(frame, start), jacobian @ velocity)


def _assert_equivariant(frame, means, covariances, start, velocity, options=lqt.TrackingOptions()):
    base = lqt.track(means, covariances, start, start_velocity=velocity, options=options)
    moved = lqt.track(*_act(frame, means, covariances, start, velocity), options=options)
    jacobian = frames.tangent_jacobian(frame)
    assert moved.n_passes == base.n_passes
    assert moved.cost == pytest.approx(base.cost, rel=1e-9)
    expected = frames.to_world(frame, base.states)
    np.testing.assert_allclose(moved.states[:, :3], expected[:, :3], rtol=0, atol=1e-8)
    same_orientation = np.abs(np.sum(moved.states[:, 3:7] * expected[:, 3:7], axis=1))
    np.testing.assert_allclose(same_orientation, 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(moved.velocities, base.velocities @ jacobian.T, rtol=0, atol=1e-8)
    np.testing.assert_allclose(moved.controls, base.controls @ jacobian.T, rtol=0, atol=1e-7)
    lifted = np.kron(np.eye(2), jacobian)
    np.testing.assert_allclose(moved.feedback_gains, jacobian @ base.feedback_gains @ lifted.T,
                               rtol=1e-7, atol=1e-7 * np.abs(base.feedback_gains).max())


def test_frame_action_rotates_the_solution(rng):
    means, covariances, start = three_targets(rng, 120)
    velocity = np.concatenate([[0.05, -0.02, 0.0], [0.1, 0.0, -0.2], [0.0]])
    frame = np.concatenate([[0.3, -1.0, 0.7], quaternion.normalize(rng.normal(size=4))])
    _assert_equivariant(frame, means, covariances, start, velocity)


_SMALL = three_targets(np.random.default_rng(11), 24, angles=(0.5, 1.5, 1.0))


@settings(max_examples=15, deadline=None)
@given(frame=poses(), weight=st.sampled_from([0.01, 1.0]), b_mode=st.sampled_from(["paper", "exact"]))
def test_property_frame_equivariance_and_unit_quaternions(frame, weight, b_mode):
    means, covariances, start = _SMALL
    _assert_equivariant(frame, means, covariances, start, np.zeros(7),
                        lqt.TrackingOptions(control_weight=weight, b_mode=b_mode))
    moved = lqt.track(*_act(frame, means, covariances, start, np.zeros(7))[:3],
                      options=lqt.TrackingOptions(control_weight=weight))
    np.testing.assert_allclose(np.linalg.norm(moved.states[:, 3:7], axis=1), 1.0, rtol=0, atol=1e-12)


# ------------------------------------------------------------------------------------------------
# errors


def _valid(n_steps: int = 5):
    rng = np.random.default_rng(0)
    means, covariances, start = three_targets(rng, n_steps)
    return dict(means=means, covariances=covariances, start=start)


def _with(**changes):
    arguments = _valid()
    arguments.update(changes)
    return arguments


def _broken_covariance(index: int, kind: str) -> np.ndarray:
    covariances = _valid()["covariances"].copy()
    if kind == "indefinite":
        covariances[index] = np.diag([1e-4, 1e-4, 1e-4, 1e-3, 1e-3, -1e-3, 1e-4])
    elif kind == "singular":
        covariances[index] = np.diag([1e-4, 1e-4, 0.0, 1e-3, 1e-3, 1e-3, 1e-4])
    else:
        covariances[index, 0, 1] += 1e-5
    return covariances


@pytest.mark.parametrize("arguments, message", [
    (_with(means=np.zeros((5, 7))), r"means: expected .*\(8,\)"),
    (_with(means=np.zeros((0, 8)), covariances=np.zeros((0, 7, 7))), r"means: expected at least one"),
    (_with(covariances=np.zeros((4, 7, 7))), r"covariances: expected 5 matrices"),
    (_with(covariances=np.zeros((5, 6, 6))), r"covariances: expected .*\(7, 7\)"),
    (_with(covariances=_broken_covariance(3, "indefinite")), r"covariances\[3\] is not symmetric positive definite"),
    (_with(covariances=_broken_covariance(2, "singular")), r"covariances\[2\] is not symmetric positive definite"),
    (_with(covariances=_broken_covariance(4, "asymmetric")), r"covariances\[4\] is not symmetric"),
    (_with(start=np.zeros(8)), r"start: quaternion .* norm 0"),
    (_with(start=np.ones(7)), r"start: expected 1 axes|start: expected trailing shape"),
    (_with(start_velocity=np.zeros(6)), r"start_velocity: expected"),
    (_with(start_velocity=np.full(7, np.nan)), r"start_velocity: non-finite"),
    (_with(dt=0.0), r"dt: expected a finite number > 0"),
    (_with(dt=float("inf")), r"dt: expected a finite number > 0"),
])
def test_bad_inputs_raise_clear_errors(arguments, message):
    with pytest.raises(InvalidInput, match=message):
        lqt.track(**arguments)


@pytest.mark.parametrize("options, message", [
    (dict(control_weight=-1.0), r"control_weight: expected a finite number > 0"),
    (dict(terminal_velocity_weight=-1.0), r"terminal_velocity_weight: expected a finite number ≥ 0"),
    (dict(b_mode="euler"), r"b_mode: expected one of"),
    (dict(max_passes=0), r"max_passes: expected a positive integer"),
    (dict(max_passes=2.5), r"max_passes: expected a positive integer"),
    (dict(tol=0.0), r"tol: expected a finite number > 0"),
])
def test_bad_options_raise_clear_errors(options, message):
    with pytest.raises(InvalidInput, match=message):
        lqt.TrackingOptions(**options)
    with pytest.raises(InvalidInput, match="options: expected a skillseq.planning.lqt.TrackingOptions"):
        lqt.track(**_valid(), options=options)


def test_bad_means_are_named_with_their_index():
    arguments = _valid()
    arguments["means"] = arguments["means"].copy()
    arguments["means"][2, 3:7] = [2.0, 0.0, 0.0, 0.0]
    with pytest.raises(InvalidInput, match=r"means: quaternion at index \(2,\)"):
        lqt.track(**arguments)
    arguments["means"][2, 3:7] = [1.0, 0.0, 0.0, 0.0]
    arguments["means"][1, 0] = np.inf
    with pytest.raises(InvalidInput, match=r"means: non-finite value inf at index \(1, 0\)"):
        lqt.track_batch(**arguments)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), b_mode=st.sampled_from(["paper", "exact"]), n_steps=st.integers(2, 60))
def test_compiled_riccati_recursion_agrees_with_the_numpy_reference(seed, b_mode, n_steps):
    """The compiled backward pass (sparse [Ā | B̄], Cholesky of H) gives the numpy reference's gains, for a
    curved nominal that does not satisfy the dynamics and coupled covariances."""
    rng = np.random.default_rng(seed)
    means, covariances, start = three_targets(rng, n_steps, angles=tuple(rng.uniform(0.2, 3.0, 3)))
    problem = problem_module.tracking_problem(
        means, covariances, start, rng.normal(scale=0.05, size=7), DT,
        lqt.TrackingOptions(rng.uniform(0.01, 2.0), rng.choice([0.0, 1e4]), b_mode))
    nominal = manifold.exp(start, np.linspace(0, 1, n_steps)[:, None] * manifold.log(start, means[-1]))
    nominal[1:, :3] += 0.01 * rng.normal(size=(n_steps - 1, 3))
    stacked, augmented = riccati.local_problem(problem, nominal)
    compiled = riccati.backward(stacked, augmented, problem.control_weight)
    reference = riccati.backward_reference(stacked, augmented, problem.control_weight)
    np.testing.assert_allclose(compiled, reference, rtol=1e-9, atol=1e-9 * np.abs(reference).max())


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), b_mode=st.sampled_from(["paper", "exact"]), n_steps=st.integers(1, 40))
def test_compiled_local_problem_agrees_with_the_numpy_reference(seed, b_mode, n_steps):
    rng = np.random.default_rng(seed)
    means, covariances, start = three_targets(rng, n_steps, angles=tuple(rng.uniform(0.2, 3.0, 3)))
    problem = problem_module.tracking_problem(means, covariances, start, None, DT,
                                              lqt.TrackingOptions(1.0, rng.choice([0.0, 1e4]), b_mode))
    nominal = manifold.exp(start, np.linspace(0, 1, n_steps)[:, None] * manifold.log(start, means[-1]))
    nominal[1:, :3] += 0.01 * rng.normal(size=(n_steps - 1, 3))
    for compiled, reference in zip(riccati.local_problem(problem, nominal),
                                   riccati.local_problem_reference(problem, nominal)):
        assert compiled.shape == reference.shape
        np.testing.assert_allclose(compiled, reference, rtol=1e-9, atol=1e-9 * max(np.abs(reference).max(initial=0.0), 1.0))


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n_steps=st.integers(1, 40))
def test_compiled_cost_agrees_with_the_numpy_reference(seed, n_steps):
    rng = np.random.default_rng(seed)
    means, covariances, start = three_targets(rng, n_steps)
    problem = problem_module.tracking_problem(means, covariances, start, None, DT,
                                              lqt.TrackingOptions(rng.uniform(0.1, 2.0), rng.choice([0.0, 1e4])))
    states = manifold.exp(means, 0.2 * rng.normal(size=(n_steps, 7)))
    velocities, controls = rng.normal(size=(n_steps, 7)), rng.normal(size=(n_steps - 1, 7))
    assert problem_module.cost(problem, states, velocities, controls) == pytest.approx(
        problem_module.cost_reference(problem, states, velocities, controls), rel=1e-12)
