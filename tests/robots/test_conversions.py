"""The border between franky/ROS (x, y, z, w) and skillseq (w, x, y, z): quaternions, Affine poses, twists.

The references are scipy's ``Rotation`` (which reads (x, y, z, w)) and, when the ``franka`` extra is
installed, franky's own ``Affine`` (its ``matrix`` and product), not skillseq's own quaternion code.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.spatial.transform import Rotation

from skillseq.geometry import frames, manifold, quaternion
from skillseq.robots import franky as robots_franky
from tests.conftest import poses, unit_quaternions
from tests.robots import fake_franky

try:
    import franky as real_franky
except ImportError:
    real_franky = None

needs_franky = pytest.mark.skipif(real_franky is None, reason="the franka extra (franky-control) is not installed")


def same_rotation(q1: np.ndarray, q2: np.ndarray) -> bool:
    return abs(abs(float(np.dot(q1, q2))) - 1.0) < 1e-9


@given(hnp.arrays(float, (5, 4), elements=st.floats(-1.0, 1.0)))
def test_xyzw_round_trip_and_order(q):
    np.testing.assert_array_equal(quaternion.from_xyzw(quaternion.to_xyzw(q)), q)
    np.testing.assert_array_equal(quaternion.to_xyzw(q)[:, 3], q[:, 0])          # w goes last
    np.testing.assert_array_equal(quaternion.to_xyzw(q)[:, :3], q[:, 1:])


@given(unit_quaternions())
def test_xyzw_matches_scipy(q):
    np.testing.assert_allclose(Rotation.from_quat(quaternion.to_xyzw(q)).as_matrix(), quaternion.to_matrix(q),
                               atol=1e-12)


@given(poses())
def test_affine_round_trip_on_the_fake(pose):
    with fake_franky.installed():
        affine = robots_franky.affine_from_pose(pose)
        np.testing.assert_array_equal(affine.quaternion, quaternion.to_xyzw(pose[3:7]))
        back = robots_franky.pose_from_affine(affine)
    np.testing.assert_allclose(back[:3], pose[:3])
    assert back[3] >= 0 and same_rotation(back[3:7], pose[3:7])


@needs_franky
@settings(max_examples=50, deadline=None)
@given(poses())
def test_affine_round_trip_and_matrix_with_franky(pose):
    affine = robots_franky.affine_from_pose(pose)
    assert isinstance(affine, real_franky.Affine)
    matrix = np.asarray(affine.matrix)
    np.testing.assert_allclose(matrix[:3, :3], Rotation.from_quat(quaternion.to_xyzw(pose[3:7])).as_matrix(),
                               atol=1e-9)
    np.testing.assert_allclose(matrix[:3, 3], pose[:3], atol=1e-12)
    back = robots_franky.pose_from_affine(affine)
    np.testing.assert_allclose(back[:3], pose[:3], atol=1e-12)
    assert back[3] >= 0 and same_rotation(back[3:7], pose[3:7])
    # a pose read from a homogeneous matrix (how the robot reports O_T_EE) converts the same way
    from_matrix = robots_franky.pose_from_affine(real_franky.Affine(matrix))
    np.testing.assert_allclose(from_matrix[:3], pose[:3], atol=1e-12)
    assert same_rotation(from_matrix[3:7], pose[3:7])


@needs_franky
@settings(max_examples=50, deadline=None)
@given(poses(), poses())
def test_affine_product_is_frame_composition(first, second):
    product = robots_franky.affine_from_pose(first) * robots_franky.affine_from_pose(second)
    expected = frames.compose(first, second)
    got = robots_franky.pose_from_affine(product)
    np.testing.assert_allclose(got[:3], expected[:3], atol=1e-9)
    assert same_rotation(got[3:7], expected[3:7])


@given(poses(), hnp.arrays(float, 6, elements=st.floats(-1.0, 1.0)))
def test_twist_is_the_world_angular_velocity_of_the_tangent(pose, velocity):
    """ω = 2 R(q) v_q: compare with the rotation vector of R(q(h)) R(q)ᵀ / h for q(h) = q ⊗ Exp_e(h v_q)."""
    linear, angular = robots_franky.twist_from_tangent(pose, velocity)
    np.testing.assert_array_equal(linear, velocity[:3])
    h = 1e-6
    moved = manifold.exp(pose, h * velocity)
    delta = Rotation.from_quat(quaternion.to_xyzw(moved[3:7])) * Rotation.from_quat(quaternion.to_xyzw(pose[3:7])).inv()
    np.testing.assert_allclose(angular, delta.as_rotvec() / h, atol=1e-5)


@given(poses(), hnp.arrays(float, 7, elements=st.floats(-0.5, 0.5)), st.integers(3, 12))
def test_reference_velocities_of_a_geodesic_are_constant(start, direction, n):
    start = np.r_[start, 0.04]
    dt = 0.02
    states = manifold.exp(start, (np.arange(n) * dt)[:, None] * direction)
    velocities = robots_franky.reference_velocities(states, dt)
    np.testing.assert_allclose(velocities[:-1], np.broadcast_to(direction, (n - 1, 7)), atol=1e-7)
    np.testing.assert_array_equal(velocities[-1], 0.0)
