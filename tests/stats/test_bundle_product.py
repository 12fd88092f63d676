"""The bundle product (pose and velocity) where the pose product's mode lies on a factor's cut locus.

There J(x, v) = Σ_i r_iᵀ Λ_i r_i, r_i = [Log_{μ_i}(x); v − w_i], jumps as the pose product's J does, and
the search must continue along the cut. The reference here minimizes J on factor c's cut with scipy's
BFGS over (p, w, g, v), n = normalize(n₀ + B w) (the chart of tests/stats/test_product.py, scipy's
rotations), c's S³ error (π/2) n, from the pose product's mode moved onto the cut on both sides of the
jump (n₀ and −n₀), each run re-started twice.
"""

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from skillseq.geometry import manifold
from skillseq.stats.bundle_product import bundle_product
from skillseq.stats.product import product_mode
from tests.conftest import random_spd
from tests.stats.test_product import _broad_factors, _cut_axis, _cut_point, _errors


def _bundle_factors(seed):
    """The pose factors of ``_broad_factors(seed)`` with correlated velocity blocks (14 × 14 joints)."""
    means, covariances = _broad_factors(seed)
    rng = np.random.default_rng(1)
    joint = np.stack([random_spd(rng, 14, 0.01) for _ in means])
    joint[:, :7, :7] = covariances
    return means, covariances, rng.normal(0, 0.1, (len(means), 7)), np.linalg.inv(joint)


def _cut_value(z, base_n, means, velocity_means, precisions, c):
    n = _cut_axis(base_n, z[3:5])
    errors = _errors(_cut_point(z[:3], n, z[5:6], means, c), means)
    errors[c, 3:6] = 0.5 * np.pi * n
    residuals = np.concatenate([errors, z[6:][None] - velocity_means], axis=1)
    return float(np.einsum("pi,pij,pj->", residuals, precisions, residuals))


def _reference_on_cut(start, means, velocity_means, precisions, c):
    relative = Rotation.from_quat(np.r_[means[c, 4:7], means[c, 3]]).inv() * Rotation.from_quat(np.r_[start[4:7], start[3]])
    axis = relative.as_rotvec() / np.linalg.norm(relative.as_rotvec())
    best = np.inf
    for base_n in (axis, -axis):
        z = np.r_[start[:3], 0.0, 0.0, start[7:], np.zeros(7)]
        for _ in range(3):
            fit = minimize(_cut_value, z, args=(base_n, means, velocity_means, precisions, c), method="BFGS",
                           options={"gtol": 1e-10, "maxiter": 3000})
            base_n, z = _cut_axis(base_n, fit.x[3:5]), np.r_[fit.x[:3], 0.0, 0.0, fit.x[5:]]
        best = min(best, fit.fun)
    return best


@pytest.mark.parametrize("seed", (3, 333, 3178))
def test_bundle_product_continues_along_the_cut(seed):
    means, covariances, velocity_means, precisions = _bundle_factors(seed)
    start, _, pose = product_mode(means, covariances)
    assert pose.on_cut
    c = int(pose.cut_factor)
    mean, velocity, _, report = bundle_product(means[None], velocity_means[None], precisions[None],
                                               np.ones((1, 3), bool), start[None])
    z = np.r_[mean[0, :3], 0.0, 0.0, mean[0, 7:], velocity[0]]
    relative = Rotation.from_quat(np.r_[means[c, 4:7], means[c, 3]]).inv() * Rotation.from_quat(np.r_[mean[0, 4:7], mean[0, 3]])
    assert np.pi - np.linalg.norm(relative.as_rotvec()) < 1e-9                         # still on c's cut
    value = _cut_value(z, relative.as_rotvec() / np.linalg.norm(relative.as_rotvec()), means, velocity_means,
                       precisions, c)
    np.testing.assert_allclose(report.objective[0], value, rtol=1e-9)
    best = _reference_on_cut(start, means, velocity_means, precisions, c)
    assert value <= best * (1 + 1e-8), (value, best)
    assert report.on_cut[0] and report.gradient_norm[0] < 1e-8


def test_bundle_product_off_the_cut_is_unchanged():
    """Factors that agree: no factor's cut is near, the report says so."""
    means, covariances, velocity_means, precisions = _bundle_factors(7)
    means = manifold.exp(means[0], 0.05 * np.random.default_rng(2).normal(size=(3, 7)))
    start, _, pose = product_mode(means, np.linalg.inv(precisions)[:, :7, :7])
    _, _, _, report = bundle_product(means[None], velocity_means[None], precisions[None], np.ones((1, 3), bool),
                                     start[None])
    assert not pose.on_cut and not report.on_cut[0] and report.gradient_norm[0] < 1e-8
