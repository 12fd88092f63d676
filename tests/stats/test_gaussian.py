import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from skillseq.errors import NumericalError
from skillseq.geometry import manifold
from skillseq.stats import gaussian
from skillseq.stats.product import gaussian_product, product_mode, product_mode_reference
from tests.conftest import poses, random_poses, random_robot_states, random_spd, robot_points


def test_density_at_mean_with_identity_covariance():
    """Check 5."""
    mu = np.array([0.1, 0.2, 0.3, 1, 0, 0, 0, 0.04])
    np.testing.assert_allclose(gaussian.log_density(mu, mu, np.eye(7)), -3.5 * np.log(2 * np.pi), atol=1e-12)
    np.testing.assert_allclose(-3.5 * np.log(2 * np.pi), -6.4325697, atol=1e-7)


def test_density_matches_scipy_in_the_tangent_space(rng):
    from scipy.stats import multivariate_normal
    mu, x = random_robot_states(rng, 1)[0], random_robot_states(rng, 20)
    sigma = random_spd(rng, 7)
    expected = multivariate_normal(np.zeros(7), sigma).logpdf(manifold.log(mu, x))
    np.testing.assert_allclose(gaussian.log_density(x, mu, sigma), expected, atol=1e-10)


def test_density_table_shape_and_values(rng):
    means, x = random_robot_states(rng, 4), random_robot_states(rng, 9)
    covs = np.stack([random_spd(rng, 7) for _ in range(4)])
    table = gaussian.log_density_table(x, means, covs)
    assert table.shape == (9, 4)
    np.testing.assert_allclose(table[:, 2], gaussian.log_density(x, means[2], covs[2]), atol=1e-12)


def test_singular_covariance_is_regularized_then_rejected():
    singular = np.diag([1.0, 1, 1, 1, 1, 1, 0])
    assert np.isfinite(gaussian.log_det(singular))
    with pytest.raises(NumericalError, match="not positive definite"):
        gaussian.cholesky(-np.eye(7))


def test_karcher_mean_checks_of_check_6(rng):
    y = random_robot_states(rng, 1)[0]
    w = 0.3 * rng.normal(size=7)
    pair = np.stack([manifold.exp(y, w), manifold.exp(y, -w)])
    np.testing.assert_allclose(manifold.log(y, gaussian.karcher_mean(pair)), 0.0, atol=1e-9)
    x, z = random_robot_states(rng, 2)
    for s in (0.0, 0.25, 0.7):
        mean = gaussian.karcher_mean(np.stack([x, z]), np.array([1 - s, s]))
        np.testing.assert_allclose(manifold.log(manifold.exp(x, s * manifold.log(x, z)), mean), 0.0, atol=1e-8)
    single = gaussian.weighted_covariance(x[None], x)
    np.testing.assert_allclose(single, np.diag(gaussian.TRAJECTORY_REGULARIZATION), atol=1e-15)


def test_karcher_mean_ignores_quaternion_signs(rng):
    y = random_robot_states(rng, 1)[0]
    cloud = manifold.exp(y, 0.1 * rng.normal(size=(30, 7)))
    flipped = cloud.copy()
    flipped[::2, 3:7] *= -1
    a, b = gaussian.karcher_mean(cloud), gaussian.karcher_mean(flipped)
    np.testing.assert_allclose(manifold.log(a, b), 0.0, atol=1e-9)


def test_fit_recovers_sampled_gaussian(rng):
    mu = random_robot_states(rng, 1)[0]
    sigma = random_spd(rng, 7, scale=0.01)
    samples = manifold.exp(mu, rng.multivariate_normal(np.zeros(7), sigma, size=20000))
    mean, cov = gaussian.fit(samples, regularization=np.zeros(7))
    assert manifold.distance(mean, mu) < 5e-3
    np.testing.assert_allclose(cov, sigma, atol=2e-3)


def test_product_checks_of_check_7(rng):
    mu, frame = random_robot_states(rng, 1)[0], random_poses(rng, 1)[0]
    sigma = random_spd(rng, 7)
    world_mean, world_cov = gaussian.transform(mu, sigma, frame)
    mean, cov = gaussian_product(world_mean[None], world_cov[None])
    np.testing.assert_array_equal(mean, world_mean)
    np.testing.assert_array_equal(cov, world_cov)
    s1, s2 = random_spd(rng, 7), random_spd(rng, 7)
    mean, cov = gaussian_product(np.stack([mu, mu]), np.stack([s1, s2]))
    np.testing.assert_allclose(manifold.log(mean, mu), 0.0, atol=1e-10)
    np.testing.assert_allclose(cov, np.linalg.inv(np.linalg.inv(s1) + np.linalg.inv(s2)), atol=1e-10)


def test_product_euclidean_one_dimensional():
    identity = np.array([0.0, 0, 0, 1, 0, 0, 0, 0])
    a, b = identity.copy(), identity.copy()
    b[0] = 2.0
    cov = np.eye(7)
    mean, result = gaussian_product(np.stack([a, b]), np.stack([cov, cov]))
    np.testing.assert_allclose(mean[0], 1.0, atol=1e-12)
    np.testing.assert_allclose(result[0, 0], 0.5, atol=1e-12)


def test_product_is_batched_with_masks(rng):
    means = random_robot_states(rng, 6).reshape(2, 3, 8)
    covs = np.stack([random_spd(rng, 7) for _ in range(6)]).reshape(2, 3, 7, 7)
    mask = np.array([[True, True, False], [True, True, True]])
    batched_mean, batched_cov = gaussian_product(means, covs, mask)
    first_mean, first_cov = gaussian_product(means[0, :2], covs[0, :2])
    np.testing.assert_allclose(manifold.log(batched_mean[0], first_mean), 0.0, atol=1e-9)
    np.testing.assert_allclose(batched_cov[0], first_cov, atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1))
@example(3178)          # one order's search ended at J = 51.2 off the cut, the other's at 33.5 next to it
def test_product_is_independent_of_factor_order(seed):
    rng = np.random.default_rng(seed)
    center = random_robot_states(rng, 1)[0]
    means = manifold.exp(center, 0.4 * rng.normal(size=(3, 7)))
    covs = np.stack([random_spd(rng, 7, 0.1) for _ in range(3)])
    order = rng.permutation(3)
    mean_a, cov_a, report = product_mode(means, covs)
    mean_b, cov_b, report_b = product_mode(means[order], covs[order])
    np.testing.assert_allclose(manifold.log(mean_a, mean_b), 0.0, atol=1e-8)
    np.testing.assert_allclose(cov_a, cov_b, atol=1e-8)
    assert report.on_cut == report_b.on_cut
    np.testing.assert_allclose(report.objective, report_b.objective, rtol=1e-10)


@settings(max_examples=30, deadline=None)
@given(poses(), robot_points(), st.integers(0, 2**32 - 1))
def test_product_commutes_with_frame_action(frame, center, seed):
    rng = np.random.default_rng(seed)
    means = manifold.exp(center, 0.3 * rng.normal(size=(2, 7)))
    covs = np.stack([random_spd(rng, 7, 0.1) for _ in range(2)])
    mean, cov, report = product_mode(means, covs)
    moved_means, moved_covs = gaussian.transform(means, covs, frame)
    moved_mean, moved_cov = gaussian_product(moved_means, moved_covs)
    expected_mean, expected_cov = gaussian.transform(mean, cov, frame)
    np.testing.assert_allclose(manifold.log(moved_mean, expected_mean), 0.0, atol=1e-8)
    np.testing.assert_allclose(moved_cov, expected_cov, atol=1e-8)


def test_local_and_world_are_inverse(rng):
    mu, frame = random_robot_states(rng, 1)[0], random_poses(rng, 1)[0]
    sigma = random_spd(rng, 7)
    back_mean, back_cov = gaussian.to_local(*gaussian.transform(mu, sigma, frame), frame)
    np.testing.assert_allclose(manifold.log(back_mean, mu), 0.0, atol=1e-10)
    np.testing.assert_allclose(back_cov, sigma, atol=1e-10)


def test_product_of_half_turn_apart_factors_converges_without_warning():
    """Factors whose orientations differ by a half turn: the Gauss–Newton step can reach length π on S³
    (q → −q, the same orientation); the iteration must see that as converged, not loop."""
    import warnings
    a = np.array([0.0, 0, 0, 1, 0, 0, 0, 0])
    b = np.array([0.0, 0, 0, 0, 0, 0, 1, 0])          # 180° about z
    covariances = np.stack([np.diag([1e-4] * 3 + [0.3, 0.3, 0.01] + [1e-4])] * 2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mean, cov = gaussian_product(np.stack([a, b]), covariances)
    assert np.all(np.isfinite(cov)) and abs(np.linalg.norm(mean[3:7]) - 1) < 1e-12


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 6), st.integers(1, 4), st.sampled_from([0.05, 0.4, 1.5]))
def test_compiled_product_equals_the_numpy_reference(seed, n_products, n_factors, spread):
    """The per-run compiled search and the batched numpy one keep the same minimum, with masks, broad
    factors far apart (global search and line search active) and single factors (returned exactly)."""
    rng = np.random.default_rng(seed)
    center = random_robot_states(rng, 1)[0]
    means = manifold.exp(center, spread * rng.normal(size=(n_products, n_factors, 7)))
    covs = np.stack([random_spd(rng, 7, float(rng.choice([0.01, 0.1, 1.0])))
                     for _ in range(n_products * n_factors)]).reshape(n_products, n_factors, 7, 7)
    mask = rng.random((n_products, n_factors)) < 0.7
    mask[np.arange(n_products), rng.integers(0, n_factors, n_products)] = True
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # both warn alike on a hard product; compared below
        mean, cov, report = product_mode(means, covs, mask)
        expected_mean, expected_cov, expected = product_mode_reference(means, covs, mask)
    # Both search the cut loci alike (stats.product_cut and its kernel), so they agree there too.
    np.testing.assert_array_equal(report.on_cut, expected.on_cut)
    np.testing.assert_array_equal(report.cut_factor, expected.cut_factor)
    np.testing.assert_allclose(report.objective, expected.objective, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(manifold.log(expected_mean, mean), 0.0, atol=1e-6)
    np.testing.assert_allclose(cov, expected_cov, rtol=1e-5, atol=1e-9)
    np.testing.assert_array_equal(report.converged, expected.converged)
    alone = mask.sum(axis=1) == 1
    np.testing.assert_array_equal(mean[alone], means[alone][mask[alone]])
    np.testing.assert_array_equal(cov[alone], covs[alone][mask[alone]])


def test_compiled_spd_inverses_agree_with_numpy(rng):
    from skillseq.stats.product_kernel import spd_inverses
    covariances = np.stack([random_spd(rng, 7, float(rng.choice([1e-4, 0.1, 3.0]))) for _ in range(20)])
    covariances[3] = -np.eye(7)                                   # not PD: reported, left to the numpy path
    inverses, log_dets, ok = spd_inverses(covariances)
    assert ok.tolist() == [i != 3 for i in range(20)]
    np.testing.assert_allclose(inverses[ok], np.linalg.inv(covariances[ok]), rtol=1e-8,
                               atol=1e-10 * np.abs(np.linalg.inv(covariances[ok])).max())
    np.testing.assert_allclose(log_dets[ok], np.linalg.slogdet(covariances[ok])[1], rtol=1e-10, atol=1e-10)
