import numpy as np
from hypothesis import given
from scipy.spatial.transform import Rotation

from skillseq.geometry import manifold, quaternion
from tests.conftest import random_quaternions, unit_quaternions


def test_hamilton_product_matches_left_matrix_and_scipy(rng):
    q1, q2 = random_quaternions(rng, 50), random_quaternions(rng, 50)
    product = quaternion.multiply(q1, q2)
    np.testing.assert_allclose(product, np.einsum("nij,nj->ni", quaternion.left_matrix(q1), q2), atol=1e-12)
    scipy_product = (Rotation.from_quat(quaternion.to_xyzw(q1)) * Rotation.from_quat(quaternion.to_xyzw(q2)))
    np.testing.assert_allclose(quaternion.to_matrix(product), scipy_product.as_matrix(), atol=1e-12)


def test_rotation_matrix_is_homomorphism_and_matches_conjugation(rng):
    """Check 2: R(q1⊗q2) = R(q1)R(q2), Im(q⊗(0,v)⊗q*) = R(q)v, R(−q) = R(q)."""
    q1, q2 = random_quaternions(rng, 50), random_quaternions(rng, 50)
    np.testing.assert_allclose(quaternion.to_matrix(quaternion.multiply(q1, q2)),
                               quaternion.to_matrix(q1) @ quaternion.to_matrix(q2), atol=1e-12)
    v = rng.normal(size=(50, 3))
    pure = np.concatenate([np.zeros((50, 1)), v], axis=1)
    conjugated = quaternion.multiply(quaternion.multiply(q1, pure), quaternion.conjugate(q1))
    np.testing.assert_allclose(conjugated[:, 1:], quaternion.rotate(q1, v), atol=1e-12)
    np.testing.assert_allclose(quaternion.to_matrix(-q1), quaternion.to_matrix(q1), atol=1e-15)


def test_rotation_of_exp_is_rodrigues_of_twice_the_tangent(rng):
    """Check 2: R(Exp_e(w)) = Rodrigues(2w), Rodrigues taken from scipy as an independent reference."""
    w = rng.normal(size=(50, 3))
    np.testing.assert_allclose(quaternion.to_matrix(manifold.quat_exp(w)),
                               Rotation.from_rotvec(2 * w).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(manifold.rotation_exp(2 * w), Rotation.from_rotvec(2 * w).as_matrix(), atol=1e-12)


def test_from_matrix_inverts_to_matrix_up_to_sign(rng):
    q = random_quaternions(rng, 200)
    back = quaternion.from_matrix(quaternion.to_matrix(q))
    np.testing.assert_allclose(np.abs(np.sum(back * q, axis=1)), 1.0, atol=1e-12)
    assert np.all(back[:, 0] >= 0)


def test_from_matrix_handles_half_turns():
    for axis in np.eye(3):
        q = np.concatenate([[0.0], axis])
        np.testing.assert_allclose(np.abs(quaternion.from_matrix(quaternion.to_matrix(q)) @ q), 1.0, atol=1e-12)


def test_scipy_order_conversion_roundtrip(rng):
    q = random_quaternions(rng, 10)
    np.testing.assert_array_equal(quaternion.from_xyzw(quaternion.to_xyzw(q)), q)
    np.testing.assert_allclose(Rotation.from_quat(quaternion.to_xyzw(q)).as_matrix(), quaternion.to_matrix(q), atol=1e-12)


@given(unit_quaternions(), unit_quaternions(), unit_quaternions())
def test_product_is_associative_and_conjugate_inverts(a, b, c):
    np.testing.assert_allclose(quaternion.multiply(quaternion.multiply(a, b), c),
                               quaternion.multiply(a, quaternion.multiply(b, c)), atol=1e-12)
    np.testing.assert_allclose(quaternion.multiply(a, quaternion.conjugate(a)), quaternion.IDENTITY, atol=1e-12)


def test_make_continuous_removes_sign_flips(rng):
    q = random_quaternions(rng, 1)[0]
    sequence = np.array([q, -q, q, -q])
    continuous = quaternion.make_continuous(sequence)
    assert np.all(np.sum(continuous[1:] * continuous[:-1], axis=1) > 0)
