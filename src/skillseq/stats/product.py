"""Product of Gaussians on R³ × S³ × Rᵐ: the paper's eq. (1) on the manifold (docs/theory.md §5).

The product of the factors ``N_M(x | μ_i, Σ_i)`` (already in the world frame) has, up to a constant,
the negative log-density ``½ J(x)`` with

    J(x) = Σ_i e_iᵀ Λ_i e_i,   e_i = Log_{μ_i}(x),   Λ_i = Σ_i⁻¹.

The product's mean is the mode ``μ̂ = argmin J`` and its covariance the inverse of the precisions
moved to the tangent space at μ̂:

    Σ̂ = (Σ_i D_iᵀ Λ_i D_i)⁻¹,   D_i = ∂e_i/∂δ of x ⊗ Exp(δ) = blockdiag(I₃, D(u_i), I_m),

with ``u_i`` the S³ block of ``e_i`` and ``D(u)`` :func:`skillseq.geometry.manifold.quat_log_jacobian`:
the parallel transport ``Γ_{μ_i→μ̂}`` of the S³ block times a stretch ``α/sin α`` across ``u_i``
(α = ‖u_i‖). This is the Gauss–Newton (Laplace) precision without the curvature term of the Log map,
the same simplification as the densities of :mod:`skillseq.stats.gaussian`. In Euclidean space
``D_i = I`` and both formulas are eq. (1).

J can have several local minima on S³ when the factors disagree, so the minimization starts from every
factor's mean, and, for products whose factor orientations lie more than ``search_angle`` (1 rad) apart,
also from 24 orientations spread over SO(3) (:data:`SEARCH_ORIENTATIONS`); it keeps the lowest J.
From each start it runs Newton's method on the pull-back ``f(δ) = J(Exp_μ(δ))``:

* gradient ``g = 2 Σ_i D_iᵀ Λ_i e_i``, Hessian ``H = 2 Σ_i D_iᵀ Λ_i D_i + 2 Σ_i Σ_j (Λ_i e_i)_j ∂²e_ij/∂δ²``;
  the second term lives in the S³ block only and is taken by central differences of the analytic
  first derivative (step 1e-5, error ≈ 1e-10 relative);
* where H is not positive definite the Gauss–Newton matrix (first term) is used instead;
* an Armijo backtracking line search on J along ``Exp_μ(α Δ)``;
* near the minimum, where the predicted decrease is within J's rounding, the full step when it lowers
  ‖g‖;
* until ``‖g‖ ≤ gradient_tolerance`` or neither J nor ‖g‖ can be lowered in floating point.

J jumps on a factor's cut locus (orientations half a turn from its mean) when its precision couples
orientation with position: ``Log`` switches hemisphere there and the cross terms change sign. A run that
creeps up to such a jump stops. J's infimum, the minimum of its lower envelope (on a cut the lower of
the two one-sided values), can lie on a cut: the density then has no maximum, only a supremum
approached from the lower side. So where a cut may hold a lower J than the runs found (a lower bound
says), the search also minimizes J over that cut, with n over the whole sphere covering both sides
(:mod:`skillseq.stats.product_cut`); where that is lower, μ̂ is returned ``1e-10`` S³-rad onto the
lower side and the report says ``on_cut`` (``cut_factor``, and the gradient along the cut). The
starts, the cut search's grid (in each factor's frame) and the final comparison by J do not depend on
the order of the factors.

Batched: all components and all starts iterate together; runs that converge or meet another run of
the same product drop out.

Why one file of more than 400 lines: it is one algorithm, the multi-start Newton search for the mode of eq. (1)
with its options and report, and about 60 of its lines are the maths above; the compiled form lives in
:mod:`skillseq.stats.product_kernel`.
"""

from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass

import numpy as np

from skillseq.errors import InvalidInput
from skillseq.geometry import manifold, quaternion
from skillseq.geometry.manifold import ORIENTATION, TANGENT_ORIENTATION
from skillseq.stats import product_cut
from skillseq.stats.gaussian import precision

_CURVATURE_STEP = 1e-5
"""Central-difference step (S³-rad) for the curvature term of the Hessian: ≈ ε^(1/3)."""

_ARMIJO = 1e-4
_CUT_DISTANCE = 1e-2
"""S³-rad from a factor's cut locus (half a turn away) within which a stalling run is stopped."""
_MERGE_SCALE = 1e2
"""Runs of one product whose points agree after rounding to 1/_MERGE_SCALE (m, quaternion entries) merge."""
_ROUNDING = 64
"""Safety factor on the estimate of J's rounding error (see :func:`_minimize`)."""
_MAX_HALVINGS = 20
_SIDE = 1e-10
"""S³-rad from a cut locus at which a mode there is returned, on the lower side of J's jump: far above the
rounding of the relative rotation's scalar part (≈1e-16), J within ``1e-10 ‖∇J‖`` of its limit."""
_INWARD = 5e-2
"""S³-rad into the lower side from which a run starts where J falls away from the cut (beyond _CUT_DISTANCE)."""


@dataclass(frozen=True)
class ProductOptions:
    """Stopping rule of the mode search.

    Attributes:
        max_iterations: Newton iterations per start.
        gradient_tolerance: stop when ``‖∇J‖`` (tangent coordinates at μ, units of J per metre or
            S³-radian) is at most this.
        search_angle: products whose factor orientations are more than this many radians apart (largest
            pairwise rotation angle) are also started from the 24 orientations of
            :data:`SEARCH_ORIENTATIONS`; 0 searches always, ``inf`` never.
        cut_search: also search the factors' cut loci where J's lower bound there is below the J found
            (:mod:`skillseq.stats.product_cut`); False gives the search without it (for comparison).
    """

    max_iterations: int = 50
    gradient_tolerance: float = 1e-10
    search_angle: float = 1.0
    cut_search: bool = True

    def __post_init__(self) -> None:
        if not self.search_angle >= 0:
            raise InvalidInput(f"ProductOptions.search_angle: must be a non-negative angle, got {self.search_angle}")
        if int(self.max_iterations) < 1:
            raise InvalidInput(f"ProductOptions.max_iterations: must be at least 1, got {self.max_iterations}")
        if not self.gradient_tolerance > 0:
            raise InvalidInput(f"ProductOptions.gradient_tolerance: must be positive, got {self.gradient_tolerance}")


@dataclass(frozen=True)
class ProductReport:
    """How the mode search ended, per product ``(K,)`` (scalars for a single product).

    Attributes:
        objective: ``J(μ̂)``.
        gradient_norm: ``‖∇J(μ̂)‖`` in tangent coordinates at μ̂; on a cut locus the norm of the gradient
            of J along the cut (J's own does not vanish there).
        iterations: Newton iterations of the kept run.
        converged: gradient within tolerance, or neither J nor ‖g‖ can be lowered in floating point; on
            a cut locus: the gradient along it within tolerance and J rising into the lower side.
        on_cut: the lowest J found lies next to a jump of J on a factor's cut locus (see the module
            docstring): the density has no maximum there, only a supremum.
        start: what started the kept run: a factor slot (< P, its mean), P + i for the i-th orientation
            of the global search (:data:`SEARCH_ORIENTATIONS`), or −1 for the search on a cut locus.
        cut_factor: the factor slot on whose cut locus μ̂ lies (−1 for none).
    """

    objective: np.ndarray
    gradient_norm: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray
    on_cut: np.ndarray
    start: np.ndarray
    cut_factor: np.ndarray


def gaussian_product(means: np.ndarray, covariances: np.ndarray, mask: np.ndarray | None = None,
                     options: ProductOptions = ProductOptions(), precisions: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Products of P factors for K Gaussians at once (eq. (1)); see :func:`product_mode`.

    Returns:
        ``(μ̂ (K, n), Σ̂ (K, d, d))`` (or ``(n,)``, ``(d, d)`` for a single product).
    """
    mean, covariance, _ = product_mode(means, covariances, mask, options, precisions)
    return mean, covariance


def product_mode(means: np.ndarray, covariances: np.ndarray, mask: np.ndarray | None = None,
                 options: ProductOptions = ProductOptions(), precisions: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, ProductReport]:
    """Mode and covariance of the products of P factors for K Gaussians at once, with a report; by the
    compiled kernel (:mod:`skillseq.stats.product_kernel`), the search of :func:`product_mode_reference`
    run per component and start.

    Args:
        means: ``(K, P, n)`` world-frame factor means (or ``(P, n)`` for a single product).
        covariances: ``(K, P, d, d)`` (or ``(P, d, d)``).
        mask: ``(K, P)`` bool, which factors take part (default all); padding factors are ignored.
        options: stopping rule and global search.
        precisions: the factors' ``Σ⁻¹`` ``(K, P, d, d)`` when known (e.g. rotated from a model's cached
            local ones), else computed.
    Returns:
        ``μ̂ (K, n)``, ``Σ̂ (K, d, d)`` and a :class:`ProductReport`. A single factor is returned exactly.
        A RuntimeWarning names the products that did not converge (other than ``on_cut``).
    """
    from skillseq.stats import product_kernel

    means, covariances, mask, precisions, single = _prepared(means, covariances, mask, precisions)
    wide = _wide(means, mask, options)
    reference = np.zeros(len(means), dtype=np.int64)          # only the wide products use it
    if wide.any():
        reference[wide] = _reference_factor(covariances[wide], mask[wide])
    mean, covariance, *fields = product_kernel.modes(
        np.ascontiguousarray(means), np.ascontiguousarray(precisions), np.ascontiguousarray(mask), wide,
        reference, SEARCH_ORIENTATIONS, int(options.max_iterations), float(options.gradient_tolerance))
    report = ProductReport(*fields, cut_factor=np.full(len(mean), -1))
    mean, covariance, report = _cut_searched(mean, covariance, report, means, covariances, precisions, mask, options,
                                             True)
    return _finished(mean, covariance, report, covariances, mask, single, options)


def product_mode_reference(means: np.ndarray, covariances: np.ndarray, mask: np.ndarray | None = None,
                           options: ProductOptions = ProductOptions(), precisions: np.ndarray | None = None
                           ) -> tuple[np.ndarray, np.ndarray, ProductReport]:
    """:func:`product_mode` in plain numpy, all runs batched (the reference of the compiled kernel; runs of
    one product that meet are merged)."""
    means, covariances, mask, precisions, single = _prepared(means, covariances, mask, precisions)
    n_products = len(means)
    alone = mask.sum(axis=1) == 1
    first_factor = np.argmax(mask, axis=1)
    mean = means[np.arange(n_products), first_factor].copy()
    covariance = np.zeros_like(covariances[:, 0])
    fields = {"objective": np.zeros(n_products), "gradient_norm": np.zeros(n_products),
              "iterations": np.zeros(n_products, int), "converged": np.ones(n_products, bool),
              "on_cut": np.zeros(n_products, bool), "start": first_factor, "cut_factor": np.full(n_products, -1)}
    if not alone.all():
        starts, product_of_row, start_of_row = _starts(means, precisions, covariances, mask, alone,
                                                          _wide(means, mask, options))
        runs = _minimize(starts, means[product_of_row], precisions[product_of_row], product_of_row, options)
        # Keep the lowest J of each product's runs (ties: the first run).
        order = np.lexsort((np.arange(len(runs.objective)), runs.objective, product_of_row))
        first = np.r_[True, product_of_row[order][1:] != product_of_row[order][:-1]]
        chosen = order[first]                     # one run per product with ≥ 2 factors, ascending
        mean[~alone] = runs.point[chosen]
        gauss_newton = _derivatives(runs.point[chosen], means[~alone], precisions[~alone], curvature=False)[2]
        inverse = np.linalg.inv(0.5 * gauss_newton)
        covariance[~alone] = 0.5 * (inverse + np.swapaxes(inverse, -1, -2))
        fields["start"][~alone] = start_of_row[chosen]
        for name in ("objective", "gradient_norm", "iterations", "converged", "on_cut"):
            fields[name][~alone] = getattr(runs, name)[chosen]
    mean, covariance, report = _cut_searched(mean, covariance, ProductReport(**fields), means, covariances,
                                             precisions, mask, options, False)
    return _finished(mean, covariance, report, covariances, mask, single, options)


def _other_cuts(point: np.ndarray, means: np.ndarray, mask: np.ndarray, cut: np.ndarray) -> np.ndarray:
    """``(R, 3)`` the sum of the principal directions n_j (body coordinates) of the other factors on whose
    cut locus the points ``(R, n)`` lie too (within 1e-6 S³-rad), zero where none: F_c took their principal
    branch there, which a move along ``−n_j`` keeps (where two cuts meet)."""
    relative = quaternion.multiply(quaternion.conjugate(means[..., ORIENTATION]), point[:, None, ORIENTATION])
    relative = relative * np.where(relative[..., :1] < 0, -1.0, 1.0)
    length = np.linalg.norm(relative[..., 1:], axis=-1, keepdims=True)
    also = mask & (relative[..., 0] < 1e-6)
    also[np.arange(len(cut)), cut] = False
    return np.where(also[..., None], relative[..., 1:] / np.maximum(length, 1e-300), 0.0).sum(axis=1)


def _cut_searched(mean, covariance, report, means, covariances, precisions, mask, options, compiled):
    """The search on the factors' cut loci (:mod:`skillseq.stats.product_cut`) for the products where a cut
    may hold a lower J than the search found; where one does, μ̂ moves there (just onto the lower side of
    the jump, ``_SIDE`` from it) and the report says ``on_cut``. Where J also falls from there into that
    side, a Newton run from ``_INWARD`` inside the side is kept if it ends lower."""
    several = mask.sum(axis=1) > 1
    if not options.cut_search or not several.any():
        return mean, covariance, report
    if compiled:
        from skillseq.stats import product_cut_kernel
        candidate = product_cut_kernel.cut_candidates(means, covariances, mask, report.objective)
    else:
        bounds = product_cut.cut_bounds(means, covariances, mask)
        # Without a coupling of orientation and the rest a factor's term is even in its S³ error, so J has
        # no jump on its cut, only a ridge (J falls off it on at least one side): no mode lies there.
        rest = np.r_[0:3, 6:covariances.shape[-1]]
        coupled = (covariances[..., rest, :][..., :, TANGENT_ORIENTATION] != 0).any(axis=(-1, -2))
        candidate = several[:, None] & coupled & (bounds < report.objective[:, None])
    if not candidate.any():
        return mean, covariance, report
    product_of_row, cut = np.nonzero(candidate)
    found = product_cut.cut_minima(means[product_of_row], precisions[product_of_row], cut,
                                   mean[product_of_row, ORIENTATION], int(options.max_iterations),
                                   float(options.gradient_tolerance), compiled, report.objective[product_of_row])
    order = np.lexsort((cut, found.objective, product_of_row))              # ties (measure zero): lower slot
    first = np.r_[True, product_of_row[order][1:] != product_of_row[order][:-1]]
    chosen = order[first]
    chosen = chosen[found.objective[chosen] < report.objective[product_of_row[chosen]]]
    if chosen.size == 0:
        return mean, covariance, report
    tangent = np.zeros((len(chosen), precisions.shape[-1]))
    tangent[:, TANGENT_ORIENTATION] = -(found.direction[chosen] + _other_cuts(found.point[chosen],
                                                                             means[product_of_row[chosen]],
                                                                             mask[product_of_row[chosen]],
                                                                             cut[chosen]))
    point = manifold.exp(found.point[chosen], _SIDE * tangent)
    objective = product_objective(point, means[product_of_row[chosen]], precisions[product_of_row[chosen]])
    # Keep only what lowers J itself at the returned point (a guard: where cuts meet the sides may not
    # all be reachable at once).
    lower = objective < report.objective[product_of_row[chosen]]
    chosen, point, objective, tangent = chosen[lower], point[lower], objective[lower], tangent[lower]
    if chosen.size == 0:
        return mean, covariance, report
    products = product_of_row[chosen]
    fields = {name: getattr(report, name).copy() for name in ProductReport.__dataclass_fields__}
    fields["objective"][products], fields["gradient_norm"][products] = objective, found.gradient_norm[chosen]
    fields["iterations"][products], fields["on_cut"][products] = found.iterations[chosen], True
    # A KKT point of J's lower envelope only if J rises into the lower side.
    fields["converged"][products] = found.converged[chosen] & (found.inward_slope[chosen] >= 0)
    fields["start"][products], fields["cut_factor"][products] = -1, cut[chosen]
    mean, covariance = mean.copy(), covariance.copy()
    mean[products] = point
    falling = np.flatnonzero(found.inward_slope[chosen] < 0)
    if falling.size:
        inside = manifold.exp(found.point[chosen[falling]], _INWARD * tangent[falling])
        runs = _minimize(inside, means[products[falling]], precisions[products[falling]], np.arange(len(falling)),
                         options)
        lower = np.flatnonzero(runs.objective < objective[falling])
        rows = products[falling[lower]]
        mean[rows] = runs.point[lower]
        for name in ("objective", "gradient_norm", "iterations", "converged", "on_cut"):
            fields[name][rows] = getattr(runs, name)[lower]
        fields["start"][rows], fields["cut_factor"][rows] = -1, -1
    gauss_newton = _derivatives(mean[products], means[products], precisions[products], curvature=False)[2]
    inverse = np.linalg.inv(0.5 * gauss_newton)
    covariance[products] = 0.5 * (inverse + np.swapaxes(inverse, -1, -2))
    return mean, covariance, ProductReport(**fields)


def _prepared(means, covariances, mask, precisions):
    """Inputs as float arrays with a leading product axis, the mask, padded precisions and ``single``."""
    means = np.asarray(means, dtype=float)
    covariances = np.asarray(covariances, dtype=float)
    single = means.ndim == 2
    if single:
        means, covariances = means[None], covariances[None]
        precisions = None if precisions is None else np.asarray(precisions, dtype=float)[None]
    mask = np.ones(means.shape[:2], bool) if mask is None else np.asarray(mask, bool)
    used = mask[..., None, None]
    if precisions is None:
        precisions = precision(np.where(used, covariances, np.eye(covariances.shape[-1])))
    precisions = np.where(used, precisions, 0.0)
    return means, covariances, mask, precisions, single


def _finished(mean, covariance, report, covariances, mask, single, options):
    """Single factors' covariances copied exactly, the warning, and the single-product shapes."""
    alone = mask.sum(axis=1) == 1
    first_factor = np.argmax(mask, axis=1)
    covariance[alone] = covariances[alone, first_factor[alone]]
    failed = np.flatnonzero(~report.converged & ~report.on_cut)
    if failed.size:
        warnings.warn(f"Gaussian product did not converge in {options.max_iterations} iterations for "
                      f"{len(failed)} of {len(mean)} products (components {failed[:10].tolist()}, "
                      f"largest gradient norm {report.gradient_norm[failed].max():.1e})",
                      RuntimeWarning, stacklevel=3)
    if single:
        return mean[0], covariance[0], ProductReport(**{name: getattr(report, name)[0] for name in
                                                        ProductReport.__dataclass_fields__})
    return mean, covariance, report


def _wide(means: np.ndarray, mask: np.ndarray, options: ProductOptions) -> np.ndarray:
    """``(K,)`` bool: products whose factor orientations lie more than ``options.search_angle`` apart
    (largest pairwise rotation angle) and so are also started from :data:`SEARCH_ORIENTATIONS`."""
    orientations = means[..., ORIENTATION]
    agreement = np.abs(np.einsum("kpi,kqi->kpq", orientations, orientations))
    both = mask[:, :, None] & mask[:, None, :]
    spread = 2 * np.arccos(np.clip(np.where(both, agreement, 1.0).min(axis=(1, 2)), 0.0, 1.0))
    return (mask.sum(axis=1) > 1) & (spread > options.search_angle)


def product_objective(point: np.ndarray, means: np.ndarray, precisions: np.ndarray) -> np.ndarray:
    """``J(x) = Σ_i Log_{μ_i}(x)ᵀ Λ_i Log_{μ_i}(x)`` for points ``(R, n)``, factors ``(R, P, n)``,
    precisions ``(R, P, d, d)`` (zero for padding) → ``(R,)``."""
    errors = manifold.log(means, point[:, None, :])
    return np.einsum("rpi,rpij,rpj->r", errors, precisions, errors)


def _octahedral_rotations() -> np.ndarray:
    """The 24 rotations of the cube as unit quaternions ``(24, 4)``, one of each ±q pair: the binary
    octahedral group, i.e. the permutations and sign changes of (1, 0, 0, 0), ½(1, 1, 1, 1) and
    (1, 1, 0, 0)/√2."""
    patterns = [(1.0, 0.0, 0.0, 0.0), (0.5, 0.5, 0.5, 0.5), (0.5**0.5, 0.5**0.5, 0.0, 0.0)]
    candidates = {tuple(np.multiply(signs, order)) for pattern in patterns
                  for order in itertools.permutations(pattern) for signs in itertools.product((1.0, -1.0), repeat=4)}
    kept: list[np.ndarray] = []
    for q in sorted(candidates, reverse=True):
        if not any(abs(abs(np.dot(q, other)) - 1) < 1e-9 for other in kept):
            kept.append(np.array(q))
    return np.array(kept)


SEARCH_ORIENTATIONS = _octahedral_rotations()
"""Orientations (relative to the most certain factor's) of the global search: every rotation is within 63° of
one of them."""


def _reference_factor(covariances: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``(K,)`` the slot of each product's most certain factor (smallest ``log det Σ``; exact ties: the
    lower slot), whose orientation the global search's grid is relative to: chosen by the factors
    themselves, not by their order."""
    used = mask[..., None, None]
    log_det = np.linalg.slogdet(np.where(used, covariances, np.eye(covariances.shape[-1])))[1]
    return np.argmin(np.where(mask, log_det, np.inf), axis=1)


def _starts(means: np.ndarray, precisions: np.ndarray, covariances: np.ndarray, mask: np.ndarray,
            alone: np.ndarray, wide: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Start points ``(R, n)``, their product ``(R,)`` and start label ``(R,)`` (see :class:`ProductReport`).

    Every factor's mean starts a run; the ``wide (K,)`` products are also started from the orientations
    ``q_r ⊗ g``, g in :data:`SEARCH_ORIENTATIONS` (q_r the most certain factor's), each with its best position and
    extra coordinates (:func:`_best_rest`), because their J can have minima far from every factor's mean.
    """
    n_products, n_factors, _ = means.shape
    rows = np.flatnonzero((mask & ~alone[:, None]).ravel())
    product_of_row, start_of_row = np.divmod(rows, n_factors)
    starts = means[product_of_row, start_of_row]
    wide = np.flatnonzero(wide)
    if wide.size == 0:
        return starts, product_of_row, start_of_row
    first = _reference_factor(covariances[wide], mask[wide])
    n_grid = len(SEARCH_ORIENTATIONS)
    grid = quaternion.multiply(means[wide, first][:, None, ORIENTATION], SEARCH_ORIENTATIONS[None])  # (W, G, 4)
    products = np.repeat(wide, n_grid)
    grid_starts = _best_rest(grid.reshape(-1, 4), means[products], precisions[products])
    return (np.concatenate([starts, grid_starts]), np.concatenate([product_of_row, products]),
            np.concatenate([start_of_row, n_factors + np.tile(np.arange(n_grid), len(wide))]))


def _best_rest(orientation: np.ndarray, means: np.ndarray, precisions: np.ndarray) -> np.ndarray:
    """Points ``(R, n)`` with the given orientations ``(R, 4)`` and the position and extra coordinates
    that minimize J for them (:func:`skillseq.stats.product_cut.best_rest`)."""
    residual = manifold.quat_log(quaternion.multiply(quaternion.conjugate(means[..., ORIENTATION]),
                                                     orientation[:, None, :]))                # (R, P, 3)
    return product_cut.best_rest(orientation, residual, means, precisions)


@dataclass
class _Runs:
    """Per-run results of :func:`_minimize` ``(R, ...)``; the fields of :class:`ProductReport` plus the point."""

    point: np.ndarray
    objective: np.ndarray
    gradient_norm: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray
    on_cut: np.ndarray


def _minimize(point: np.ndarray, means: np.ndarray, precisions: np.ndarray, group: np.ndarray,
              options: ProductOptions) -> _Runs:
    """Newton with Armijo backtracking from every ``point (R, n)`` (module docstring).

    ``group (R,)`` names the product of each run: runs of one product that meet are merged (J = inf for
    the dropped one, so it is never kept)."""
    count = len(point)
    runs = _Runs(point.copy(), product_objective(point, means, precisions), np.full(count, np.inf),
                 np.zeros(count, int), np.zeros(count, bool), np.zeros(count, bool))
    active = np.ones(count, bool)
    eps = np.finfo(float).eps
    for _ in range(options.max_iterations + 1):
        rows = np.flatnonzero(active)
        if rows.size == 0:
            break
        gradient, hessian, gauss_newton, pull = _derivatives(runs.point[rows], means[rows], precisions[rows])
        runs.gradient_norm[rows] = np.linalg.norm(gradient, axis=-1)
        done = runs.gradient_norm[rows] <= options.gradient_tolerance
        runs.converged[rows[done]] = True
        keep = ~done & (runs.iterations[rows] < options.max_iterations)
        active[rows[~keep]] = False
        rows, gradient, hessian, gauss_newton, pull = rows[keep], gradient[keep], hessian[keep], gauss_newton[keep], pull[keep]
        if rows.size == 0:
            break
        here, objective = runs.point[rows], runs.objective[rows]
        # Newton where the Hessian is positive definite, Gauss–Newton (always positive definite) elsewhere.
        definite = np.linalg.eigvalsh(hessian)[:, 0] > 0
        step = -np.linalg.solve(np.where(definite[:, None, None], hessian, gauss_newton), gradient[..., None])[..., 0]
        # Where the predicted decrease −gᵀΔ is within J's rounding a line search on J sees only noise:
        # there the full step is taken if it lowers ‖g‖ and leaves J within that rounding. J's rounding:
        # ε J from the sums, and ε (1 + ‖x‖∞) in every residual e_i times its pull ‖Λ_i e_i‖.
        slope = np.einsum("ri,ri->r", gradient, step)
        rounding = _ROUNDING * eps * (objective + pull * (1.0 + np.abs(here).max(axis=-1)))
        fine = -slope <= rounding
        moved, value = here.copy(), objective.copy()
        lowered, cut = np.zeros(len(rows), bool), np.zeros(len(rows), bool)
        search = np.flatnonzero(~fine)
        if search.size:
            moved[search], value[search], scale = _line_search(here[search], step[search], objective[search],
                                                               slope[search], means[rows[search]],
                                                               precisions[rows[search]])
            lowered[search] = scale > 0
            # A run creeping up to a jump of J (ten or more halvings, a factor's cut locus within
            # _CUT_DISTANCE) stops there.
            short = search[scale < 2.0**-10]
            if short.size:
                angles = np.linalg.norm(manifold.log(means[rows[short]], moved[short][:, None])[..., TANGENT_ORIENTATION],
                                        axis=-1)
                used = precisions[rows[short]].any(axis=(-1, -2))
                cut[short] = (used & (angles > np.pi / 2 - _CUT_DISTANCE)).any(axis=-1)
        full = np.flatnonzero(fine)
        if full.size:
            trial = manifold.exp(here[full], step[full])
            trial_value = product_objective(trial, means[rows[full]], precisions[rows[full]])
            trial_gradient = _derivatives(trial, means[rows[full]], precisions[rows[full]], curvature=False)[0]
            accept = ((np.linalg.norm(trial_gradient, axis=-1) < runs.gradient_norm[rows[full]])
                      & (trial_value <= objective[full] + rounding[full]))
            moved[full[accept]], value[full[accept]] = trial[accept], trial_value[accept]
            lowered[full[accept]] = True
        runs.point[rows], runs.objective[rows] = moved, value
        runs.iterations[rows] += 1
        # A full step within J's rounding that does not lower ‖g‖: stationary to floating-point precision.
        # A line search that finds no lower J elsewhere, or a jump of J: stalled, not converged.
        runs.converged[rows[~lowered & fine]] = True
        runs.on_cut[rows[cut]] = True
        active[rows[~lowered | cut]] = False
        _merge_duplicates(runs.point, runs.objective, active, group)
    last = np.flatnonzero(~runs.converged & np.isfinite(runs.objective))
    if last.size:
        gradient = _derivatives(runs.point[last], means[last], precisions[last], curvature=False)[0]
        runs.gradient_norm[last] = np.linalg.norm(gradient, axis=-1)
        runs.converged[last] = runs.gradient_norm[last] <= options.gradient_tolerance
    return runs


def _merge_duplicates(point: np.ndarray, objective: np.ndarray, active: np.ndarray, group: np.ndarray) -> None:
    """Stop the active runs that sit within ~1e-3 (m, S³-rad) of a lower-J run of the same product: they
    are in its basin. The dropped runs get J = inf so that they are never kept."""
    rows = np.flatnonzero(active)
    if rows.size < 2:
        return
    canonical = point[rows].copy()
    canonical[:, ORIENTATION] *= np.where(canonical[:, 3:4] < 0, -1.0, 1.0)      # q and −q alike
    keys = np.column_stack([group[rows], np.round(canonical * _MERGE_SCALE)])
    order = np.lexsort((objective[rows], *keys.T[::-1]))
    same = np.r_[False, (keys[order][1:] == keys[order][:-1]).all(axis=1)]
    dropped = rows[order[same]]
    active[dropped] = False
    objective[dropped] = np.inf


def _line_search(point: np.ndarray, step: np.ndarray, objective: np.ndarray, slope: np.ndarray,
                 means: np.ndarray, precisions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``Exp_μ(α Δ)`` with the largest α ∈ {1, ½, ¼, …, 2⁻¹⁹} meeting Armijo's condition
    ``J(Exp_μ(αΔ)) ≤ J(μ) + 1e-4 α gᵀΔ``; rows where none does take the largest α that lowers J at all.

    α = 1 is tried first; the rows it fails try all the others in one batch. Returns the new points,
    their J and the accepted α (0 where J was not lowered).
    """
    trial = manifold.exp(point, step)
    value = product_objective(trial, means, precisions)
    accepted = np.where(value <= objective + _ARMIJO * slope, 1.0, 0.0)
    result = np.where(accepted[:, None] > 0, trial, point)
    value = np.where(accepted > 0, value, objective)
    rows = np.flatnonzero(accepted == 0)
    if rows.size:
        scales = 0.5 ** np.arange(1, _MAX_HALVINGS)                                          # (S,)
        trials = manifold.exp(point[rows, None], scales[None, :, None] * step[rows, None])   # (r, S, n)
        count = len(scales)
        values = product_objective(trials.reshape(-1, point.shape[-1]), np.repeat(means[rows], count, axis=0),
                                   np.repeat(precisions[rows], count, axis=0)).reshape(len(rows), count)
        sufficient = values <= objective[rows, None] + _ARMIJO * scales[None] * slope[rows, None]
        # Without a sufficient decrease (lost in rounding, or a jump of J ahead) take any decrease.
        usable = np.where(sufficient.any(axis=1, keepdims=True), sufficient, values < objective[rows, None])
        found = usable.any(axis=1)
        pick = np.argmax(usable, axis=1)
        hit = rows[found]
        result[hit] = trials[found, pick[found]]
        value[hit] = values[found, pick[found]]
        accepted[hit] = scales[pick[found]]
    return result, value, accepted


def _derivatives(point: np.ndarray, means: np.ndarray, precisions: np.ndarray,
                 curvature: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Gradient ``(R, d)``, Hessian ``(R, d, d)`` and Gauss–Newton matrix ``(R, d, d)`` of
    ``f(δ) = J(Exp_x(δ))`` at δ = 0 (see the module docstring), and the factors' total pull
    ``Σ_i ‖Λ_i e_i‖`` ``(R,)``; the Hessian equals the Gauss–Newton matrix when ``curvature`` is False."""
    errors = manifold.log(means, point[:, None, :])                                     # (R, P, d)
    d = errors.shape[-1]
    jacobian = np.broadcast_to(np.eye(d), errors.shape + (d,)).copy()                    # (R, P, d, d)
    jacobian[..., TANGENT_ORIENTATION, TANGENT_ORIENTATION] = manifold.quat_log_jacobian(
        errors[..., TANGENT_ORIENTATION])
    weighted = (precisions @ errors[..., None])[..., 0]                                  # Λ_i e_i
    transposed = np.swapaxes(jacobian, -1, -2)
    gradient = 2.0 * (transposed @ weighted[..., None]).sum(axis=1)[..., 0]
    gauss_newton = 2.0 * (transposed @ precisions @ jacobian).sum(axis=1)
    pull = np.linalg.norm(weighted, axis=-1).sum(axis=-1)
    if not curvature:
        return gradient, gauss_newton, gauss_newton, pull
    hessian = gauss_newton.copy()
    hessian[:, TANGENT_ORIENTATION, TANGENT_ORIENTATION] += _curvature_term(
        point[:, ORIENTATION], means[..., ORIENTATION], weighted[..., TANGENT_ORIENTATION])
    return gradient, hessian, gauss_newton, pull


def _curvature_term(orientation: np.ndarray, factor_orientations: np.ndarray, weighted: np.ndarray) -> np.ndarray:
    """``2 Σ_i Σ_j w_ij ∂²u_ij/∂δ²`` ``(R, 3, 3)`` with ``u_i(δ) = Log_e(q_i* ⊗ q ⊗ Exp_e(δ))`` and fixed
    ``w_i = (Λ_i e_i)`` S³ block ``(R, P, 3)``, by central differences of ``∂u_i/∂δ = D(u_i(δ)) J(δ)``."""
    relative = quaternion.multiply(quaternion.conjugate(factor_orientations), orientation[:, None, :])  # (R, P, 4)
    steps = _CURVATURE_STEP * np.concatenate([np.eye(3), -np.eye(3)])                                  # (6, 3)
    moved = quaternion.multiply(relative[:, None], manifold.quat_exp(steps)[None, :, None])            # (R, 6, P, 4)
    derivative = manifold.quat_log_jacobian(manifold.quat_log(moved)) @ manifold.quat_exp_jacobian(steps)[None, :, None]
    first = 2.0 * (np.swapaxes(derivative, -1, -2) @ weighted[:, None, :, :, None]).sum(axis=2)[..., 0]  # (R, 6, 3)
    term = np.swapaxes(first[:, :3] - first[:, 3:], 1, 2) / (2 * _CURVATURE_STEP)
    return 0.5 * (term + np.swapaxes(term, 1, 2))
