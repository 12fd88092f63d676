"""The product of Gaussians on R³ × S³ × Rᵐ (eq. (1)) compiled with numba, one component at a time.

    results = modes(factor_means, factor_precisions, mask, search, orientations, max_iterations, tolerance)

The same multi-start Newton search for the minimum of J as
:func:`skillseq.stats.product.product_mode_reference` (its plain numpy form, the reference; see
:mod:`skillseq.stats.product` for the maths), written per component and per start: the numpy form
advances all runs together and pays its per-call overhead on every iteration until the slowest one has
converged, while here each run stops on its own. Both stop a run that reaches another run's basin, by
slightly different rules (within 1e-2 of an earlier run's end here, equal coordinates rounded to 1e-2
there), so they keep the same minimum unless two minima nearly tie.

Why one file of more than 400 lines: it is the one search above written as small numba functions that call
each other (objective, derivatives, one run, the merge of runs), which read best beside each other and against
the reference they mirror.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from skillseq.geometry.manifold_kernel import exp_into, log_into, relative_log, skew_combination


@njit(cache=True)
def _objective(mean, means, precisions, count, error):
    """``J(μ) = Σ_i Log_{μ_i}(μ)ᵀ Λ_i Log_{μ_i}(μ)``."""
    d = error.size
    total = 0.0
    for i in range(count):
        log_into(means[i], mean, error)
        for a in range(d):
            row = 0.0
            for b in range(d):
                row += precisions[i, a, b] * error[b]
            total += error[a] * row
    return total


_IDENTITY_QUATERNION = np.array([1.0, 0.0, 0.0, 0.0])


@njit(cache=True)
def _log_jacobian(u0, u1, u2, out):
    """``out (3, 3) = D(u) = I + [u]× + c(α) [u]×²`` (:func:`skillseq.geometry.manifold.quat_log_jacobian`)."""
    a2 = u0 * u0 + u1 * u1 + u2 * u2
    alpha = math.sqrt(a2)
    if alpha < 1e-2:
        c = 1.0 / 3.0 + a2 / 45.0 + 2.0 * a2 * a2 / 945.0
    else:
        c = (1.0 - alpha / math.tan(alpha)) / a2
    skew_combination(u0, u1, u2, 1.0, c, out)


@njit(cache=True)
def _exp_jacobian(w0, w1, w2, out):
    """``out (3, 3) = I − (sin²β/β²) [w]× + ((2β − sin 2β)/(2β³)) [w]×²`` (manifold.quat_exp_jacobian)."""
    b2 = w0 * w0 + w1 * w1 + w2 * w2
    beta = math.sqrt(b2)
    if beta < 1e-2:
        second = 2.0 / 3.0 - 2.0 * b2 / 15.0 + 4.0 * b2 * b2 / 315.0
    else:
        second = (2.0 * beta - math.sin(2.0 * beta)) / (2.0 * beta * b2)
    sinc = 1.0 if beta == 0.0 else math.sin(beta) / beta
    skew_combination(w0, w1, w2, -sinc * sinc, second, out)


@njit(cache=True)
def _quat_multiply(a, b, out):
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]


@njit(cache=True)
def _derivatives(x, means, precisions, count, curvature, gradient, hessian, gauss_newton, work):
    """Gradient, Hessian and Gauss–Newton matrix of ``f(δ) = J(Exp_x(δ))`` at 0 (module
    :mod:`skillseq.stats.product`); returns the total pull ``Σ_i ‖Λ_i e_i‖``. ``work`` holds scratch arrays."""
    error, weighted, jacobian, column, rotation, rotation2, quat, quat2, quat3, identity = work
    d = error.size
    gradient[:] = 0.0
    gauss_newton[:, :] = 0.0
    curvature_term = np.zeros((3, 3))
    pull = 0.0
    h = 1e-5
    for i in range(count):
        log_into(means[i], x, error)
        for a in range(d):
            row = 0.0
            for b in range(d):
                row += precisions[i, a, b] * error[b]
            weighted[a] = row
        pull += math.sqrt(np.sum(weighted * weighted))
        # jacobian = blockdiag(I3, D(u), I)
        jacobian[:, :] = identity
        _log_jacobian(error[3], error[4], error[5], rotation)
        for a in range(3):
            for b in range(3):
                jacobian[3 + a, 3 + b] = rotation[a, b]
        for a in range(d):
            value = 0.0
            for b in range(d):
                value += jacobian[b, a] * weighted[b]
            gradient[a] += 2.0 * value
        # Jᵀ Λ J
        for b in range(d):
            for a in range(d):
                value = 0.0
                for c in range(d):
                    value += precisions[i, a, c] * jacobian[c, b]
                column[a] = value
            for a in range(d):
                value = 0.0
                for c in range(d):
                    value += jacobian[c, a] * column[c]
                gauss_newton[a, b] += 2.0 * value
        if curvature:
            # central differences of 2 (D(u(δ)) J(δ))ᵀ w, w = (Λ e)_q fixed
            quat[0] = means[i, 3]
            quat[1], quat[2], quat[3] = -means[i, 4], -means[i, 5], -means[i, 6]
            _quat_multiply(quat, x[3:7], quat2)                       # r = q_i* ⊗ q
            for b in range(3):
                for sign in (1.0, -1.0):
                    step = sign * h
                    s0, s1, s2 = 0.0, 0.0, 0.0
                    if b == 0:
                        s0 = step
                    elif b == 1:
                        s1 = step
                    else:
                        s2 = step
                    quat[0] = math.cos(h)
                    sinc = math.sin(h) / h
                    quat[1], quat[2], quat[3] = sinc * s0, sinc * s1, sinc * s2
                    _quat_multiply(quat2, quat, quat3)
                    relative_log(_IDENTITY_QUATERNION, quat3, column, 0)
                    _log_jacobian(column[0], column[1], column[2], rotation)
                    _exp_jacobian(s0, s1, s2, rotation2)
                    for a in range(3):
                        value = 0.0
                        for c in range(3):
                            m = 0.0
                            for e in range(3):
                                m += rotation[c, e] * rotation2[e, a]
                            value += m * weighted[3 + c]
                        curvature_term[a, b] += sign * 2.0 * value / (2.0 * h)
    hessian[:, :] = gauss_newton
    if curvature:
        for a in range(3):
            for b in range(3):
                hessian[3 + a, 3 + b] += 0.5 * (curvature_term[a, b] + curvature_term[b, a])
    return pull


@njit(cache=True)
def _cholesky_ok(matrix, factor):
    """Lower Cholesky factor of a symmetric matrix; False if it is not positive definite."""
    n = matrix.shape[0]
    for j in range(n):
        total = matrix[j, j]
        for k in range(j):
            total -= factor[j, k] * factor[j, k]
        if not total > 0.0:
            return False
        factor[j, j] = math.sqrt(total)
        for i in range(j + 1, n):
            value = matrix[i, j]
            for k in range(j):
                value -= factor[i, k] * factor[j, k]
            factor[i, j] = value / factor[j, j]
    return True


@njit(cache=True)
def _run(start, means, precisions, count, max_iterations, tolerance, work, ends, end_values, n_ends):
    """One Newton run from ``start`` (as :func:`skillseq.stats.product._minimize` for one row).

    A run that comes within 1e-2 (m, S³-rad) of the end ``ends[:n_ends]`` of an earlier run of the same
    product with a J no higher stops: it is in that run's basin (returned J = inf).
    Returns point, J, ‖g‖, iterations, converged, on_cut."""
    n = start.size
    d = n - 1
    gradient, trial_gradient, step = np.empty(d), np.empty(d), np.empty(d)
    hessian, gauss_newton, factor = np.empty((d, d)), np.empty((d, d)), np.zeros((d, d))
    trial, best_trial = np.empty(n), np.empty(n)
    error = work[0]
    x = start.copy()
    objective = _objective(x, means, precisions, count, error)
    gradient_norm = np.inf
    iterations = 0
    converged, on_cut = False, False
    eps = 2.220446049250313e-16
    while True:
        pull = _derivatives(x, means, precisions, count, True, gradient, hessian, gauss_newton, work)
        gradient_norm = math.sqrt(np.sum(gradient * gradient))
        if gradient_norm <= tolerance:
            converged = True
            break
        if iterations >= max_iterations:
            break
        matrix = hessian if _cholesky_ok(hessian, factor) else gauss_newton
        step[:] = -np.linalg.solve(matrix, gradient)
        slope = np.sum(gradient * step)
        size = 0.0
        for a in range(n):
            size = max(size, abs(x[a]))
        rounding = 64.0 * eps * (objective + pull * (1.0 + size))
        iterations += 1
        if -slope <= rounding:
            exp_into(x, step, trial)
            value = _objective(trial, means, precisions, count, error)
            _derivatives(trial, means, precisions, count, False, trial_gradient, hessian, gauss_newton, work)
            if math.sqrt(np.sum(trial_gradient * trial_gradient)) < gradient_norm and value <= objective + rounding:
                x[:] = trial
                objective = value
                continue
            converged = True
            break
        # Armijo backtracking: α = 1, then ½ … 2⁻¹⁹; without a sufficient decrease the first strict one below 1
        scale, accepted, fallback = 1.0, 0.0, 0.0
        fallback_value = objective
        for halving in range(20):
            exp_into(x, scale * step, trial)
            value = _objective(trial, means, precisions, count, error)
            if value <= objective + 1e-4 * scale * slope:
                accepted = scale
                break
            if halving > 0 and fallback == 0.0 and value < objective:
                fallback, fallback_value = scale, value
                best_trial[:] = trial
            scale *= 0.5
        if accepted == 0.0 and fallback > 0.0:
            accepted, value = fallback, fallback_value
            trial[:] = best_trial
        if accepted > 0.0:
            x[:] = trial
            objective = value
        if accepted < 2.0**-10:
            for i in range(count):
                log_into(means[i], x, error)
                if math.sqrt(error[3] ** 2 + error[4] ** 2 + error[5] ** 2) > math.pi / 2 - 1e-2:
                    on_cut = True
        if accepted == 0.0 or on_cut:
            break
        for e in range(n_ends):
            if objective >= end_values[e] and _close(x, ends[e]):
                return x, np.inf, np.inf, iterations, False, False
    if not converged:
        _derivatives(x, means, precisions, count, False, gradient, hessian, gauss_newton, work)
        gradient_norm = math.sqrt(np.sum(gradient * gradient))
        converged = gradient_norm <= tolerance
    return x, objective, gradient_norm, iterations, converged, on_cut


@njit(cache=True)
def _close(x, y):
    """Within 1e-2 in every position and extra coordinate and 1e-2 S³-rad in orientation."""
    for a in range(3):
        if abs(x[a] - y[a]) > 1e-2:
            return False
    for a in range(7, x.size):
        if abs(x[a] - y[a]) > 1e-2:
            return False
    dot = abs(x[3] * y[3] + x[4] * y[4] + x[5] * y[5] + x[6] * y[6])
    return dot >= math.cos(1e-2)


@njit(cache=True)
def _best_rest(orientation, means, precisions, count, out):
    """``out``: the point with ``orientation`` and the position and extra coordinates minimizing J."""
    n = out.size
    d = n - 1
    m = d - 3                                           # position and extras
    block = np.zeros((m, m))
    right = np.zeros(m)
    residual = np.empty(3)
    index = np.empty(m, np.int64)
    for a in range(3):
        index[a] = a
    for a in range(3, m):
        index[a] = a + 3
    for i in range(count):
        relative_log(means[i, 3:7], orientation, residual, 0)
        for a in range(m):
            for b in range(m):
                block[a, b] += precisions[i, index[a], index[b]]
                other = index[b] if index[b] < 3 else index[b] + 1
                right[a] += precisions[i, index[a], index[b]] * means[i, other]
            for c in range(3):
                right[a] -= precisions[i, index[a], 3 + c] * residual[c]
    solution = np.linalg.solve(block, right)
    for a in range(3):
        out[a] = solution[a]
    out[3:7] = orientation
    for a in range(3, m):
        out[a + 4] = solution[a]


@njit(cache=True)
def modes(factor_means, factor_precisions, mask, search, reference, orientations, max_iterations, tolerance):
    """Modes of the products of the masked factors of K components (see :mod:`skillseq.stats.product`).

    ``search (K,)`` marks the components also started from ``q_r ⊗ g`` for g in ``orientations (G, 4)``,
    q_r the orientation of the factor in slot ``reference (K,)``.
    Returns means ``(K, n)``, covariances ``(K, d, d)``, J, ‖g‖, iterations, converged, on_cut and start
    ``(K,)`` each; single factors are copied (their covariance is filled in by the caller).
    """
    n_products, n_factors, n = factor_means.shape
    d = n - 1
    out_means = np.empty((n_products, n))
    out_covariances = np.zeros((n_products, d, d))
    objective_out = np.zeros(n_products)
    gradient_out = np.zeros(n_products)
    iterations_out = np.zeros(n_products, np.int64)
    converged_out = np.ones(n_products, np.bool_)
    cut_out = np.zeros(n_products, np.bool_)
    start_out = np.zeros(n_products, np.int64)
    means = np.empty((n_factors, n))
    precisions = np.empty((n_factors, d, d))
    labels = np.empty(n_factors, np.int64)
    identity = np.eye(d)
    work = (np.empty(d), np.empty(d), np.empty((d, d)), np.empty(d), np.empty((3, 3)), np.empty((3, 3)),
            np.empty(4), np.empty(4), np.empty(4), identity)
    start = np.empty(n)
    gradient, hessian, gauss_newton = np.empty(d), np.empty((d, d)), np.empty((d, d))
    for k in range(n_products):
        count = 0
        for p in range(n_factors):
            if mask[k, p]:
                means[count] = factor_means[k, p]
                precisions[count] = factor_precisions[k, p]
                labels[count] = p
                count += 1
        if count == 1:
            out_means[k] = means[0]
            start_out[k] = labels[0]
            continue
        best = np.inf
        anchor = 0
        for i in range(count):
            if labels[i] == reference[k]:
                anchor = i
        n_starts = count + (orientations.shape[0] if search[k] else 0)
        ends = np.empty((n_starts, n))
        end_values = np.empty(n_starts)
        n_ends = 0
        for s in range(n_starts):
            if s < count:
                start[:] = means[s]
                label = labels[s]
            else:
                g = s - count
                _quat_multiply(means[anchor, 3:7], orientations[g], work[6])
                _best_rest(work[6], means, precisions, count, start)
                label = n_factors + g
            x, value, gradient_norm, iterations, converged, on_cut = _run(
                start, means, precisions, count, max_iterations, tolerance, work, ends, end_values, n_ends)
            if np.isfinite(value):
                ends[n_ends] = x
                end_values[n_ends] = value
                n_ends += 1
            if value < best:
                best = value
                out_means[k] = x
                objective_out[k], gradient_out[k], iterations_out[k] = value, gradient_norm, iterations
                converged_out[k], cut_out[k], start_out[k] = converged, on_cut, label
        _derivatives(out_means[k], means, precisions, count, False, gradient, hessian, gauss_newton, work)
        covariance = np.linalg.inv(0.5 * gauss_newton)
        out_covariances[k] = 0.5 * (covariance + covariance.T)
    return (out_means, out_covariances, objective_out, gradient_out, iterations_out, converged_out, cut_out,
            start_out)


@njit(cache=True)
def spd_inverses(covariances):
    """``Σ⁻¹`` ``(N, d, d)``, ``log det Σ`` ``(N,)`` and ``ok`` ``(N,)`` by a Cholesky factor per matrix;
    ``ok`` is False where the factorization failed (those rows are left for the regularized numpy path)."""
    n, d = covariances.shape[0], covariances.shape[1]
    inverses = np.zeros((n, d, d))
    log_dets = np.zeros(n)
    ok = np.ones(n, np.bool_)
    factor = np.zeros((d, d))
    inverse_factor = np.zeros((d, d))
    for m in range(n):
        good = True
        for i in range(d):
            for j in range(i + 1):
                total = covariances[m, i, j]
                for k in range(j):
                    total -= factor[i, k] * factor[j, k]
                if i == j:
                    if total <= 0.0:
                        good = False
                        break
                    factor[i, i] = math.sqrt(total)
                else:
                    factor[i, j] = total / factor[j, j]
            if not good:
                break
        if not good:
            ok[m] = False
            continue
        # L⁻¹ by forward substitution, then Σ⁻¹ = L⁻ᵀ L⁻¹
        for c in range(d):
            for i in range(d):
                total = 1.0 if i == c else 0.0
                for k in range(c, i):
                    total -= factor[i, k] * inverse_factor[k, c]
                inverse_factor[i, c] = total / factor[i, i] if i >= c else 0.0
        value = 0.0
        for i in range(d):
            value += 2.0 * math.log(factor[i, i])
            for j in range(i + 1):
                total = 0.0
                for k in range(i, d):
                    total += inverse_factor[k, i] * inverse_factor[k, j]
                inverses[m, i, j] = total
                inverses[m, j, i] = total
        log_dets[m] = value
    return inverses, log_dets, ok
