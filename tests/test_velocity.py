"""Velocity features (the tangent bundle, docs/theory.md §6.7 and §12.5): velocities of a trajectory, their
frame transport, the product on the bundle, the LQT with velocity targets, learning, files and reproduction.

Every oracle is written here from the formulas: scipy rotations for S³, a dense least-squares LQT, the
Euclidean information-form product, finite differences of J."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import skillseq as ss
from skillseq import archive
from skillseq.datasets import baxter_valve
from skillseq.errors import InvalidInput, InvalidModelFile
from skillseq.geometry import frames
from skillseq.geometry.velocity import tangent_velocities, velocities_to_local, velocities_to_world
from skillseq.models.learning import LearningOptions
from skillseq.planning import lqt
from skillseq.stats.bundle_product import bundle_product
from tests.conftest import dtw_pairs, random_spd

DT = 0.05


def wxyz(rotation: Rotation) -> np.ndarray:
    xyzw = rotation.as_quat()
    return np.concatenate([xyzw[..., 3:], xyzw[..., :3]], axis=-1)


def twist_trajectory(n: int, start_rotation: Rotation, body_rate: np.ndarray, c0, c1, c2, g0=0.04, g1=0.01):
    """Positions c0 + c1 τ + c2 τ², a constant body angular velocity (S³-rad/s) and a linear gripper."""
    tau = DT * np.arange(n)
    positions = np.asarray(c0) + np.outer(tau, c1) + np.outer(tau**2, c2)
    # R(Exp_e(w)) is the rotation by the vector 2w: the body rotation after τ is 2 τ w
    rotations = start_rotation * Rotation.from_rotvec(2.0 * np.outer(tau, body_rate))
    return np.column_stack([positions, wxyz(rotations), g0 + g1 * tau])


def test_velocities_of_a_known_trajectory():
    """Central differences are exact for positions quadratic in time and for a constant body twist."""
    c0, c1, c2 = np.array([0.1, -0.2, 0.3]), np.array([0.2, 0.05, -0.1]), np.array([0.3, -0.4, 0.1])
    body_rate = np.array([0.3, -0.5, 0.8])
    states = twist_trajectory(40, Rotation.from_euler("xyz", [0.4, -1.0, 2.0]), body_rate, c0, c1, c2)
    velocities = tangent_velocities(states, DT)
    tau = DT * np.arange(40)
    expected = c1 + 2 * np.outer(tau, c2)
    np.testing.assert_allclose(velocities[1:-1, :3], expected[1:-1], atol=1e-12)
    np.testing.assert_allclose(velocities[0, :3], c1 + c2 * DT, atol=1e-12)              # forward difference
    np.testing.assert_allclose(velocities[-1, :3], expected[-1] - c2 * DT, atol=1e-12)   # backward difference
    np.testing.assert_allclose(velocities[:, 3:6], np.tile(body_rate, (40, 1)), atol=1e-9)
    np.testing.assert_allclose(velocities[:, 6], 0.01, atol=1e-12)
    # the sign of a quaternion does not matter
    flipped = states.copy()
    flipped[::3, 3:7] *= -1
    np.testing.assert_allclose(tangent_velocities(flipped, DT), velocities, atol=1e-12)
    assert np.all(tangent_velocities(states[:1], DT) == 0)
    with pytest.raises(InvalidInput, match="dt"):
        tangent_velocities(states, 0.0)


def test_velocities_in_a_frame_by_hand():
    """A frame turned a quarter turn about z and moved: linear velocities rotate by Rᵀ (no translation),
    body angular velocities and the gripper rate are unchanged."""
    frame = np.array([1.0, 2.0, -0.5, np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
    c1 = np.array([0.2, 0.05, -0.1])
    body_rate = np.array([0.3, -0.5, 0.8])
    states = twist_trajectory(20, Rotation.from_euler("z", 0.3), body_rate, [0.0, 0.0, 0.0], c1, [0.0, 0.0, 0.0])
    local = frames.to_local(frame, states)
    velocities = tangent_velocities(local, DT)
    # R = [[0, −1, 0], [1, 0, 0], [0, 0, 1]]; Rᵀ (vx, vy, vz) = (vy, −vx, vz)
    np.testing.assert_allclose(velocities[:, :3], np.tile([0.05, -0.2, -0.1], (20, 1)), atol=1e-12)
    np.testing.assert_allclose(velocities[:, 3:6], np.tile(body_rate, (20, 1)), atol=1e-9)
    np.testing.assert_allclose(velocities[:, 6], 0.01, atol=1e-12)
    world = tangent_velocities(states, DT)
    np.testing.assert_allclose(velocities_to_local(frame, world), velocities, atol=1e-9)
    np.testing.assert_allclose(velocities_to_world(frame, velocities), world, atol=1e-9)
    # what Skill.learn uses: per frame of the local trajectories
    both = ss.skill.local_velocities(np.stack([local, states], axis=1), DT)
    np.testing.assert_allclose(both[:, 0], velocities, atol=1e-12)
    np.testing.assert_allclose(both[:, 1], world, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31))
def test_frame_transport_of_velocities_is_the_rotation_of_the_frame(seed):
    rng = np.random.default_rng(seed)
    rotation = Rotation.random(random_state=seed)
    frame = np.concatenate([rng.normal(size=3), wxyz(rotation)])
    states = twist_trajectory(8, Rotation.random(random_state=seed + 1), rng.normal(scale=0.5, size=3),
                              rng.normal(size=3), rng.normal(size=3), rng.normal(size=3))
    world = tangent_velocities(states, DT)
    local = tangent_velocities(frames.to_local(frame, states), DT)
    np.testing.assert_allclose(local[:, :3], world[:, :3] @ rotation.as_matrix(), atol=1e-9)   # Rᵀ v
    np.testing.assert_allclose(local[:, 3:], world[:, 3:], atol=1e-9)


# ---------------------------------------------------------------- the product on the bundle
def joint_spd(rng, scales=(0.01,) * 3 + (0.05,) * 3 + (0.002,) + (0.05,) * 3 + (0.2,) * 3 + (0.01,)):
    raw = random_spd(rng, 14)
    d = np.sqrt(np.diag(raw))
    return raw / np.outer(d, d) * np.outer(scales, scales)


def bundle_objective(x, v, means, velocity_means, precisions):
    """J(x, v) = Σ r_iᵀ Λ_i r_i with the S³ residual from scipy (half the rotation vector of q_i* q)."""
    total = 0.0
    for mean, w, precision in zip(means, velocity_means, precisions):
        relative = Rotation.from_quat(np.roll(mean[3:7], -1)).inv() * Rotation.from_quat(np.roll(x[3:7], -1))
        residual = np.concatenate([x[:3] - mean[:3], 0.5 * relative.as_rotvec(), [x[7] - mean[7]], v - w])
        total += residual @ precision @ residual
    return total


def perturbed(x, v, delta):
    rotation = Rotation.from_quat(np.roll(x[3:7], -1)) * Rotation.from_rotvec(2.0 * delta[3:6])
    return np.concatenate([x[:3] + delta[:3], wxyz(rotation), [x[7] + delta[6]]]), v + delta[7:]


def test_bundle_product_is_the_information_form_in_euclidean_space():
    rng = np.random.default_rng(3)
    n = 3
    means = np.array([np.concatenate([rng.normal(scale=0.1, size=3), [1, 0, 0, 0], [0.03]]) for _ in range(n)])
    velocity_means = rng.normal(scale=0.1, size=(n, 7))
    covariances = np.array([joint_spd(rng) for _ in range(n)])
    # orientation uncoupled from the rest, all at identity: the problem is Euclidean
    for c in covariances:
        for rows in (slice(3, 6),):
            others = np.r_[0:3, 6:14]
            c[rows, others] = 0.0
            c[others, rows] = 0.0
    velocity_means[:, 3:6] = 0.0
    precisions = np.linalg.inv(covariances)
    total = precisions.sum(axis=0)
    stacked = np.concatenate([means[:, [0, 1, 2, 4, 5, 6, 7]], velocity_means], axis=1)
    expected = np.linalg.solve(total, sum(p @ s for p, s in zip(precisions, stacked)))
    mean, velocity, covariance, report = bundle_product(means[None], velocity_means[None], precisions[None],
                                                        np.ones((1, n), bool), means[:1])
    np.testing.assert_allclose(mean[0, :3], expected[:3], atol=1e-12)
    np.testing.assert_allclose(mean[0, 7], expected[6], atol=1e-12)
    np.testing.assert_allclose(mean[0, 3:7], [1, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(velocity[0], expected[7:], atol=1e-12)
    np.testing.assert_allclose(covariance[0], np.linalg.inv(total), rtol=1e-9, atol=1e-15)
    assert report.gradient_norm[0] < 1e-8
    # a single factor is returned as it is
    one = bundle_product(means[None, :1], velocity_means[None, :1], precisions[None, :1], np.ones((1, 1), bool),
                         means[:1])
    np.testing.assert_allclose(one[0][0], means[0], atol=1e-15)
    np.testing.assert_allclose(one[1][0], velocity_means[0], atol=1e-15)
    np.testing.assert_allclose(one[2][0], covariances[0], rtol=1e-9)


@pytest.mark.parametrize("spread", [0.1, 0.6, 1.0])
def test_bundle_product_reaches_a_stationary_minimum_of_J(spread):
    """With rotated factors: the gradient of J (central differences of the formula above) vanishes at the
    result, and no nearby point is lower."""
    rng = np.random.default_rng(int(spread * 10))
    base = Rotation.random(random_state=1)
    means = np.array([np.concatenate([rng.normal(scale=0.1, size=3),
                                      wxyz(base * Rotation.from_rotvec(spread * rng.normal(size=3) / np.sqrt(3))),
                                      [0.03]]) for _ in range(3)])
    velocity_means = rng.normal(scale=0.1, size=(3, 7))
    precisions = np.linalg.inv([joint_spd(rng) for _ in range(3)])
    from skillseq.stats.product import gaussian_product
    start, _ = gaussian_product(means, np.linalg.inv(precisions)[:, :7, :7])
    mean, velocity, _, report = bundle_product(means[None], velocity_means[None], precisions[None],
                                               np.ones((1, 3), bool), start[None])
    x, v = mean[0], velocity[0]
    value = bundle_objective(x, v, means, velocity_means, precisions)
    np.testing.assert_allclose(report.objective[0], value, rtol=1e-9)
    step = 1e-6
    gradient = np.array([(bundle_objective(*perturbed(x, v, step * e), means, velocity_means, precisions)
                          - bundle_objective(*perturbed(x, v, -step * e), means, velocity_means, precisions)) / (2 * step)
                         for e in np.eye(14)])
    scale = np.abs(np.linalg.eigvalsh(precisions.sum(axis=0))).max()
    assert np.linalg.norm(gradient) < 1e-6 * scale
    for _ in range(20):
        delta = rng.normal(scale=1e-3, size=14)
        assert bundle_objective(*perturbed(x, v, delta), means, velocity_means, precisions) >= value - 1e-9 * value


# ---------------------------------------------------------------- the LQT with velocity targets
def dense_lqt(targets, weights, start, dt, r):
    """argmin Σ_t (z_t − ρ_t)ᵀ Q_t (z_t − ρ_t) + r Σ ‖u_t‖² for z = [e; v] ∈ R¹⁴, z_{t+1} = A z_t + B u_t,
    A = [[I, Δt I], [0, I]], B = [0; Δt I] (the paper's B), by dense least squares."""
    n, d = len(targets), 7
    a = np.block([[np.eye(d), dt * np.eye(d)], [np.zeros((d, d)), np.eye(d)]])
    b = np.vstack([np.zeros((d, d)), dt * np.eye(d)])
    rows = []
    for t in range(n):               # z_t = A^t z_1 + Σ_{s<t} A^{t−1−s} B u_s
        block = np.zeros((2 * d, (n - 1) * d))
        for s in range(t):
            block[:, s * d:(s + 1) * d] = np.linalg.matrix_power(a, t - 1 - s) @ b
        rows.append(block)
    su = np.vstack(rows)
    sx = np.vstack([np.linalg.matrix_power(a, t) for t in range(n)])
    q = np.zeros((2 * d * n, 2 * d * n))
    for t in range(n):
        q[2 * d * t:2 * d * (t + 1), 2 * d * t:2 * d * (t + 1)] = weights[t]
    lhs = su.T @ q @ su + r * np.eye((n - 1) * d)
    u = np.linalg.solve(lhs, su.T @ q @ (targets.reshape(-1) - sx @ start))
    return (sx @ start + su @ u).reshape(n, 2 * d), u.reshape(n - 1, d)


def euclidean_velocity_problem(rng, n_steps, n_targets=4):
    means = np.array([np.concatenate([rng.normal(scale=0.1, size=3), [1, 0, 0, 0], [rng.uniform(0, 0.08)]])
                      for _ in range(n_targets)])
    velocity_means = rng.normal(scale=0.2, size=(n_targets, 7))
    velocity_means[:, 3:6] = 0.0
    covariances = []
    for _ in range(n_targets):
        c = joint_spd(rng)
        for rows in (slice(3, 6), slice(10, 13)):     # orientation and its rate uncoupled: nothing turns
            others = np.setdiff1d(np.arange(14), np.arange(14)[rows])
            c[rows, others] = 0.0
            c[others, rows] = 0.0
        covariances.append(c)
    index = np.minimum(np.arange(n_steps) * n_targets // n_steps, n_targets - 1)
    start = np.concatenate([rng.normal(scale=0.1, size=3), [1, 0, 0, 0], [0.04]])
    return means[index], velocity_means[index], np.array(covariances)[index], start


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lqt_with_velocity_targets_equals_the_dense_least_squares_solution(seed):
    rng = np.random.default_rng(seed)
    means, velocity_means, covariances, start = euclidean_velocity_problem(rng, 30)
    start_velocity = rng.normal(scale=0.05, size=7)
    start_velocity[3:6] = 0.0
    r = 0.5
    result = lqt.track(means, covariances, start, start_velocity, dt=DT, velocity_means=velocity_means,
                       options=lqt.TrackingOptions(control_weight=r))
    targets = np.concatenate([means[:, [0, 1, 2, 4, 5, 6, 7]] - start[[0, 1, 2, 4, 5, 6, 7]], velocity_means], axis=1)
    targets[:, 3:6] = 0.0
    states, controls = dense_lqt(targets, np.linalg.inv(covariances), np.concatenate([np.zeros(7), start_velocity]),
                                 DT, r)
    np.testing.assert_allclose(result.states[:, :3], start[:3] + states[:, :3], atol=1e-9)
    np.testing.assert_allclose(result.states[:, 7], start[7] + states[:, 6], atol=1e-9)
    np.testing.assert_allclose(result.velocities, states[:, 7:], atol=1e-8)
    np.testing.assert_allclose(result.controls, controls, atol=1e-7)
    np.testing.assert_allclose(result.states[:, 3:7], np.tile([1, 0, 0, 0], (30, 1)), atol=1e-12)
    # J as written in the problem: the joint Mahalanobis residual plus the effort
    residual = np.concatenate([result.states[:, [0, 1, 2]] - means[:, :3], np.zeros((30, 3)),
                               (result.states[:, 7] - means[:, 7])[:, None], result.velocities - velocity_means], axis=1)
    expected_cost = np.einsum("ti,tij,tj->", residual, np.linalg.inv(covariances), residual) + r * np.sum(controls**2)
    np.testing.assert_allclose(result.cost, expected_cost, rtol=1e-9)


def test_velocity_targets_keep_moving_where_position_only_tracking_stops():
    """Two components held 30 steps (1.5 s) each, 30 cm apart along x and spread along it (std 8.7 cm, a
    uniform 30 cm), demonstrated at 0.2 m/s: position-only tracking settles on the first mean (stop-and-go);
    with the velocity targets the reference keeps moving."""
    n = 60
    means = np.tile(np.array([0.0, 0, 0, 1, 0, 0, 0, 0.04]), (n, 1))
    means[n // 2:, 0] = 0.3
    covariance = np.diag([0.3**2 / 12] + [1e-4] * 2 + [1e-2] * 3 + [1e-4] + [1e-4] * 7)
    velocity_means = np.tile([0.2, 0, 0, 0, 0, 0, 0], (n, 1))
    moving = lqt.track(means, np.tile(covariance, (n, 1, 1)), means[0], dt=DT, velocity_means=velocity_means)
    stopping = lqt.track(means, np.tile(covariance[:7, :7], (n, 1, 1)), means[0], dt=DT)
    assert np.median(moving.velocities[:, 0]) > 0.15
    assert abs(stopping.velocities[10, 0]) < 0.05 and np.median(np.abs(stopping.velocities[:, 0])) < 0.05


@pytest.mark.parametrize("seed", [0, 1])
def test_pose_only_steps_track_the_pose_marginal_without_velocity_pull(seed):
    """The first k steps weigh the pose by the inverse of the covariance's pose block Σ_pp⁻¹ (the marginal,
    not the joint precision's pose block) and the velocity by zero; the rest by the joint precision."""
    rng = np.random.default_rng(seed)
    means, velocity_means, covariances, start = euclidean_velocity_problem(rng, 30)
    k, r = 8, 0.5
    result = lqt.track(means, covariances, start, dt=DT, velocity_means=velocity_means, pose_only_steps=k,
                       options=lqt.TrackingOptions(control_weight=r))
    weights = np.linalg.inv(covariances)
    weights[:k] = 0.0
    weights[:k, :7, :7] = np.linalg.inv(covariances[:k, :7, :7])
    targets = np.concatenate([means[:, [0, 1, 2, 4, 5, 6, 7]] - start[[0, 1, 2, 4, 5, 6, 7]], velocity_means], axis=1)
    targets[:, 3:6] = 0.0
    states, controls = dense_lqt(targets, weights, np.zeros(14), DT, r)
    np.testing.assert_allclose(result.states[:, :3], start[:3] + states[:, :3], atol=1e-9)
    np.testing.assert_allclose(result.velocities, states[:, 7:], atol=1e-8)
    np.testing.assert_allclose(result.controls, controls, atol=1e-7)
    with pytest.raises(InvalidInput, match="pose_only_steps"):
        lqt.track(means, covariances[:, :7, :7], start, pose_only_steps=k)
    with pytest.raises(InvalidInput, match="pose_only_steps"):
        lqt.track(means, covariances, start, velocity_means=velocity_means, pose_only_steps=31)


def test_a_start_outside_the_first_component_drops_its_velocity_targets_for_its_first_run():
    """``tracking_targets_from``: the squared Mahalanobis distance of the start to the first pose Gaussian,
    with the S³ residual from scipy, against χ²₇'s 0.99 quantile; beyond it the first run (5 steps here)
    is pose-only, within it everything is tracked; position-only targets never change."""
    from scipy.stats import chi2

    from skillseq.planning.plan import TrackedGaussians

    rng = np.random.default_rng(3)
    means, velocity_means, covariances, _ = euclidean_velocity_problem(rng, 20)
    means = means.copy()
    means[:, 3:7] = wxyz(Rotation.from_rotvec([0.3, -0.2, 0.1]))
    joint = np.concatenate([np.repeat(covariances[:1], 5, axis=0), covariances[5:]])
    tracked = TrackedGaussians(means, joint[:, :7, :7], velocity_means, joint)
    for distance in (0.5, 2.0, 4.2, 4.4, 8.0):     # d² = 18.5 at 4.30
        direction = rng.normal(size=7)
        tangent = distance * direction / np.sqrt(direction @ np.linalg.solve(joint[0, :7, :7], direction))
        start = means[0].copy()
        start[:3] += tangent[:3]
        start[3:7] = wxyz(Rotation.from_quat(np.roll(means[0, 3:7], -1)) * Rotation.from_rotvec(2.0 * tangent[3:6]))
        start[7] += tangent[6]
        relative = Rotation.from_quat(np.roll(means[0, 3:7], -1)).inv() * Rotation.from_quat(np.roll(start[3:7], -1))
        error = np.concatenate([start[:3] - means[0, :3], 0.5 * relative.as_rotvec(), [start[7] - means[0, 7]]])
        squared = error @ np.linalg.solve(joint[0, :7, :7], error)
        targets = tracked.tracking_targets_from(start)
        assert targets.get("pose_only_steps", 0) == (5 if squared > chi2.ppf(0.99, 7) else 0)
        for key, expected in (("means", means), ("covariances", joint), ("velocity_means", velocity_means)):
            np.testing.assert_array_equal(targets[key], expected)
        plain = TrackedGaussians(means, joint[:, :7, :7]).tracking_targets_from(start)
        assert set(plain) == {"means", "covariances"}


def test_lqt_rejects_velocity_targets_of_the_wrong_shape():
    rng = np.random.default_rng(0)
    means, velocity_means, covariances, start = euclidean_velocity_problem(rng, 10)
    with pytest.raises(InvalidInput, match="covariances"):
        lqt.track(means, covariances[:, :7, :7], start, velocity_means=velocity_means)
    with pytest.raises(InvalidInput, match="velocity_means"):
        lqt.track(means, covariances, start, velocity_means=velocity_means[:-1])


def test_first_nominal_best_keeps_the_lower_cost():
    rng = np.random.default_rng(5)
    means = np.array([np.concatenate([rng.normal(scale=0.2, size=3), wxyz(Rotation.random(random_state=i)), [0.04]])
                      for i in range(5)])
    index = np.minimum(np.arange(100) * 5 // 100, 4)
    covariances = np.array([np.diag([1e-5] * 3 + [1e-3] * 3 + [1e-5])] * 5)
    start = np.array([0, 0, 0, 1, 0, 0, 0, 0.04])
    runs = {name: lqt.track(means[index], covariances[index], start, options=lqt.TrackingOptions(first_nominal=name))
            for name in ("start", "means", "best")}
    assert runs["best"].cost == min(runs["start"].cost, runs["means"].cost)
    assert runs["best"].first_nominal in ("start", "means") and runs["start"].first_nominal == "start"
    # the default: the start's run without velocity targets (the paper's pass 1), both with them
    assert lqt.track(means[index], covariances[index], start).first_nominal == "start"
    assert np.array_equal(lqt.track(means[index], covariances[index], start).states, runs["start"].states)
    joint = np.array([np.diag(np.r_[np.diag(c), [1e-2] * 7]) for c in covariances[index]])
    automatic = lqt.track(means[index], joint, start, velocity_means=np.zeros((100, 7)))
    both = [lqt.track(means[index], joint, start, velocity_means=np.zeros((100, 7)),
                      options=lqt.TrackingOptions(first_nominal=name)).cost for name in ("start", "means")]
    assert automatic.cost == min(both)
    with pytest.raises(InvalidInput, match="first_nominal"):
        lqt.TrackingOptions(first_nominal="middle")


# ---------------------------------------------------------------- learning, files, reproduction
def line_demonstrations(n_demos=4, speed=0.1, n=60, dt=0.02):
    """Straight lines along the object's own x axis at constant speed, the object yawed differently each time."""
    demos = []
    for m in range(n_demos):
        yaw = 0.7 * m - 1.0
        obj = np.concatenate([[0.5, 0.1 * m, 0.0], wxyz(Rotation.from_euler("z", yaw))])
        local = np.zeros((n, 8))
        local[:, 0] = -0.1 + speed * dt * np.arange(n)
        local[:, 3] = 1.0
        local[:, 7] = 0.04
        demos.append(ss.Demonstration(robot=frames.to_world(obj, local), objects={"cap": np.tile(obj, (n, 1))}, dt=dt))
    return demos


def test_learned_velocity_means_are_the_demonstrated_velocity_in_each_frame():
    demos = line_demonstrations()
    skill = ss.Skill.learn("line", demos, ["cap"], 3, options=LearningOptions(velocities=True))
    model = skill.model
    assert model.has_velocities and model.factor_velocity_means.shape == (model.n_components, 1, 7)
    np.testing.assert_allclose(model.factor_velocity_means[:, 0], np.tile([0.1, 0, 0, 0, 0, 0, 0], (model.n_components, 1)),
                               atol=1e-9)
    # the velocity variance is the floor: the demonstrations all move alike
    np.testing.assert_allclose(np.diagonal(model.factor_velocity_covariances[:, 0], axis1=-2, axis2=-1),
                               np.tile(LearningOptions().velocity_regularization, (model.n_components, 1)), rtol=1e-6)
    # reproduced for a new object pose, the reference moves along its x axis at about the demonstrated speed
    obj = np.concatenate([[0.3, -0.2, 0.1], wxyz(Rotation.from_euler("z", 2.0))])
    start = frames.to_world(obj, np.array([-0.1, 0, 0, 1, 0, 0, 0, 0.04]))
    rep = skill.reproduce(ss.State(start, {"cap": obj}))
    local_velocity = tangent_velocities(frames.to_local(obj, rep.states), 0.02)
    assert np.abs(np.median(local_velocity[:, 0]) - 0.1) < 0.01
    assert np.abs(local_velocity[:, 1:3]).max() < 0.01


def test_velocity_options_are_checked():
    with pytest.raises(InvalidInput, match="velocities"):
        LearningOptions(velocities=1)
    with pytest.raises(InvalidInput, match="velocity_regularization"):
        LearningOptions(velocity_regularization=np.zeros(7))
    with pytest.raises(InvalidInput, match="local_velocities"):
        ss.models.learning.learn_tphsmm([np.zeros((10, 1, 8)) + [0, 0, 0, 1, 0, 0, 0, 0]], ["g"], 2,
                                        options=LearningOptions(velocities=True))


def test_velocity_skills_round_trip_and_version_1_files_load(tmp_path):
    skill = ss.Skill.learn("line", line_demonstrations(), ["cap"], 3, options=LearningOptions(velocities=True))
    loaded = ss.Skill.load(skill.save(tmp_path / "line.skill"))
    for name in ("factor_velocity_means", "factor_velocity_cross", "factor_velocity_covariances"):
        np.testing.assert_array_equal(getattr(loaded.model, name), getattr(skill.model, name))
    # the arrays present but the flag false, or the flag true but an array missing: refused, naming them
    header, arrays = archive.read_archive(tmp_path / "line.skill", "skill", ss.skill.FILE_VERSION)
    user = {k: v for k, v in header.items() if k not in archive.RESERVED_KEYS}
    missing = {k: v for k, v in arrays.items() if k != "model/factor_velocity_cross"}
    archive.write_archive(tmp_path / "missing.skill", "skill", 2, user, missing)
    with pytest.raises(InvalidModelFile, match="factor_velocity_cross"):
        ss.Skill.load(tmp_path / "missing.skill")
    # a version-1 file (no velocities field, no velocity arrays) is a position-only skill
    plain = ss.Skill.learn("line", line_demonstrations(), ["cap"], 3)
    header, arrays = plain.to_record()
    del header["model"]["velocities"]
    archive.write_archive(tmp_path / "old.skill", "skill", 1, header, arrays)
    old = ss.Skill.load(tmp_path / "old.skill")
    assert not old.model.has_velocities
    np.testing.assert_array_equal(old.model.factor_covariances, plain.model.factor_covariances)
    # a non-SPD joint covariance is refused
    bad = dict(arrays_v := archive.read_archive(tmp_path / "line.skill", "skill", 2)[1])
    bad["model/factor_velocity_covariances"] = -arrays_v["model/factor_velocity_covariances"]
    archive.write_archive(tmp_path / "bad.skill", "skill", 2, user, bad)
    with pytest.raises(InvalidModelFile, match="velocit"):
        ss.Skill.load(tmp_path / "bad.skill")


def test_baxter_leave_one_out_with_velocities_meets_the_issue_targets():
    """Issue 11's targets for the Baxter folds (K = 8): DTW path error ≤ 4.5 cm and ≤ 0.15 rad on average.
    Figures, side by side with the peer: docs/reproduction.md (bench/baxter_peer.py)."""
    demos = baxter_valve()
    figures = []
    for held in range(len(demos)):
        skill = ss.Skill.learn("valve", [d for i, d in enumerate(demos) if i != held], ["valve", "target"], 8,
                               seed=0, options=LearningOptions(velocities=True))
        test = demos[held]
        state = ss.State(test.robot[0], {name: test.objects[name][0] for name in ("valve", "target")})
        rep = skill.reproduce(state, goal=test.robot[-1], horizon=test.n_samples)
        pairs = dtw_pairs(rep.states[:, :3], test.robot[:, :3])
        a, b = rep.states[pairs[:, 0]], test.robot[pairs[:, 1]]
        angle = 2 * np.arccos(np.clip(np.abs(np.sum(a[:, 3:7] * b[:, 3:7], axis=1)), 0, 1))   # rotation angle
        figures.append((100 * np.linalg.norm(a[:, :3] - b[:, :3], axis=1).mean(), angle.mean(),
                        1e3 * np.linalg.norm(rep.states[-1, :3] - test.robot[-1, :3])))
    position, rotation, end = np.array(figures).T
    assert position.mean() <= 4.5 and rotation.mean() <= 0.15
    assert end.max() < 1.0      # goal conditioning on the bundle still reaches the goal



def test_the_command_line_learns_with_velocities_and_passes_the_first_nominal(tmp_path, capsys):
    from skillseq.cli import main
    from skillseq.demonstration import save_demonstrations

    demos = save_demonstrations(tmp_path / "line.demos", line_demonstrations())
    assert main(["learn", str(demos), "--name", "line", "--frames", "cap", "--components", "3", "--velocities",
                 "-o", str(tmp_path / "line.skill")]) == 0
    assert "with velocity features" in capsys.readouterr().out
    skill = ss.Skill.load(tmp_path / "line.skill")
    assert skill.model.has_velocities
    from skillseq.cli.tracking import tracking_arguments, tracking_options
    import argparse
    parser = argparse.ArgumentParser()
    tracking_arguments(parser)
    assert tracking_options(parser.parse_args(["--lqt-first-nominal", "means"])).first_nominal == "means"
    assert tracking_options(parser.parse_args([])).first_nominal == lqt.TrackingOptions().first_nominal
