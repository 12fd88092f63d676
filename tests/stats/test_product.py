"""The product of Gaussians (eq. (1)) against an independent optimizer written here.

The reference objective J(x) = Σ_i e_iᵀ Λ_i e_i uses scipy's rotations, not the library's quaternion maths:
e_i = (p − p_i, ½ rotvec(R_iᵀ R), g − g_i) is Log_{μ_i}(x) in left-trivialized S³ coordinates (half the
rotation vector). The reference minimizer is scipy's Levenberg–Marquardt on the residuals L_iᵀ e_i
(Λ_i = L_i L_iᵀ) over the chart v ↦ (p₀ + v_p, R₀ exp(2 v_q), g₀ + v_g), started from every factor's mean
and from random points, each run re-centred until it stops moving.

J jumps on a factor's cut locus, the orientations half a turn from the factor's (Log there is ±(π/2) n,
n the rotation axis, and the sign flips the position–orientation cross terms). Its infimum can lie there;
the reference for that case minimizes, for each factor c, J on c's cut with c's error (p − p_c, (π/2) n,
g − g_c) over n on the whole sphere (n and −n are the two sides of the jump), by Levenberg–Marquardt over
the chart w ↦ n = (n₀ + B w)/‖n₀ + B w‖ (B a basis of n₀^⊥), from random axes n₀.
"""

import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from skillseq.errors import InvalidInput
from skillseq.stats.product import ProductOptions, gaussian_product, product_mode
from tests.conftest import baxter_demonstrations

ANGLES = (0.1, 0.3, 0.6, 1.0, 2.0)


def _rotation(x):
    return Rotation.from_quat(np.r_[x[4:7], x[3]])


def _chart(base, v):
    """The point v ∈ R⁷ away from ``base`` (8,): body-frame rotation by the vector 2 v_q."""
    rotation = _rotation(base) * Rotation.from_rotvec(2 * v[3:6])
    q = rotation.as_quat()
    return np.r_[base[:3] + v[:3], q[3], q[:3], base[7:] + v[6:]]


def _errors(x, means):
    relative = Rotation.from_quat(np.c_[means[:, 4:7], means[:, 3]]).inv() * _rotation(x)
    return np.c_[x[:3] - means[:, :3], 0.5 * relative.as_rotvec(), x[7:] - means[:, 7:]]


def _objective(x, means, precisions):
    errors = _errors(x, means)
    return float(np.einsum("pi,pij,pj->", errors, precisions, errors))


def _reference_minimum(means, covariances, rng, n_random):
    """Lowest J over Levenberg–Marquardt runs from every factor mean and ``n_random`` random points."""
    precisions = np.linalg.inv(covariances)
    factors = np.linalg.cholesky(precisions)

    def residuals(v, base):
        return np.einsum("pji,pj->pi", factors, _errors(_chart(base, v), means)).ravel()

    starts = list(means) + [_chart(means[rng.integers(len(means))], np.r_[rng.normal(0, 0.05, 3),
                                                                            rng.normal(0, 0.6, 3), 0.0])
                            for _ in range(n_random)]
    best = None
    for start in starts:
        point = start
        for _ in range(5):
            fit = least_squares(residuals, np.zeros(7), args=(point,), method="lm", xtol=1e-15, ftol=1e-15,
                                gtol=1e-15, x_scale="jac")
            point = _chart(point, fit.x)
            if np.linalg.norm(fit.x) < 1e-12:
                break
        value = _objective(point, means, precisions)
        if best is None or value < best[1]:
            best = (point, value)
    return best


def _cut_point(p, n, g, means, c):
    """The point with position p, extras g and the orientation half a turn about n from factor c's."""
    q = (_rotation(means[c]) * Rotation.from_rotvec(np.pi * n)).as_quat()
    return np.r_[p, q[3], q[:3], g]


def _cut_objective(v, base_n, means, precisions, c):
    """J on factor c's cut, c's error on the branch n; v = (p, w, g) with n = normalize(n₀ + B w)."""
    n = _cut_axis(base_n, v[3:5])
    errors = _errors(_cut_point(v[:3], n, v[5:], means, c), means)
    errors[c, 3:6] = 0.5 * np.pi * n
    return errors


def _cut_axis(base_n, w):
    helper = np.eye(3)[np.argmin(np.abs(base_n))]
    first = np.cross(base_n, helper)
    first /= np.linalg.norm(first)
    n = base_n + w[0] * first + w[1] * np.cross(base_n, first)
    return n / np.linalg.norm(n)


def _reference_cut_minimum(means, covariances, rng, n_random):
    """Lowest J over every factor's cut locus: Levenberg–Marquardt from ``n_random`` random axes per factor."""
    precisions = np.linalg.inv(covariances)
    factors = np.linalg.cholesky(precisions)
    best = None
    for c in range(len(means)):
        def residuals(v, base_n):
            return np.einsum("pji,pj->pi", factors, _cut_objective(v, base_n, means, precisions, c)).ravel()

        for _ in range(n_random):
            n = rng.normal(size=3)
            n /= np.linalg.norm(n)
            v = np.r_[means[c, :3], 0.0, 0.0, means[c, 7:]]
            for _ in range(8):
                fit = least_squares(residuals, v, args=(n,), method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
                moved = np.linalg.norm(fit.x[3:5])
                n, v = _cut_axis(n, fit.x[3:5]), np.r_[fit.x[:3], 0.0, 0.0, fit.x[5:]]
                if moved < 1e-12:
                    break
            value = 2 * fit.cost
            if best is None or value < best[1]:
                best = ((c, n, v), value)
    return best


def _cut_gradient(mean, means, precisions, c):
    """∇ of J on factor c's cut (c's error on the branch of ``mean``'s side) in (p, w, g) at ``mean``, by
    the Richardson-extrapolated five-point stencil (h = 4e-3, 2e-3); ``mean`` may lie within 1e-9 of the cut."""
    rotvec = (_rotation(means[c]).inv() * _rotation(mean)).as_rotvec()
    n = rotvec / np.linalg.norm(rotvec)
    v0 = np.r_[mean[:3], 0.0, 0.0, mean[7:]]

    def value(v):
        errors = _cut_objective(v, n, means, precisions, c)
        return float(np.einsum("pi,pij,pj->", errors, precisions, errors))

    gradient = np.empty(len(v0))
    for a in range(len(v0)):
        stencil = []
        for h in (4e-3, 2e-3):
            e = np.zeros(len(v0))
            e[a] = h
            f = [value(v0 + s * e) for s in (-2, -1, 1, 2)]
            stencil.append((f[0] - 8 * f[1] + 8 * f[2] - f[3]) / (12 * h))
        gradient[a] = (16 * stencil[1] - stencil[0]) / 15
    return gradient, np.pi - np.linalg.norm(rotvec)


def _chart_gradient(x, means, precisions):
    """∇ of v ↦ J(chart_x(v)) at 0 by finite differences: central with h = 1 cm in p and g, where J is
    quadratic (exact up to rounding); in v_q the five-point stencil at h = 4e-3 and 2e-3, Richardson-
    extrapolated (truncation O(h⁶))."""
    def derivative(a, h, points):
        e = np.zeros(7)
        e[a] = h
        values = [_objective(_chart(x, s * e), means, precisions) for s in points]
        return values

    gradient = np.empty(7)
    for a in range(7):
        if a in (3, 4, 5):
            stencil = []
            for h in (4e-3, 2e-3):
                v = derivative(a, h, (-2, -1, 1, 2))
                stencil.append((v[0] - 8 * v[1] + 8 * v[2] - v[3]) / (12 * h))
            gradient[a] = (16 * stencil[1] - stencil[0]) / 15
        else:
            v = derivative(a, 1e-2, (-1, 1))
            gradient[a] = (v[1] - v[0]) / 2e-2
    return gradient


def _factors_apart(angle, rng, n_factors=2):
    """Factor means whose orientations are ``angle`` rad apart (about a random axis), a few cm apart in
    position, with random correlated covariances (position std 1–4 cm, orientation 0.05–0.3 S³-rad)."""
    base = np.r_[rng.normal(0, 0.3, 3), Rotation.random(random_state=rng).as_quat()[[3, 0, 1, 2]], 0.04]
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    means = [base] + [_chart(base, np.r_[rng.normal(0, 0.03, 3), 0.5 * angle * (i / (n_factors - 1)) * axis,
                                         rng.normal(0, 0.005)]) for i in range(1, n_factors)]
    covariances = []
    for _ in range(n_factors):
        scales = np.r_[rng.uniform(0.01, 0.04, 3), rng.uniform(0.05, 0.3, 3), 0.005]
        correlation = rng.normal(size=(7, 7))
        correlation = correlation @ correlation.T + 3 * np.eye(7)
        correlation /= np.sqrt(np.outer(np.diag(correlation), np.diag(correlation)))
        covariances.append(correlation * np.outer(scales, scales))
    return np.stack(means), np.stack(covariances)


def _assert_is_the_minimum(mean, report, means, covariances, rng, n_random=6, n_cut=0):
    """J at ``mean`` within 1e-8 relative of the reference's best (off the cut loci, and with ``n_cut``
    random axes per factor on them) and a vanishing gradient: of J, or, where the report says μ̂ lies on
    factor c's cut locus, of J on that cut from the lower side of the jump (there J's own gradient does
    not vanish: the infimum is not a stationary point)."""
    precisions = np.linalg.inv(covariances)
    value = _objective(mean, means, precisions)
    _, best = _reference_minimum(means, covariances, rng, n_random)
    if n_cut:
        best = min(best, _reference_cut_minimum(means, covariances, rng, n_cut)[1])
    assert value <= best * (1 + 1e-8), (value, best)
    np.testing.assert_allclose(report.objective, value, rtol=1e-10)
    if report.on_cut:
        gradient, distance = _cut_gradient(mean, means, precisions, int(report.cut_factor))
        assert distance < 1e-9 and np.linalg.norm(gradient) < 1e-8, (distance, gradient)
        assert report.gradient_norm < 1e-8 and report.converged
        return
    assert report.cut_factor == -1
    assert np.linalg.norm(_chart_gradient(mean, means, precisions)) < 1e-8
    assert report.gradient_norm < 1e-8 and report.converged


@pytest.mark.parametrize("angle", ANGLES)
def test_product_is_the_minimum_of_j_for_factors_apart(angle):
    rng = np.random.default_rng(int(angle * 1000))
    for _ in range(4):
        means, covariances = _factors_apart(angle, rng, n_factors=int(rng.integers(2, 4)))
        mean, _, report = product_mode(means, covariances)
        _assert_is_the_minimum(mean, report, means, covariances, rng, n_cut=4)


def _broad_factors(seed):
    """Three broad random factors (the factor-order property's generator in tests/stats/test_gaussian.py)."""
    from skillseq.geometry import manifold
    from tests.conftest import random_robot_states, random_spd
    rng = np.random.default_rng(seed)
    center = random_robot_states(rng, 1)[0]
    means = manifold.exp(center, 0.4 * rng.normal(size=(3, 7)))
    return means, np.stack([random_spd(rng, 7, 0.1) for _ in range(3)])


# Seeds of _broad_factors (found by scanning seeds 0–399 with the reference) whose J has its infimum on a
# factor's cut locus, 3178 the one hypothesis found; in 137, 309, 314 and 3178 the search without the cut
# search ended off the cut, at a higher J.
ON_CUT_SEEDS = (3, 60, 137, 208, 304, 309, 314, 333, 3178)
# Seeds whose minimum is regular but within 0.1 S³-rad of a factor's cut locus.
NEAR_CUT_SEEDS = (29, 82, 118, 185, 273, 312)


@pytest.mark.parametrize("seed", ON_CUT_SEEDS + NEAR_CUT_SEEDS)
def test_product_is_the_minimum_of_j_on_and_near_the_cut(seed):
    means, covariances = _broad_factors(seed)
    rng = np.random.default_rng(seed)
    order = rng.permutation(3)          # the order property itself is tested in tests/stats/test_gaussian.py
    mean, _, report = product_mode(means[order], covariances[order])
    _assert_is_the_minimum(mean, report, means[order], covariances[order], rng, n_random=6, n_cut=6)
    assert report.on_cut == (seed in ON_CUT_SEEDS)


@pytest.mark.parametrize("seed", (56, 216))
def test_product_where_two_cuts_meet(seed):
    """Seeds of _broad_factors whose infimum lies where two factors' cut loci meet (two of 400): J there is
    at most the reference's best, on and off the cuts, but the search along one cut stops at the other's
    jump, so the report says on_cut without claiming convergence (the gradient along the curve where the
    cuts meet is not driven to zero: a limitation)."""
    means, covariances = _broad_factors(seed)
    rng = np.random.default_rng(seed)
    mean, _, report = product_mode(means, covariances)
    precisions = np.linalg.inv(covariances)
    value = _objective(mean, means, precisions)
    best = min(_reference_minimum(means, covariances, rng, 6)[1], _reference_cut_minimum(means, covariances, rng, 6)[1])
    assert value <= best * (1 + 1e-8), (value, best)
    np.testing.assert_allclose(report.objective, value, rtol=1e-10)
    angles = np.linalg.norm(_errors(mean, means)[:, 3:6], axis=-1)
    assert report.on_cut and not report.converged and np.sum(angles > np.pi / 2 - 1e-6) == 2


def test_search_without_the_cut_search_misses_the_infimum_on_the_cut():
    """Seed 3178, the case hypothesis found: the multi-start Newton search alone stops where a run crept up
    to the jump, J = 33.45 (before the grid was taken relative to the most certain factor, one order ended
    at 51.2 off the cut); the infimum, 32.77 on factor 0's cut, needs the search along the cut."""
    from skillseq.stats.product import ProductOptions
    means, covariances = _broad_factors(3178)
    _, _, alone = product_mode(means, covariances, options=ProductOptions(cut_search=False))
    mean, _, report = product_mode(means, covariances)
    _, best = _reference_cut_minimum(means, covariances, np.random.default_rng(0), 6)
    assert alone.objective > best * (1 + 1e-2) and not alone.converged
    assert report.on_cut and report.cut_factor == 0 and report.objective <= best * (1 + 1e-8) and report.converged


def test_product_covariance_is_the_inverse_of_the_moved_precisions():
    """Σ̂⁻¹ = Σ_i J_iᵀ Λ_i J_i with J_i = ∂e_i/∂v of the chart at μ̂, here by central differences."""
    rng = np.random.default_rng(7)
    for angle in ANGLES:
        means, covariances = _factors_apart(angle, rng, 3)
        mean, covariance, _ = product_mode(means, covariances)
        h = 1e-6
        jacobians = np.stack([(_errors(_chart(mean, h * e), means) - _errors(_chart(mean, -h * e), means)) / (2 * h)
                              for e in np.eye(7)], axis=-1)                          # (P, 7, 7)
        expected = np.linalg.inv(np.einsum("pki,pkl,plj->ij", jacobians, np.linalg.inv(covariances), jacobians))
        np.testing.assert_allclose(covariance, expected, rtol=1e-6, atol=1e-12 * np.abs(expected).max())


def test_moved_precisions_differ_from_the_unmoved_ones():
    """With orientations 1 rad apart the precisions must be moved to μ̂: their plain sum is far off."""
    rng = np.random.default_rng(3)
    means, covariances = _factors_apart(1.0, rng, 2)
    _, covariance, _ = product_mode(means, covariances)
    unmoved = np.linalg.inv(np.linalg.inv(covariances).sum(axis=0))
    assert np.abs(covariance - unmoved).max() > 0.05 * np.abs(unmoved).max()


def _baxter_factors(training, frames_of, k):
    """World-frame factors ``(K, 2, 8)``, ``(K, 2, 7, 7)`` of a Baxter skill learned on the demonstrations
    ``training``, with the frames of demonstration ``frames_of``."""
    import skillseq as ss
    from skillseq.stats import gaussian
    demos = baxter_demonstrations()
    model = ss.Skill.learn("valve", [demos[i] for i in training], ["valve", "target"], k, seed=0).model
    poses = model.frame_pose_array({"valve": demos[frames_of].objects["valve"][0],
                                    "target": demos[frames_of].objects["target"][0]})
    return gaussian.transform(model.factor_means, model.factor_covariances, poses[model.factor_frames])


@pytest.fixture(scope="module")
def baxter_factors():
    """Leave-one-out folds at K = 8 and 12 (frames of the held-out demonstration), and the case that
    showed the bug: K = 12 learned on demonstrations 0–3, frames of demonstration 7, whose initial
    component's factors are 2.9 rad apart."""
    return [_baxter_factors([i for i in range(8) if i != held], held, k) for held, k in ((0, 12), (5, 8), (4, 12))] \
        + [_baxter_factors(range(4), 7, 12)]


def _single(report, k):
    return type(report)(**{name: getattr(report, name)[k] for name in type(report).__dataclass_fields__})


def test_product_is_the_minimum_of_j_on_the_baxter_components(baxter_factors):
    rng = np.random.default_rng(0)
    for means, covariances in baxter_factors:
        mean, _, report = product_mode(means, covariances)
        for k in range(len(means)):
            _assert_is_the_minimum(mean[k], _single(report, k), means[k], covariances[k], rng, n_random=2, n_cut=1)


def test_global_search_finds_the_minimum_no_factor_mean_leads_to(baxter_factors):
    """The initial component of the last case: from either factor's mean Newton ends next to a jump of J
    (J ≈ 454 and 612; the cut search lowers that to 84.4 on factor 0's cut); the global search finds
    J = 44.68 (the reference's best, 50 starts)."""
    means, covariances = baxter_factors[-1][0][0], baxter_factors[-1][1][0]
    _, _, local = product_mode(means, covariances, options=ProductOptions(search_angle=np.inf, cut_search=False))
    _, _, cut_only = product_mode(means, covariances, options=ProductOptions(search_angle=np.inf))
    mean, _, report = product_mode(means, covariances)
    _, best = _reference_minimum(means, covariances, np.random.default_rng(1), 48)
    assert local.objective > 5 * best and cut_only.objective > 1.5 * best
    assert report.start >= 2 and report.objective <= best * (1 + 1e-8) and report.converged


def test_report_of_single_factors_and_masks():
    rng = np.random.default_rng(1)
    means, covariances = _factors_apart(0.6, rng, 3)
    batch_means = np.stack([means, means])
    batch_covariances = np.stack([covariances, covariances])
    mask = np.array([[True, False, False], [True, True, False]])
    mean, covariance, report = product_mode(batch_means, batch_covariances, mask)
    np.testing.assert_array_equal(mean[0], means[0])
    np.testing.assert_array_equal(covariance[0], covariances[0])
    assert report.iterations[0] == 0 and report.converged[0] and report.objective[0] == 0 and not report.on_cut[0]
    pair_mean, pair_covariance = gaussian_product(means[:2], covariances[:2])
    np.testing.assert_allclose(mean[1], pair_mean, atol=1e-12)
    np.testing.assert_allclose(covariance[1], pair_covariance, atol=1e-12)
    assert report.iterations[1] >= 1 and report.start[1] in (0, 1)


def test_unconverged_products_are_reported_and_warned():
    rng = np.random.default_rng(2)
    means, covariances = _factors_apart(2.0, rng, 3)
    with pytest.warns(RuntimeWarning, match="did not converge in 1 iterations"):
        _, _, report = product_mode(means, covariances, options=ProductOptions(max_iterations=1))
    assert not report.converged and report.gradient_norm > 1e-10 and report.iterations == 1


@pytest.mark.parametrize("bad", [{"max_iterations": 0}, {"gradient_tolerance": 0.0}, {"gradient_tolerance": -1.0},
                                 {"search_angle": -0.1}, {"search_angle": float("nan")}])
def test_bad_options_are_refused(bad):
    with pytest.raises(InvalidInput, match="ProductOptions"):
        ProductOptions(**bad)
