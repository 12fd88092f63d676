import numpy as np
from hypothesis import given

from skillseq.geometry import frames, manifold
from tests.conftest import poses, random_poses, random_robot_states, random_spd, robot_points

S = np.sqrt(0.5)


def test_number_of_check_4():
    frame = np.array([1.0, 0, 0, S, 0, 0, S])
    np.testing.assert_allclose(frames.to_world(frame, np.array([1.0, 0, 0, 1, 0, 0, 0]))[:3], [1, 1, 0], atol=1e-12)


def test_action_is_exact_in_tangent_coordinates(rng):
    """Check 4: Log_{f(μ)}(f(x)) = A Log_μ(x) and the density is preserved."""
    from skillseq.stats import gaussian
    frame, mu, x = random_poses(rng, 40), random_robot_states(rng, 40), random_robot_states(rng, 40)
    jacobian = frames.tangent_jacobian(frame)
    lhs = manifold.log(frames.to_world(frame, mu), frames.to_world(frame, x))
    np.testing.assert_allclose(lhs, np.einsum("nij,nj->ni", jacobian, manifold.log(mu, x)), atol=1e-10)
    for f, m, s, a in zip(frame[:5], mu[:5], x[:5], jacobian[:5]):
        sigma = random_spd(rng, 7)
        np.testing.assert_allclose(gaussian.log_density(frames.to_world(f, s), frames.to_world(f, m), a @ sigma @ a.T),
                                   gaussian.log_density(s, m, sigma), atol=1e-9)


@given(poses(), poses(), robot_points())
def test_inverse_and_composition(first, second, x):
    back = frames.to_local(first, frames.to_world(first, x))
    np.testing.assert_allclose(back[[0, 1, 2, 7]], x[[0, 1, 2, 7]], atol=1e-9)
    np.testing.assert_allclose(np.abs(back[3:7] @ x[3:7]), 1.0, atol=1e-12)
    nested = frames.to_world(first, frames.to_world(second, x))
    composed = frames.to_world(frames.compose(first, second), x)
    np.testing.assert_allclose(manifold.log(nested, composed), 0.0, atol=1e-9)
    identity = frames.compose(first, frames.inverse(first))
    np.testing.assert_allclose(manifold.log(frames.IDENTITY_POSE, identity), 0.0, atol=1e-9)


def test_pose_action_has_no_gripper(rng):
    frame, pose = random_poses(rng, 3), random_poses(rng, 3)
    assert frames.to_world(frame, pose).shape == (3, 7)
    assert frames.tangent_jacobian(frame, point_dim=7).shape == (3, 6, 6)
