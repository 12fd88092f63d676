"""The product of Gaussians on R³ × S³ × Rᵐ (eq. (1)) compiled with numba, one component at a time.

    means, covariances, unconverged = products(factor_means, factor_covariances, mask, max_iterations, tol)

The same backtracked Gauss–Newton iteration as :func:`skillseq.stats.product.gaussian_product` (its plain
numpy form, the reference; see that module for the maths), written per component: the numpy form advances
all K components together and pays its per-call overhead on every iteration until the slowest one has
converged, while here each component stops on its own.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _relative_log(a, b, out, at):
    """``out[at:at+3] = Log_e(a* ⊗ b)`` for quaternions ``a``, ``b`` (4,), the double cover resolved
    (as :func:`skillseq.geometry.manifold.quat_log`)."""
    aw, ax, ay, az = a[0], -a[1], -a[2], -a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    w = aw * bw - ax * bx - ay * by - az * bz
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12 and w > 0:
        scale = 1.0 / max(w, 1e-300)
    else:
        scale = math.atan2(s, w) / (1.0 if s < 1e-12 else s)
    out[at], out[at + 1], out[at + 2] = x * scale, y * scale, z * scale


@njit(cache=True)
def _log(x, y, out):
    """``out = Log_x(y)`` for points ``(n,)``, tangent ``(n − 1,)``."""
    for i in range(3):
        out[i] = y[i] - x[i]
    _relative_log(x[3:7], y[3:7], out, 3)
    for i in range(7, x.size):
        out[i - 1] = y[i] - x[i]


@njit(cache=True)
def _exp(x, v, out):
    """``out = Exp_x(v)`` for a point ``(n,)`` and a tangent ``(n − 1,)``, quaternion renormalized."""
    for i in range(3):
        out[i] = x[i] + v[i]
    theta = math.sqrt(v[3] * v[3] + v[4] * v[4] + v[5] * v[5])
    sinc = 1.0 if theta == 0.0 else math.sin(theta) / theta
    ew, ea, eb, ec = math.cos(theta), sinc * v[3], sinc * v[4], sinc * v[5]
    qw, qx, qy, qz = x[3], x[4], x[5], x[6]
    rw = qw * ew - qx * ea - qy * eb - qz * ec
    rx = qw * ea + qx * ew + qy * ec - qz * eb
    ry = qw * eb - qx * ec + qy * ew + qz * ea
    rz = qw * ec + qx * eb - qy * ea + qz * ew
    norm = math.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
    out[3], out[4], out[5], out[6] = rw / norm, rx / norm, ry / norm, rz / norm
    for i in range(7, x.size):
        out[i] = x[i] + v[i - 1]


@njit(cache=True)
def _transport_rotation(x, y, work, rotation):
    """``rotation (3, 3) = Rot(−Log_{q_x}(q_y))``, the S³ block of ``Γ_{x→y}`` (Rodrigues' formula)."""
    _relative_log(x[3:7], y[3:7], work, 0)
    r0, r1, r2 = -work[0], -work[1], -work[2]
    theta = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    a = 1.0 if theta == 0.0 else math.sin(theta) / theta
    half = 1.0 if theta == 0.0 else math.sin(0.5 * theta) / (0.5 * theta)
    b = 0.5 * half * half
    # I + a [r]x + b [r]x², with [r]x² = r rᵀ − θ² I
    t2 = r0 * r0 + r1 * r1 + r2 * r2
    rotation[0, 0] = 1.0 + b * (r0 * r0 - t2)
    rotation[1, 1] = 1.0 + b * (r1 * r1 - t2)
    rotation[2, 2] = 1.0 + b * (r2 * r2 - t2)
    rotation[0, 1] = -a * r2 + b * r0 * r1
    rotation[1, 0] = a * r2 + b * r0 * r1
    rotation[0, 2] = a * r1 + b * r0 * r2
    rotation[2, 0] = -a * r1 + b * r0 * r2
    rotation[1, 2] = -a * r0 + b * r1 * r2
    rotation[2, 1] = a * r0 + b * r1 * r2


@njit(cache=True)
def _objective(mean, means, precisions, count, error):
    """``J(μ) = Σ_i Log_{μ_i}(μ)ᵀ Λ_i Log_{μ_i}(μ)``."""
    d = error.size
    total = 0.0
    for i in range(count):
        _log(means[i], mean, error)
        for a in range(d):
            row = 0.0
            for b in range(d):
                row += precisions[i, a, b] * error[b]
            total += error[a] * row
    return total


@njit(cache=True)
def _weighted_step(mean, means, precisions, count, total, rhs, error, work, rotation, half):
    """``total = Σ_i Γ_i Λ_i Γ_iᵀ`` and ``rhs = Σ_i Γ_i Λ_i Γ_iᵀ Log_μ(μ_i)`` with ``Γ_i = Γ_{μ_i→μ}``."""
    d = error.size
    total[:, :] = 0.0
    rhs[:] = 0.0
    for i in range(count):
        _transport_rotation(means[i], mean, work, rotation)
        # half = Γ Λ: rows 3..5 rotated
        for b in range(d):
            for a in range(d):
                half[a, b] = precisions[i, a, b]
            x0, x1, x2 = precisions[i, 3, b], precisions[i, 4, b], precisions[i, 5, b]
            for a in range(3):
                half[3 + a, b] = rotation[a, 0] * x0 + rotation[a, 1] * x1 + rotation[a, 2] * x2
        # moved = half Γᵀ: columns 3..5 rotated, accumulated into total
        _log(mean, means[i], error)
        for a in range(d):
            y0, y1, y2 = half[a, 3], half[a, 4], half[a, 5]
            for b in range(d):
                if 3 <= b < 6:
                    value = rotation[b - 3, 0] * y0 + rotation[b - 3, 1] * y1 + rotation[b - 3, 2] * y2
                else:
                    value = half[a, b]
                total[a, b] += value
                rhs[a] += value * error[b]


@njit(cache=True)
def _distance(x, y, error):
    _log(x, y, error)
    return math.sqrt(np.sum(error * error))


@njit(cache=True)
def products(factor_means, factor_covariances, factor_precisions, certainty, mask, max_iterations, tol):
    """Products of the masked factors of K components: ``means (K, n)``, ``covariances (K, d, d)`` and
    ``unconverged (K,)`` (True where the last change after ``max_iterations`` was above 1e-6).

    ``factor_precisions`` ``(K, P, d, d)`` are the factors' Σ⁻¹ and ``certainty`` ``(K, P)`` their log det Σ
    (+inf for padding): the iteration starts at the most certain factor.
    """
    n_products, n_factors, n = factor_means.shape
    d = n - 1
    out_means = np.empty((n_products, n))
    out_covariances = np.empty((n_products, d, d))
    unconverged = np.zeros(n_products, np.bool_)
    means = np.empty((n_factors, n))
    precisions = np.empty((n_factors, d, d))
    total, half = np.empty((d, d)), np.empty((d, d))
    rhs, error, work, trial = np.empty(d), np.empty(d), np.empty(3), np.empty(n)
    rotation = np.empty((3, 3))
    for k in range(n_products):
        count, start, lowest = 0, 0, np.inf
        for p in range(n_factors):
            if mask[k, p]:
                means[count] = factor_means[k, p]
                precisions[count] = factor_precisions[k, p]
                if certainty[k, p] < lowest:
                    start, lowest = count, certainty[k, p]
                count += 1
        if count == 1:
            out_means[k] = means[0]
            for p in range(n_factors):
                if mask[k, p]:
                    out_covariances[k] = factor_covariances[k, p]
            continue
        mean = means[start].copy()
        objective = _objective(mean, means, precisions, count, error)
        change = np.inf
        converged = False
        for _ in range(max_iterations):
            _weighted_step(mean, means, precisions, count, total, rhs, error, work, rotation, half)
            step = np.linalg.solve(total, rhs)
            scale, improved = 1.0, False
            for _ in range(30):
                _exp(mean, scale * step, trial)
                value = _objective(trial, means, precisions, count, error)
                if value <= objective:
                    objective, improved = value, True
                    break
                scale *= 0.5
            if improved:
                change = _distance(mean, trial, error)
                mean[:] = trial
            else:
                change = 0.0
            if change < tol or not improved:
                converged = True
                break
        if not converged and change > 1e-6:
            unconverged[k] = True
        _weighted_step(mean, means, precisions, count, total, rhs, error, work, rotation, half)
        covariance = np.linalg.inv(total)
        out_means[k] = mean
        out_covariances[k] = 0.5 * (covariance + covariance.T)
    return out_means, out_covariances, unconverged
