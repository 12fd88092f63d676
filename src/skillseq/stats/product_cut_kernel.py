"""The search for the lowest J on a factor's cut locus (:mod:`skillseq.stats.product_cut`, its numpy
reference and the maths) compiled with numba, one row (a product and a cut factor) at a time.

    point, objective, gradient_norm, direction, inward_slope, iterations, converged = \\
        cut_minima(means, precisions, cut, extra, directions, n_starts, max_iterations, tolerance, ceiling)

The same grid, starts, Newton iteration and line search as the reference, per row and per start, so that
each run stops on its own instead of paying numpy's per-call overhead until the slowest has converged.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from skillseq.geometry.manifold_kernel import relative_log
from skillseq.stats.product_cut import _ARMIJO, _HOPELESS_STEP, _LONGEST, _MAX_HALVINGS, _ROUNDING, _STEEPEST, _STEP
from skillseq.stats.product_cut import HALF_TURN as _HALF_TURN
from skillseq.stats.product_kernel import _exp_jacobian, _log_jacobian, _quat_multiply

_EPS = 2.220446049250313e-16


@njit(cache=True)
def _terms(q, means, precisions, c, inverse, constant, cross, point, residual, error, weighted, jacobian,
           gradient, direction, work):
    """F_c at orientation ``q`` on factor c's cut: fills ``point`` (position and extras solved),
    ``gradient`` (S³ block on the branch n) and ``direction`` (n); returns (F_c, Σ‖Λ_i e_i‖). ``work``:
    scratch (two quaternions and an m-vector)."""
    count, d = precisions.shape[0], precisions.shape[1]
    m = d - 3
    for j in range(count):
        relative_log(means[j, 3:7], q, residual[j], 0)
    relative, conjugate = work[0], work[1]
    conjugate[0] = means[c, 3]
    conjugate[1], conjugate[2], conjugate[3] = -means[c, 4], -means[c, 5], -means[c, 6]
    _quat_multiply(conjugate, q, relative)
    length = math.sqrt(relative[1] ** 2 + relative[2] ** 2 + relative[3] ** 2)
    for a in range(3):
        direction[a] = relative[1 + a] / length
        residual[c, a] = _HALF_TURN * direction[a]
    right = work[2]
    right[:] = constant
    for j in range(count):
        for a in range(m):
            for b in range(3):
                right[a] -= cross[j, a, b] * residual[j, b]
    for a in range(m):
        value = 0.0
        for b in range(m):
            value += inverse[a, b] * right[b]
        if a < 3:
            point[a] = value
        else:
            point[a + 4] = value
    point[3:7] = q
    objective, pull = 0.0, 0.0
    gradient[:] = 0.0
    for j in range(count):
        for a in range(3):
            error[a] = point[a] - means[j, a]
            error[3 + a] = residual[j, a]
        for a in range(6, d):
            error[a] = point[a + 1] - means[j, a + 1]
        size = 0.0
        for a in range(d):
            value = 0.0
            for b in range(d):
                value += precisions[j, a, b] * error[b]
            weighted[a] = value
            objective += error[a] * value
            size += value * value
        pull += math.sqrt(size)
        _log_jacobian(residual[j, 0], residual[j, 1], residual[j, 2], jacobian)
        for a in range(3):
            for b in range(3):
                gradient[a] += 2.0 * jacobian[b, a] * weighted[3 + b]
    return objective, pull


@njit(cache=True)
def _moved(q, step, factor, out, work):
    """``out = q ⊗ Exp(step)`` put back onto the cut of the factor orientation ``factor`` exactly."""
    increment, moved, conjugate, relative = work[0], work[1], work[2], work[3]
    beta = math.sqrt(step[0] ** 2 + step[1] ** 2 + step[2] ** 2)
    sinc = 1.0 if beta == 0.0 else math.sin(beta) / beta
    increment[0] = math.cos(beta)
    for a in range(3):
        increment[1 + a] = sinc * step[a]
    _quat_multiply(q, increment, moved)
    conjugate[0], conjugate[1], conjugate[2], conjugate[3] = factor[0], -factor[1], -factor[2], -factor[3]
    _quat_multiply(conjugate, moved, relative)
    relative[0] = 0.0
    length = math.sqrt(relative[1] ** 2 + relative[2] ** 2 + relative[3] ** 2)
    for a in range(1, 4):
        relative[a] /= length
    _quat_multiply(factor, relative, out)


@njit(cache=True)
def _basis(direction, basis):
    """``basis (3, 2)``: an orthonormal basis of the plane ⊥ n (as the reference's ``_basis``)."""
    axis = 0
    for a in range(1, 3):
        if abs(direction[a]) < abs(direction[axis]):
            axis = a
    # first = n × e_axis, second = n × first
    f0, f1, f2 = 0.0, 0.0, 0.0
    if axis == 0:
        f1, f2 = direction[2], -direction[1]
    elif axis == 1:
        f0, f2 = -direction[2], direction[0]
    else:
        f0, f1 = direction[1], -direction[0]
    length = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    f0, f1, f2 = f0 / length, f1 / length, f2 / length
    basis[0, 0], basis[1, 0], basis[2, 0] = f0, f1, f2
    basis[0, 1] = direction[1] * f2 - direction[2] * f1
    basis[1, 1] = direction[2] * f0 - direction[0] * f2
    basis[2, 1] = direction[0] * f1 - direction[1] * f0


@njit(cache=True)
def _reduced(gradient, basis, step, out, jacobian, moved):
    """``out (2,) = Bᵀ J(step)ᵀ g`` (J the right Jacobian of Exp; the identity for step 0); ``jacobian``
    (3, 3) and ``moved`` (3,) scratch."""
    _exp_jacobian(step[0], step[1], step[2], jacobian)
    moved[:] = 0.0
    for a in range(3):
        for b in range(3):
            moved[a] += jacobian[b, a] * gradient[b]
    for k in range(2):
        out[k] = basis[0, k] * moved[0] + basis[1, k] * moved[1] + basis[2, k] * moved[2]


@njit(cache=True)
def _run(start, means, precisions, c, inverse, constant, cross, max_iterations, tolerance, ceiling):
    """Newton on ψ from the orientation ``start`` on factor c's cut (the reference's ``_newton``, one row)."""
    count, d = precisions.shape[0], precisions.shape[1]
    n = means.shape[1]
    residual, error, weighted = np.empty((count, 3)), np.empty(d), np.empty(d)
    jacobian = np.empty((3, 3))
    point, trial_point = np.empty(n), np.empty(n)
    gradient, direction = np.empty(3), np.empty(3)
    trial_gradient, trial_direction = np.empty(3), np.empty(3)
    best_point, best_gradient, best_direction = np.empty(n), np.empty(3), np.empty(3)
    basis, trial_basis = np.empty((3, 2)), np.empty((3, 2))
    reduced, trial_reduced, hessian_gradient = np.empty(2), np.empty(2), np.empty(2)
    zero, scratch3 = np.zeros(3), np.empty(3)
    work = (np.empty(4), np.empty(4), np.empty(d - 3))
    quats = (np.empty(4), np.empty(4), np.empty(4), np.empty(4))
    factor = means[c, 3:7].copy()
    q, trial_q = start.copy(), np.empty(4)
    step3 = np.empty(3)
    objective, pull = _terms(q, means, precisions, c, inverse, constant, cross, point, residual, error, weighted,
                             jacobian, gradient, direction, work)
    iterations, converged = 0, False
    while True:
        _basis(direction, basis)
        _reduced(gradient, basis, zero, reduced, jacobian, scratch3)
        norm = math.sqrt(reduced[0] ** 2 + reduced[1] ** 2)
        if norm <= tolerance:
            converged = True
            break
        if iterations >= max_iterations:
            break
        hessian = np.zeros((2, 2))
        for k in range(2):
            for sign in (1.0, -1.0):
                for a in range(3):
                    step3[a] = sign * _STEP * basis[a, k]
                _moved(point[3:7], step3, factor, trial_q, quats)
                _terms(trial_q, means, precisions, c, inverse, constant, cross, trial_point, residual, error,
                       weighted, jacobian, trial_gradient, trial_direction, work)
                _reduced(trial_gradient, basis, step3, hessian_gradient, jacobian, scratch3)
                for a in range(2):
                    hessian[a, k] += sign * hessian_gradient[a] / (2.0 * _STEP)
        off = 0.5 * (hessian[0, 1] + hessian[1, 0])
        determinant = hessian[0, 0] * hessian[1, 1] - off * off
        step = np.empty(2)
        if hessian[0, 0] > 0.0 and determinant > 0.0:
            step[0] = -(hessian[1, 1] * reduced[0] - off * reduced[1]) / determinant
            step[1] = -(hessian[0, 0] * reduced[1] - off * reduced[0]) / determinant
        else:
            step[0], step[1] = -_STEEPEST * reduced[0] / norm, -_STEEPEST * reduced[1] / norm
        length = math.sqrt(step[0] ** 2 + step[1] ** 2)
        if length > _LONGEST:
            step *= _LONGEST / length
        slope = reduced[0] * step[0] + reduced[1] * step[1]
        if (hessian[0, 0] > 0.0 and determinant > 0.0 and length < _HOPELESS_STEP
                and objective + 0.5 * slope > ceiling):
            break                              # near a minimum above the J to beat
        size = 0.0
        for a in range(n):
            size = max(size, abs(point[a]))
        rounding = _ROUNDING * _EPS * (objective + pull * (1.0 + size))
        fine = -slope <= rounding
        iterations += 1
        found = False
        fallback = False
        fallback_value, fallback_pull = 0.0, 0.0
        scale = 1.0
        for halving in range(_MAX_HALVINGS):
            for a in range(3):
                step3[a] = scale * (basis[a, 0] * step[0] + basis[a, 1] * step[1])
            _moved(point[3:7], step3, factor, trial_q, quats)
            value, trial_pull = _terms(trial_q, means, precisions, c, inverse, constant, cross, trial_point,
                                       residual, error, weighted, jacobian, trial_gradient, trial_direction, work)
            if fine:
                # Within J's rounding a line search sees noise: the full step if it lowers ‖∇ψ‖.
                _basis(trial_direction, trial_basis)
                _reduced(trial_gradient, trial_basis, zero, trial_reduced, jacobian, scratch3)
                found = (math.sqrt(trial_reduced[0] ** 2 + trial_reduced[1] ** 2) < norm
                         and value <= objective + rounding)
                break
            if value <= objective + _ARMIJO * scale * slope:
                found = True
                break
            if halving > 0 and not fallback and value < objective:
                fallback, fallback_value, fallback_pull = True, value, trial_pull
                best_point[:], best_gradient[:], best_direction[:] = trial_point, trial_gradient, trial_direction
            scale *= 0.5
        if found:
            point[:], gradient[:], direction[:] = trial_point, trial_gradient, trial_direction
            objective, pull = value, trial_pull
        elif fallback:
            point[:], gradient[:], direction[:] = best_point, best_gradient, best_direction
            objective, pull = fallback_value, fallback_pull
        else:
            converged = fine                     # stationary to floating-point precision, else stalled
            break
    _basis(direction, basis)
    _reduced(gradient, basis, zero, reduced, jacobian, scratch3)
    norm = math.sqrt(reduced[0] ** 2 + reduced[1] ** 2)
    inward = -(direction[0] * gradient[0] + direction[1] * gradient[1] + direction[2] * gradient[2])
    return point, objective, norm, direction, inward, iterations, converged or norm <= tolerance


@njit(cache=True)
def cut_minima(means, precisions, cut, extra, directions, n_starts, max_iterations, tolerance, ceiling):
    """Per row (factors ``means (R, P, n)``, ``precisions (R, P, d, d)``, cut slot ``cut (R,)``, a given
    orientation ``extra (R, 4)``): the lowest F_c of the runs from the best ``n_starts`` of the grid
    ``directions (G, 3)`` and from ``extra`` moved onto the cut, each stopped near a minimum above
    ``ceiling[r]`` (see the reference ``cut_minima``)."""
    n_rows, count, n = means.shape
    d = precisions.shape[2]
    m = d - 3
    point_out = np.empty((n_rows, n))
    objective_out, gradient_out, inward_out = np.empty(n_rows), np.empty(n_rows), np.empty(n_rows)
    direction_out = np.empty((n_rows, 3))
    iterations_out = np.zeros(n_rows, np.int64)
    converged_out = np.zeros(n_rows, np.bool_)
    rest = np.empty(m, np.int64)
    for a in range(3):
        rest[a] = a
    for a in range(3, m):
        rest[a] = a + 3
    residual, error, weighted = np.empty((count, 3)), np.empty(d), np.empty(d)
    jacobian = np.empty((3, 3))
    point, gradient, direction = np.empty(n), np.empty(3), np.empty(3)
    q, pure, relative, conjugate = np.empty(4), np.zeros(4), np.empty(4), np.empty(4)
    work = (np.empty(4), np.empty(4), np.empty(m))
    for r in range(n_rows):
        c = cut[r]
        block = np.zeros((m, m))
        constant = np.zeros(m)
        cross = np.empty((count, m, 3))
        for j in range(count):
            for a in range(m):
                for b in range(m):
                    block[a, b] += precisions[r, j, rest[a], rest[b]]
                    other = rest[b] if rest[b] < 3 else rest[b] + 1
                    constant[a] += precisions[r, j, rest[a], rest[b]] * means[r, j, other]
                for b in range(3):
                    cross[j, a, b] = precisions[r, j, rest[a], 3 + b]
        inverse = np.linalg.inv(block)
        factor = means[r, c, 3:7].copy()
        n_grid = directions.shape[0]
        values = np.empty(n_grid)
        for g in range(n_grid):
            pure[1:] = directions[g]
            _quat_multiply(factor, pure, q)
            values[g], _ = _terms(q, means[r], precisions[r], c, inverse, constant, cross, point, residual, error,
                                  weighted, jacobian, gradient, direction, work)
        order = np.argsort(values, kind="mergesort")
        best = np.inf
        for s in range(n_starts + 1):
            if s < n_starts:
                pure[1:] = directions[order[s]]
            else:
                conjugate[0], conjugate[1:] = factor[0], -factor[1:]
                _quat_multiply(conjugate, extra[r], relative)
                sign = -1.0 if relative[0] < 0 else 1.0
                length = math.sqrt(relative[1] ** 2 + relative[2] ** 2 + relative[3] ** 2)
                for a in range(3):
                    pure[1 + a] = sign * relative[1 + a] / length if length > 1e-12 else directions[0, a]
            _quat_multiply(factor, pure, q)
            x, value, norm, n_dir, inward, iterations, converged = _run(
                q, means[r], precisions[r], c, inverse, constant, cross, max_iterations, tolerance, ceiling[r])
            if value < best:
                best = value
                point_out[r], objective_out[r], gradient_out[r] = x, value, norm
                direction_out[r], inward_out[r] = n_dir, inward
                iterations_out[r], converged_out[r] = iterations, converged
    return point_out, objective_out, gradient_out, direction_out, inward_out, iterations_out, converged_out


@njit(cache=True)
def _largest_eigenvalue(matrix, at):
    """The largest eigenvalue of the symmetric 3 × 3 block ``matrix[at:at+3, at:at+3]`` in closed form
    (the trigonometric solution of its characteristic cubic)."""
    a00, a11, a22 = matrix[at, at], matrix[at + 1, at + 1], matrix[at + 2, at + 2]
    a01, a02, a12 = matrix[at, at + 1], matrix[at, at + 2], matrix[at + 1, at + 2]
    off = a01 * a01 + a02 * a02 + a12 * a12
    if off == 0.0:
        return max(a00, a11, a22)
    q = (a00 + a11 + a22) / 3.0
    p = math.sqrt(((a00 - q) ** 2 + (a11 - q) ** 2 + (a22 - q) ** 2 + 2.0 * off) / 6.0)
    b00, b11, b22 = (a00 - q) / p, (a11 - q) / p, (a22 - q) / p
    b01, b02, b12 = a01 / p, a02 / p, a12 / p
    half_det = 0.5 * (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02))
    return q + 2.0 * p * math.cos(math.acos(min(max(half_det, -1.0), 1.0)) / 3.0)


@njit(cache=True)
def cut_candidates(means, covariances, mask, objective):
    """``(K, P)`` bool: the factors whose cut the search must visit (the reference's rule in
    :func:`skillseq.stats.product._cut_searched`): products of two or more factors, factors whose
    covariance couples orientation with the rest, and whose cut's lower bound
    (:func:`skillseq.stats.product_cut.cut_bounds`) is below the product's J ``objective (K,)``."""
    n_products, n_factors = mask.shape
    d = covariances.shape[2]
    out = np.zeros((n_products, n_factors), np.bool_)
    smallest = np.zeros(n_factors)
    for k in range(n_products):
        count = 0
        for p in range(n_factors):
            if mask[k, p]:
                count += 1
        if count < 2:
            continue
        for p in range(n_factors):
            smallest[p] = 0.0
            if mask[k, p]:
                smallest[p] = 1.0 / _largest_eigenvalue(covariances[k, p], 3)
        for c in range(n_factors):
            if not mask[k, c]:
                continue
            coupled = False
            for a in range(d):
                if 3 <= a < 6:
                    continue
                for b in range(3, 6):
                    if covariances[k, c, a, b] != 0.0:
                        coupled = True
            if not coupled:
                continue
            bound = 0.0
            for j in range(n_factors):
                if not mask[k, j]:
                    continue
                distance = _HALF_TURN
                if j != c:
                    dot = 0.0
                    for i in range(3, 7):
                        dot += means[k, c, i] * means[k, j, i]
                    distance = max(_HALF_TURN - math.acos(min(abs(dot), 1.0)), 0.0)
                bound += distance * distance * smallest[j]
            out[k, c] = bound < objective[k]
    return out
