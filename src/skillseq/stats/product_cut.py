"""The lowest J of eq. (1) on a factor's cut locus: the part of the product's mode search that J's jumps
need (docs/theory.md §5; :mod:`skillseq.stats.product` runs it).

Factor c's cut locus ``C_c`` is the set of points whose orientation lies half a turn from the factor's,
``q = q_c ⊗ (0, n)`` with n a unit vector (in the factor's frame). There ``Log_{μ_c}`` is two-valued,
its S³ block ``±(π/2) n``, and J jumps between the two values where the factor's precision couples
orientation with position or extras. The infimum of J is the minimum of its lower envelope, which on
``C_c`` is the lower of the two one-sided values. Taking n over the whole sphere S² (n and −n are the same
orientation, the two sides of the jump) that lower value is

    F_c(p, n, g) = Σ_i e_iᵀ Λ_i e_i,   e_c = (p − p_c, (π/2) n, g − g_c),   e_i = Log_{μ_i}(x) (i ≠ c),

smooth on ``R³ × S² × Rᵐ`` away from the other factors' cuts. J is quadratic in the position and the
extras, so they are solved for exactly (:func:`best_rest`) and the search is over n ∈ S² only:
``ψ(t) = min_{p,g} F_c(x ⊗ Exp(B t))`` with B an orthonormal basis of the tangent plane ``n^⊥`` (body
coordinates; a move ``δ ⊥ n`` keeps ``q ⊗ Exp(δ)`` on the cut exactly). Its gradient is ``Bᵀ g_q``,
``g_q = 2 Σ_i D(u_i)ᵀ (Λ_i e_i)_q`` the S³ block of J's gradient on the chosen side (the position and
extras blocks vanish at the solved p, g); its Hessian is taken by central differences of
``∇ψ(±h b_k) = Bᵀ J(±h b_k)ᵀ g_q`` (J the right Jacobian of Exp). Newton (Hessian not positive definite:
a 0.1 rad steepest-descent step) with Armijo backtracking, from the best few of a fixed grid of 64
directions in the factor's frame and from given points, which makes the search independent of the
factors' order and commute with a common frame action.

A lower bound of ``F_c`` (:func:`cut_bounds`: each factor's S³ error there is at least its distance to the
cut) skips the cuts that cannot beat the J already found: the usual case, since a half turn from a
factor's mean is far out in the tails of all factors that agree with it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skillseq.geometry import manifold, quaternion
from skillseq.geometry.manifold import ORIENTATION, TANGENT_ORIENTATION

HALF_TURN = np.pi / 2
"""S³-radians from a factor's mean to its cut locus."""
_STEP = 1e-5
"""Central-difference step (S³-rad) of ψ's Hessian."""
_ARMIJO = 1e-4
_MAX_HALVINGS = 30
_STEEPEST = 0.1
"""Length (S³-rad) of a steepest-descent step where ψ's Hessian is not positive definite."""
_LONGEST = np.pi / 4
_ROUNDING = 64
_STARTS = 2
_HOPELESS_STEP = 1e-2
"""Newton step (S³-rad) below which a run whose model's minimum is above the J to beat stops."""
"""Grid directions (the lowest ψ) each cut's search starts from, besides the given points."""


def _fibonacci_sphere(count: int) -> np.ndarray:
    """``count`` nearly evenly spread unit vectors ``(count, 3)`` (a Fibonacci lattice)."""
    k = np.arange(count) + 0.5
    z = 1 - 2 * k / count
    azimuth = np.pi * (1 + 5**0.5) * k
    radius = np.sqrt(1 - z**2)
    return np.column_stack([radius * np.cos(azimuth), radius * np.sin(azimuth), z])


CUT_DIRECTIONS = _fibonacci_sphere(64)
"""Directions n of the cut search's grid, in the factor's frame: neighbours about 26° apart."""


def cut_bounds(means: np.ndarray, covariances: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``(K, P)`` lower bounds of J on each factor's cut locus (inf for padding).

    On the cut of factor c every factor i's S³ error is at least the distance from ``q_i`` to that great
    sphere of S³, ``π/2 − θ_ci`` (θ_ci the S³ angle between the factors; π/2 for i = c), and its term of J
    at least that squared over the largest eigenvalue of ``Σ_i``'s S³ block (the smallest of the Schur
    complement ``(Σ_i^{qq})⁻¹`` of ``Λ_i``'s S³ block: the position and extras free).
    """
    block = np.where(mask[..., None, None], covariances[..., TANGENT_ORIENTATION, TANGENT_ORIENTATION], np.eye(3))
    smallest = 1.0 / np.linalg.eigvalsh(block)[..., -1]                                               # (K, P)
    orientations = means[..., ORIENTATION]
    agreement = np.clip(np.abs(np.einsum("kci,kji->kcj", orientations, orientations)), 0.0, 1.0)
    distance = np.maximum(HALF_TURN - np.arccos(agreement), 0.0)                                       # (K, P, P)
    distance[:, np.arange(means.shape[1]), np.arange(means.shape[1])] = HALF_TURN
    bound = np.einsum("kcj,kj->kc", distance**2, np.where(mask, smallest, 0.0))
    return np.where(mask, bound, np.inf)


def best_rest(orientation: np.ndarray, residual: np.ndarray, means: np.ndarray, precisions: np.ndarray) -> np.ndarray:
    """Points ``(R, n)`` with the orientations ``(R, 4)`` and the position and extra coordinates that minimize
    J for the factors' S³ errors ``residual (R, P, 3)`` (J is quadratic in those: a weighted least squares)."""
    n, d = means.shape[-1], precisions.shape[-1]
    rest = np.r_[0:3, 6:d]                                   # tangent indices of position and extras
    block = precisions[:, :, rest][:, :, :, rest]
    cross = precisions[:, :, rest][:, :, :, TANGENT_ORIENTATION]
    values = means[..., np.r_[0:3, 7:n]]
    right = (block @ values[..., None] - cross @ residual[..., None]).sum(axis=1)[..., 0]
    solution = np.linalg.solve(block.sum(axis=1), right[..., None])[..., 0]
    return np.concatenate([solution[:, :3], orientation, solution[:, 3:]], axis=-1)


def on_cut(factor_orientation: np.ndarray, orientation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The orientations ``(R, 4)`` moved onto the cut of the factors ``(R, 4)`` (the relative rotation's
    scalar part set to 0) and the directions n ``(R, 3)`` of the branch their side of the cut has."""
    relative = quaternion.multiply(quaternion.conjugate(factor_orientation), orientation)
    relative = relative * np.where(relative[:, :1] < 0, -1.0, 1.0)          # the principal branch's side
    length = np.linalg.norm(relative[:, 1:], axis=-1, keepdims=True)
    # At the factor's own orientation every direction is as near: the grid's first.
    direction = np.where(length > 1e-12, relative[:, 1:] / np.maximum(length, 1e-300), CUT_DIRECTIONS[0])
    return quaternion.multiply(factor_orientation, np.c_[np.zeros(len(direction)), direction]), direction


@dataclass
class _Problem:
    """The rows' factors and what the solve for position and extras needs, which does not depend on the
    orientation: ``(Σ_i Λ_i^{rr})⁻¹`` ``(R, m, m)``, ``Σ_i Λ_i^{rr} μ_i^r`` ``(R, m)`` and ``Λ_i^{rq}``
    ``(R, P, m, 3)`` (r: position and extras)."""

    means: np.ndarray
    precisions: np.ndarray
    cut: np.ndarray
    factor: np.ndarray
    inverse: np.ndarray
    constant: np.ndarray
    cross: np.ndarray

    @classmethod
    def of(cls, means: np.ndarray, precisions: np.ndarray, cut: np.ndarray) -> _Problem:
        n, d = means.shape[-1], precisions.shape[-1]
        rest = np.r_[0:3, 6:d]
        block = precisions[:, :, rest][:, :, :, rest]
        constant = (block @ means[..., np.r_[0:3, 7:n], None]).sum(axis=1)[..., 0]
        return cls(means, precisions, cut, means[np.arange(len(cut)), cut, ORIENTATION],
                   np.linalg.inv(block.sum(axis=1)), constant, precisions[:, :, rest][:, :, :, TANGENT_ORIENTATION])

    def take(self, rows: np.ndarray) -> _Problem:
        return _Problem(*(getattr(self, name)[rows] for name in _Problem.__dataclass_fields__))


@dataclass
class _Terms:
    point: np.ndarray          # (R, n) on the cut, position and extras solved
    objective: np.ndarray      # (R,) F_c
    gradient: np.ndarray       # (R, 3) S³ block g_q of J's gradient on the branch n
    direction: np.ndarray      # (R, 3) n (body coordinates)
    pull: np.ndarray           # (R,) Σ_i ‖Λ_i e_i‖, for J's rounding


def _terms(orientation: np.ndarray, problem: _Problem) -> _Terms:
    """F_c and its S³ gradient at the orientations ``(R, 4)`` (on the cut of the rows' factor c)."""
    means, precisions, cut = problem.means, problem.precisions, problem.cut
    rows = np.arange(len(orientation))
    relative = quaternion.multiply(quaternion.conjugate(means[..., ORIENTATION]), orientation[:, None])   # (R, P, 4)
    residual = manifold.quat_log(relative)
    vector = relative[rows, cut, 1:]
    direction = vector / np.linalg.norm(vector, axis=-1, keepdims=True)
    residual[rows, cut] = HALF_TURN * direction
    right = problem.constant - (problem.cross @ residual[..., None]).sum(axis=1)[..., 0]
    rest = (problem.inverse @ right[..., None])[..., 0]
    point = np.concatenate([rest[:, :3], orientation, rest[:, 3:]], axis=-1)
    errors = np.concatenate([point[:, None, :3] - means[..., :3], residual, point[:, None, 7:] - means[..., 7:]],
                            axis=-1)
    weighted = (precisions @ errors[..., None])[..., 0]
    objective = np.einsum("rpi,rpi->r", errors, weighted)
    jacobian = manifold.quat_log_jacobian(residual)                                             # (R, P, 3, 3)
    gradient = 2.0 * (np.swapaxes(jacobian, -1, -2) @ weighted[..., TANGENT_ORIENTATION, None]).sum(axis=1)[..., 0]
    pull = np.linalg.norm(weighted, axis=-1).sum(axis=-1)
    return _Terms(point, objective, gradient, direction, pull)


def tangent_basis(direction: np.ndarray) -> np.ndarray:
    """``(R, 3, 2)`` orthonormal bases of the planes ⊥ n."""
    axis = np.eye(3)[np.argmin(np.abs(direction), axis=-1)]
    first = np.cross(direction, axis)
    first /= np.linalg.norm(first, axis=-1, keepdims=True)
    return np.stack([first, np.cross(direction, first)], axis=-1)


def moved_on_cut(orientation: np.ndarray, step: np.ndarray, factor_orientation: np.ndarray) -> np.ndarray:
    """``q ⊗ Exp(step)`` put back onto the cut exactly (against rounding; the step is ⊥ n)."""
    moved = quaternion.normalize(quaternion.multiply(orientation, manifold.quat_exp(step)))
    relative = quaternion.multiply(quaternion.conjugate(factor_orientation), moved)
    relative[..., 0] = 0.0
    relative /= np.linalg.norm(relative, axis=-1, keepdims=True)
    return quaternion.multiply(factor_orientation, relative)


@dataclass
class CutMinima:
    """Per row of :func:`cut_minima`: the point on the cut ``(R, n)``, ``F_c`` ``(R,)``, the norm of its
    gradient along the cut ``(R,)``, the branch direction n ``(R, 3)`` (the lower side of the jump is
    ``x ⊗ Exp(−τ n)``, τ > 0), the derivative of J into that side ``−nᵀ g_q`` ``(R,)``, Newton iterations
    and whether the gradient along the cut reached the tolerance or F_c its floating-point floor."""

    point: np.ndarray
    objective: np.ndarray
    gradient_norm: np.ndarray
    direction: np.ndarray
    inward_slope: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray


def cut_minima(means: np.ndarray, precisions: np.ndarray, cut: np.ndarray, extra: np.ndarray,
               max_iterations: int, tolerance: float, compiled: bool = True,
               ceiling: np.ndarray | None = None) -> CutMinima:
    """The lowest ``F_c`` found for each row: factors ``(R, P, n)``, precisions ``(R, P, d, d)`` (zero for
    padding), the cut factor's slot ``cut (R,)`` and one given orientation ``extra (R, 4)`` per row (moved
    onto the cut on its side) started from besides the grid (module docstring); by the compiled kernel
    (:mod:`skillseq.stats.product_cut_kernel`) or, ``compiled=False``, in plain numpy, all runs batched.

    ``ceiling (R,)`` (default inf), the J to beat: a run stops once it is close to a minimum above it
    (a positive definite Hessian, a Newton step shorter than ``_HOPELESS_STEP`` and its model's minimum
    ``F_c + ½ gᵀΔ`` above the ceiling); such a run's F_c is above the ceiling.
    """
    ceiling = np.full(len(cut), np.inf) if ceiling is None else np.asarray(ceiling, dtype=float)
    if compiled:
        from skillseq.stats import product_cut_kernel
        return CutMinima(*product_cut_kernel.cut_minima(
            np.ascontiguousarray(means), np.ascontiguousarray(precisions), np.ascontiguousarray(cut),
            np.ascontiguousarray(extra), CUT_DIRECTIONS, _STARTS, int(max_iterations), float(tolerance),
            np.ascontiguousarray(ceiling)))
    n_rows = len(cut)
    problem = _Problem.of(means, precisions, cut)
    count = len(CUT_DIRECTIONS)
    grid = quaternion.multiply(np.repeat(problem.factor, count, axis=0),
                               np.c_[np.zeros(count), CUT_DIRECTIONS][np.tile(np.arange(count), n_rows)])
    values = _terms(grid, problem.take(np.repeat(np.arange(n_rows), count))).objective.reshape(n_rows, count)
    best = np.argsort(values, axis=1, kind="stable")[:, :_STARTS]                            # (R, S)
    starts = np.concatenate([grid.reshape(n_rows, count, 4)[np.arange(n_rows)[:, None], best],
                             on_cut(problem.factor, extra)[0][:, None]], axis=1)              # (R, S + 1, 4)
    per_row = starts.shape[1]
    found = _newton(starts.reshape(-1, 4), problem.take(np.repeat(np.arange(n_rows), per_row)), max_iterations,
                    tolerance, np.repeat(ceiling, per_row))
    chosen = np.argmin(found.objective.reshape(n_rows, per_row), axis=1) + per_row * np.arange(n_rows)
    return CutMinima(**{name: getattr(found, name)[chosen] for name in CutMinima.__dataclass_fields__})


def _reduced_gradient(terms: _Terms, basis: np.ndarray, step: np.ndarray | None = None) -> np.ndarray:
    """``∇ψ`` ``(R, 2)`` in the basis ``(R, 3, 2)`` at ``x ⊗ Exp(step)`` (step ``(R, 3)``, default 0)."""
    gradient = terms.gradient
    if step is not None:
        gradient = (np.swapaxes(manifold.quat_exp_jacobian(step), -1, -2) @ gradient[..., None])[..., 0]
    return np.einsum("rka,rk->ra", basis, gradient)


def _newton(orientation: np.ndarray, problem: _Problem, max_iterations: int, tolerance: float,
            ceiling: np.ndarray) -> CutMinima:
    """Newton on ψ from every orientation ``(R, 4)`` on its cut (module docstring)."""
    n_rows = len(orientation)
    terms = _terms(orientation, problem)
    iterations = np.zeros(n_rows, int)
    converged = np.zeros(n_rows, bool)
    gradient_norm = np.full(n_rows, np.inf)
    active = np.ones(n_rows, bool)
    eps = np.finfo(float).eps
    for _ in range(max_iterations + 1):
        rows = np.flatnonzero(active)
        if rows.size == 0:
            break
        here = _subset(terms, rows)
        basis = tangent_basis(here.direction)
        gradient = _reduced_gradient(here, basis)
        gradient_norm[rows] = np.linalg.norm(gradient, axis=-1)
        done = gradient_norm[rows] <= tolerance
        converged[rows[done]] = True
        keep = ~done & (iterations[rows] < max_iterations)
        active[rows[~keep]] = False
        rows, here, basis, gradient = rows[keep], _subset(here, np.flatnonzero(keep)), basis[keep], gradient[keep]
        if rows.size == 0:
            break
        part = problem.take(rows)
        hessian = _hessian(here, basis, part)
        definite = np.linalg.eigvalsh(hessian)[:, 0] > 0
        safe = np.where(definite[:, None, None], hessian, np.eye(2))
        newton = -np.linalg.solve(safe, gradient[..., None])[..., 0]
        norm = np.linalg.norm(gradient, axis=-1, keepdims=True)
        step = np.where(definite[:, None], newton, -_STEEPEST * gradient / norm)
        length = np.linalg.norm(step, axis=-1, keepdims=True)
        step *= np.minimum(1.0, _LONGEST / np.maximum(length, 1e-300))
        slope = np.einsum("ra,ra->r", gradient, step)
        hopeless = definite & (length[:, 0] < _HOPELESS_STEP) & (here.objective + 0.5 * slope > ceiling[rows])
        active[rows[hopeless]] = False                       # near a minimum above the J to beat
        going = np.flatnonzero(~hopeless)
        rows, here, basis, gradient, step, slope = (rows[going], _subset(here, going), basis[going], gradient[going],
                                                    step[going], slope[going])
        part = part.take(going)
        rounding = _ROUNDING * eps * (here.objective + here.pull * (1.0 + np.abs(here.point).max(axis=-1)))
        tangent = np.einsum("rka,ra->rk", basis, step)                                          # (R, 3)
        trials, found = _line_search(here, tangent, slope, rounding, gradient_norm[rows], part)
        for name in _Terms.__dataclass_fields__:
            getattr(terms, name)[rows[found]] = getattr(trials, name)[found]
        iterations[rows] += 1
        converged[rows[~found & (-slope <= rounding)]] = True          # stationary to floating-point precision
        active[rows[~found]] = False
    basis = tangent_basis(terms.direction)
    gradient_norm = np.linalg.norm(_reduced_gradient(terms, basis), axis=-1)
    converged |= gradient_norm <= tolerance
    inward = -np.einsum("rk,rk->r", terms.direction, terms.gradient)
    return CutMinima(terms.point, terms.objective, gradient_norm, terms.direction, inward, iterations, converged)


def _line_search(here: _Terms, tangent, slope, rounding, gradient_norm, problem: _Problem):
    """The moved terms ``(R, ...)`` and whether each row moved: Armijo's condition along
    ``q ⊗ Exp(α tangent)``, α = 1, ½, … (the rows the full step fails try the others in one batch; without
    a sufficient decrease any decrease). Where the predicted decrease ``−slope`` is within J's ``rounding``
    a line search sees noise: there the full step is taken only if it lowers ‖∇ψ‖."""
    trials = _terms(moved_on_cut(here.point[:, ORIENTATION], tangent, problem.factor), problem)
    fine = -slope <= rounding
    lower = np.linalg.norm(_reduced_gradient(trials, tangent_basis(trials.direction)), axis=-1) < gradient_norm
    found = np.where(fine, lower & (trials.objective <= here.objective + rounding),
                     trials.objective <= here.objective + _ARMIJO * slope)
    rows = np.flatnonzero(~found & ~fine)
    if rows.size:
        scales = 0.5 ** np.arange(1, _MAX_HALVINGS)
        count = len(scales)
        expanded = np.repeat(rows, count)
        part = problem.take(expanded)
        halved = _terms(moved_on_cut(here.point[expanded, ORIENTATION],
                               (scales[None, :, None] * tangent[rows, None]).reshape(-1, 3), part.factor), part)
        values = halved.objective.reshape(len(rows), count)
        sufficient = values <= here.objective[rows, None] + _ARMIJO * scales[None] * slope[rows, None]
        usable = np.where(sufficient.any(axis=1, keepdims=True), sufficient, values < here.objective[rows, None])
        hit = usable.any(axis=1)
        pick = np.argmax(usable, axis=1) + count * np.arange(len(rows))
        for name in _Terms.__dataclass_fields__:
            getattr(trials, name)[rows[hit]] = getattr(halved, name)[pick[hit]]
        found[rows[hit]] = True
    return trials, found


def _subset(terms: _Terms, rows: np.ndarray) -> _Terms:
    return _Terms(*(getattr(terms, name)[rows] for name in _Terms.__dataclass_fields__))


def _hessian(here: _Terms, basis: np.ndarray, problem: _Problem) -> np.ndarray:
    """ψ's Hessian ``(R, 2, 2)`` by central differences of its gradient along the basis vectors."""
    n_rows = len(basis)
    steps = _STEP * np.concatenate([basis, -basis], axis=-1)                                  # (R, 3, 4)
    steps = np.swapaxes(steps, 1, 2).reshape(-1, 3)                                           # (R·4, 3)
    expanded = np.repeat(np.arange(n_rows), 4)
    part = problem.take(expanded)
    terms = _terms(moved_on_cut(here.point[expanded, ORIENTATION], steps, part.factor), part)
    gradient = _reduced_gradient(terms, basis[expanded], steps).reshape(n_rows, 4, 2)
    hessian = np.swapaxes(gradient[:, :2] - gradient[:, 2:], 1, 2) / (2 * _STEP)
    return 0.5 * (hessian + np.swapaxes(hessian, 1, 2))
