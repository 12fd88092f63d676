"""Exp, Log and transport of R³ × S³ × Rᵐ (:mod:`skillseq.geometry.manifold`) for single points inside
numba-compiled kernels: they write into preallocated arrays instead of returning new ones."""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def relative_log(a, b, out, at):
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
def log_into(x, y, out):
    """``out = Log_x(y)`` for points ``(n,)``, tangent ``(n − 1,)``."""
    for i in range(3):
        out[i] = y[i] - x[i]
    relative_log(x[3:7], y[3:7], out, 3)
    for i in range(7, x.size):
        out[i - 1] = y[i] - x[i]


@njit(cache=True)
def exp_into(x, v, out):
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
def transport_rotation(x, y, work, rotation):
    """``rotation (3, 3) = Rot(−Log_{q_x}(q_y))``, the S³ block of ``Γ_{x→y}`` (Rodrigues' formula)."""
    relative_log(x[3:7], y[3:7], work, 0)
    rodrigues(-work[0], -work[1], -work[2], rotation)


@njit(cache=True)
def rodrigues(r0, r1, r2, rotation):
    """``rotation (3, 3) = Rot(r) = I + sinc θ [r]× + ½ sinc²(θ/2) [r]×²``, θ = ‖r‖."""
    theta = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    a = 1.0 if theta == 0.0 else math.sin(theta) / theta
    half = 1.0 if theta == 0.0 else math.sin(0.5 * theta) / (0.5 * theta)
    skew_combination(r0, r1, r2, a, 0.5 * half * half, rotation)


@njit(cache=True)
def skew_combination(v0, v1, v2, a, b, out):
    """``out (3, 3) = I + a [v]× + b [v]×²`` with ``[v]×² = v vᵀ − ‖v‖² I``."""
    t2 = v0 * v0 + v1 * v1 + v2 * v2
    out[0, 0] = 1.0 + b * (v0 * v0 - t2)
    out[1, 1] = 1.0 + b * (v1 * v1 - t2)
    out[2, 2] = 1.0 + b * (v2 * v2 - t2)
    out[0, 1] = -a * v2 + b * v0 * v1
    out[1, 0] = a * v2 + b * v0 * v1
    out[0, 2] = a * v1 + b * v0 * v2
    out[2, 0] = -a * v1 + b * v0 * v2
    out[1, 2] = -a * v0 + b * v1 * v2
    out[2, 1] = a * v0 + b * v1 * v2
