import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from skillseq.geometry import manifold
from tests.conftest import random_poses, random_quaternions, random_robot_states, robot_points

S = np.sqrt(0.5)


def test_exp_log_numbers_of_check_1():
    q = manifold.quat_exp(np.array([0.0, 0.0, np.pi / 4]))
    np.testing.assert_allclose(q, [S, 0, 0, S], atol=1e-7)
    from skillseq.geometry import quaternion
    np.testing.assert_allclose(quaternion.to_matrix(q), [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(manifold.quat_log(np.array([-S, 0, 0, -S])), [0, 0, 0.7853982], atol=1e-7)


def test_exp_log_identities_of_check_1(rng):
    x, y = random_robot_states(rng, 200), random_robot_states(rng, 200)
    sign = np.sign(np.sum(x[:, 3:7] * y[:, 3:7], axis=1))[:, None]
    back = manifold.exp(x, manifold.log(x, y))
    np.testing.assert_allclose(back[:, :3], y[:, :3], atol=1e-9)
    np.testing.assert_allclose(back[:, 3:7], sign * y[:, 3:7], atol=1e-9)
    np.testing.assert_allclose(back[:, 7], y[:, 7], atol=1e-12)
    flipped = y.copy()
    flipped[:, 3:7] *= -1
    np.testing.assert_allclose(manifold.log(x, flipped), manifold.log(x, y), atol=1e-12)
    np.testing.assert_allclose(manifold.log(y, x), -manifold.log(x, y), atol=1e-12)
    np.testing.assert_allclose(manifold.log(x, x), 0.0, atol=1e-15)
    assert np.all(np.linalg.norm(manifold.log(x, y)[:, 3:6], axis=1) <= np.pi / 2 + 1e-12)


def test_log_inverts_exp_for_small_tangents(rng):
    x = random_robot_states(rng, 200)
    v = rng.normal(size=(200, 7))
    v[:, 3:6] *= (np.pi / 2 - 1e-3) * rng.uniform(size=(200, 1)) / np.linalg.norm(v[:, 3:6], axis=1, keepdims=True)
    np.testing.assert_allclose(manifold.log(x, manifold.exp(x, v)), v, atol=1e-9)


def test_exact_near_zero_angle():
    w = np.array([1e-10, -2e-10, 3e-10])
    q = manifold.quat_exp(w)
    np.testing.assert_allclose(manifold.quat_log(q), w, rtol=1e-6, atol=1e-20)
    np.testing.assert_allclose(manifold.quat_log(np.array([1.0, 0, 0, 0])), 0.0)
    np.testing.assert_allclose(manifold.rotation_exp(np.zeros(3)), np.eye(3))


def test_batched_and_broadcast_shapes(rng):
    x = random_robot_states(rng, 1)[0]
    ys = random_robot_states(rng, 12).reshape(3, 4, 8)
    assert manifold.log(x, ys).shape == (3, 4, 7)
    assert manifold.exp(x, np.zeros((3, 4, 7))).shape == (3, 4, 8)
    assert manifold.transport(x, ys).shape == (3, 4, 7, 7)
    poses = random_poses(rng, 5)
    assert manifold.log(poses[0], poses).shape == (5, 6)
    assert manifold.transport(poses, poses[::-1]).shape == (5, 6, 6)


def test_transport_properties_of_check_3(rng):
    x, y = random_robot_states(rng, 100), random_robot_states(rng, 100)
    gamma = manifold.transport(x, y)
    eye = np.broadcast_to(np.eye(7), gamma.shape)
    np.testing.assert_allclose(gamma @ np.swapaxes(gamma, -1, -2), eye, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(gamma), 1.0, atol=1e-12)
    np.testing.assert_allclose(manifold.transport(x, x), eye, atol=1e-15)
    np.testing.assert_allclose(manifold.transport(y, x) @ gamma, eye, atol=1e-12)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", gamma, manifold.log(x, y)), -manifold.log(y, x), atol=1e-12)
    flipped = y.copy()
    flipped[:, 3:7] *= -1
    np.testing.assert_allclose(manifold.transport(x, flipped), gamma, atol=1e-12)


def test_transport_number_of_check_3():
    e = np.array([1.0, 0, 0, 0])
    y = np.array([S, 0, 0, S])
    gamma = manifold.transport(np.r_[np.zeros(3), e], np.r_[np.zeros(3), y])
    np.testing.assert_allclose(gamma[3:6, 3:6] @ [1, 0, 0], [S, -S, 0], atol=1e-7)


def _embedded_transport(x, y, w):
    """The transport on the unit sphere in R⁴ (docs/theory.md §2) in embedded form: Eᵀ QL(y)ᵀ (I − sinθ x uᵀ − (1 − cosθ) u uᵀ) QL(x) E w."""
    from skillseq.geometry import quaternion
    if x @ y < 0:
        y = -y
    r = manifold.quat_log(quaternion.multiply(quaternion.conjugate(x), y))
    theta = np.linalg.norm(r)
    u = quaternion.multiply(x, np.r_[0.0, r / theta])
    embed = np.vstack([np.zeros((1, 3)), np.eye(3)])
    projector = np.eye(4) - np.sin(theta) * np.outer(x, u) - (1 - np.cos(theta)) * np.outer(u, u)
    return embed.T @ quaternion.left_matrix(y).T @ projector @ quaternion.left_matrix(x) @ embed @ w


def test_transport_matches_4d_sphere_formula(rng):
    for x, y, w in zip(random_quaternions(rng, 50), random_quaternions(rng, 50), rng.normal(size=(50, 3))):
        gamma = manifold.transport(np.r_[np.zeros(3), x], np.r_[np.zeros(3), y])[3:6, 3:6]
        np.testing.assert_allclose(gamma @ w, _embedded_transport(x, y, w), atol=1e-12)


@given(robot_points(), robot_points(), hnp.arrays(float, 7, elements=st.floats(-1, 1)),
       hnp.arrays(float, 7, elements=st.floats(-1, 1)))
def test_transport_is_an_isometry(x, y, u, w):
    gamma = manifold.transport(x, y)
    np.testing.assert_allclose((gamma @ u) @ (gamma @ w), u @ w, atol=1e-10)


@given(robot_points(), hnp.arrays(float, 7, elements=st.floats(-1.5, 1.5)))
def test_exp_then_log_is_identity(x, v):
    v = v.copy()
    norm = np.linalg.norm(v[3:6])
    if norm > 1.5:
        v[3:6] *= 1.5 / norm
    np.testing.assert_allclose(manifold.log(x, manifold.exp(x, v)), v, atol=1e-9)


@given(robot_points(), robot_points())
def test_log_then_exp_is_identity_up_to_sign(x, y):
    back = manifold.exp(x, manifold.log(x, y))
    np.testing.assert_allclose(np.abs(back[3:7] @ y[3:7]), 1.0, atol=1e-9)
    np.testing.assert_allclose(back[[0, 1, 2, 7]], y[[0, 1, 2, 7]], atol=1e-9)


def _rotvec_log(q):
    """½ · scipy's rotation vector: Log_e of a unit quaternion (w first), independent of the library."""
    from scipy.spatial.transform import Rotation
    return 0.5 * Rotation.from_quat(np.c_[q[:, 1:], q[:, 0]]).as_rotvec()


def _rotvec_exp(w):
    from scipy.spatial.transform import Rotation
    xyzw = Rotation.from_rotvec(2 * w).as_quat()
    return np.c_[xyzw[:, 3], xyzw[:, :3]]


def _rotvec_compose(a, b):
    from scipy.spatial.transform import Rotation
    xyzw = (Rotation.from_quat(np.c_[a[:, 1:], a[:, 0]]) * Rotation.from_quat(np.c_[b[:, 1:], b[:, 0]])).as_quat()
    return np.c_[xyzw[:, 3], xyzw[:, :3]]


def test_log_jacobian_is_the_derivative_along_right_perturbations(rng):
    """D(u) = ∂/∂δ Log_e(Exp_e(u) ⊗ Exp_e(δ)) at 0, by central differences of scipy rotations; also at
    ‖u‖ below the series switch (1e-2) and close to the cut locus π/2."""
    u = rng.normal(size=(40, 3))
    u *= np.r_[rng.uniform(0.02, np.pi / 2 - 0.05, 36), 1e-3, 5e-3, 1e-6, 0.0][:, None] / np.maximum(
        np.linalg.norm(u, axis=1, keepdims=True), 1e-300)
    base, h = _rotvec_exp(u), 1e-6
    numeric = np.stack([(_rotvec_log(_rotvec_compose(base, _rotvec_exp(np.tile(h * e, (40, 1)))))
                         - _rotvec_log(_rotvec_compose(base, _rotvec_exp(np.tile(-h * e, (40, 1)))))) / (2 * h)
                        for e in np.eye(3)], axis=-1)
    np.testing.assert_allclose(manifold.quat_log_jacobian(u), numeric, atol=1e-8)


def test_exp_jacobian_is_the_derivative_of_exp_in_body_coordinates(rng):
    """Exp_e(w + ε) = Exp_e(w) ⊗ Exp_e(J(w) ε): J by central differences, and J(u)⁻¹ = D(u)."""
    w = rng.normal(size=(40, 3))
    w *= np.r_[rng.uniform(0.02, 3.0, 37), 5e-3, 1e-6, 0.0][:, None] / np.maximum(
        np.linalg.norm(w, axis=1, keepdims=True), 1e-300)
    base, h = _rotvec_exp(w), 1e-6
    conjugate = base * np.array([1, -1, -1, -1])
    numeric = np.stack([(_rotvec_log(_rotvec_compose(conjugate, _rotvec_exp(w + h * e)))
                         - _rotvec_log(_rotvec_compose(conjugate, _rotvec_exp(w - h * e)))) / (2 * h)
                        for e in np.eye(3)], axis=-1)
    np.testing.assert_allclose(manifold.quat_exp_jacobian(w), numeric, atol=1e-8)
    inside = w[np.linalg.norm(w, axis=1) < np.pi / 2]
    np.testing.assert_allclose(manifold.quat_exp_jacobian(inside) @ manifold.quat_log_jacobian(inside),
                               np.broadcast_to(np.eye(3), (len(inside), 3, 3)), atol=1e-12)
