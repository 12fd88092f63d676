"""Exp, Log and parallel transport on R³ × S³ × Rᵐ, in left-trivialized tangent coordinates.

A point is ``[p (3), q (4, w-first), e (m)]`` and a tangent vector ``[vp (3), vq (3), ve (m)]``:
robot states (m = 1, points ``(..., 8)``, tangents ``(..., 7)``) and object poses (m = 0, points
``(..., 7)``, tangents ``(..., 6)``) use the same functions; the extra size m is read from the last axis.

A tangent vector ``w`` of S³ at ``x`` stands for the embedded vector ``x ⊗ (0, w)`` (docs/theory.md §2):

* ``Exp_x(w) = x ⊗ (cos‖w‖, sin‖w‖ w/‖w‖)``
* ``Log_x(y) = Log_e(x* ⊗ y)`` with the hemisphere of ``y`` chosen nearest ``x`` (double cover), so
  ``‖Log_x(y)‖ ∈ [0, π/2]`` is half the rotation angle between ``x`` and ``y``.
* transport ``Γ_{x→y} = Rot(−Log_x(y))`` (§2.3), a rotation of the S³ block; identity elsewhere.
* derivatives of Exp and Log on S³ (:func:`quat_exp_jacobian`, :func:`quat_log_jacobian`): the right
  Jacobian of SO(3) and its inverse at the rotation vector 2w, in S³ units.

Everything is batched over leading axes and exact near zero angle.
"""

from __future__ import annotations

import numpy as np

from skillseq.geometry import quaternion

POSITION = slice(0, 3)
ORIENTATION = slice(3, 7)
TANGENT_ORIENTATION = slice(3, 6)


def tangent_dim(point_dim: int) -> int:
    """Tangent dimension of R³ × S³ × Rᵐ given the point dimension (8 → 7, 7 → 6)."""
    if point_dim < 7:
        raise ValueError(f"a point of R3 x S3 x R^m has at least 7 entries, got {point_dim}")
    return point_dim - 1


def _sinc(theta: np.ndarray) -> np.ndarray:
    """``sin θ / θ``, exact at 0."""
    return np.sinc(theta / np.pi)


def quat_exp(w: np.ndarray) -> np.ndarray:
    """``Exp_e(w) = (cos θ, sin θ / θ · w)``, θ = ‖w‖; tangent ``(..., 3)`` → unit quaternion ``(..., 4)``."""
    w = np.asarray(w, dtype=float)
    theta = np.linalg.norm(w, axis=-1, keepdims=True)
    return np.concatenate([np.cos(theta), _sinc(theta) * w], axis=-1)


def quat_log(q: np.ndarray) -> np.ndarray:
    """``Log_e(q)`` with the double cover resolved (``q_w ≥ 0``); quaternion ``(..., 4)`` → ``(..., 3)``.

    ``θ = atan2(‖v‖, w) ∈ [0, π/2]``, ``Log_e(q) = θ v / ‖v‖`` (→ ``v / w`` as ``‖v‖ → 0``).
    """
    q = np.asarray(q, dtype=float)
    return sphere_log(np.where(q[..., :1] < 0, -q, q))


def sphere_log(q: np.ndarray) -> np.ndarray:
    """``Log_e(q)`` on the sphere S³ itself, without resolving the double cover: ``θ = atan2(‖v‖, w) ∈ [0, π]``.

    Equal to :func:`quat_log` for ``q_w ≥ 0``; for ``q_w < 0`` it is the longer way round (norm > π/2). The
    LQT's rollout uses it (docs/theory.md, "Riemannian LQT").
    """
    q = np.asarray(q, dtype=float)
    w, v = q[..., 0], q[..., 1:]
    s = np.sqrt(v[..., 0] ** 2 + v[..., 1] ** 2 + v[..., 2] ** 2)
    small = s < 1e-12
    # θ/s with θ = atan2(s, w); → 1/w as s → 0 with w > 0 (w → 1 there)
    scale = np.where(small & (w > 0), 1.0 / np.maximum(w, 1e-300), np.arctan2(s, w) / np.where(small, 1.0, s))
    return v * scale[..., None]


def _skew(w: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``[w]×`` of ``(..., 3)``, shape ``(..., 3, 3)``."""
    zero = np.zeros(w.shape[:-1])
    return np.stack([
        np.stack([zero, -w[..., 2], w[..., 1]], -1),
        np.stack([w[..., 2], zero, -w[..., 0]], -1),
        np.stack([-w[..., 1], w[..., 0], zero], -1),
    ], axis=-2)


def rotation_exp(r: np.ndarray) -> np.ndarray:
    """Rodrigues' formula ``exp([r]×) = I + sinc θ [r]× + ½ sinc²(θ/2) [r]×²``, ``(..., 3)`` → ``(..., 3, 3)``."""
    r = np.asarray(r, dtype=float)
    theta = np.linalg.norm(r, axis=-1)[..., None, None]
    skew = _skew(r)
    half_sinc = _sinc(theta / 2)
    return np.eye(3) + _sinc(theta) * skew + 0.5 * half_sinc**2 * (skew @ skew)


def quat_log_jacobian(u: np.ndarray) -> np.ndarray:
    """Derivative of ``Log_e`` along a right perturbation, ``(..., 3)`` → ``(..., 3, 3)``.

    For ``r = Exp_e(u)`` (‖u‖ ≤ π/2), ``Log_e(r ⊗ Exp_e(δ)) = u + D(u) δ + O(δ²)`` with

        D(u) = I + [u]× + c(α) [u]×²,   α = ‖u‖,   c(α) = (1 − α cot α) / α²  (→ 1/3 + α²/45 at 0),

    the inverse right Jacobian of SO(3) at the rotation vector 2u written in S³ units. D is the
    rotation ``Rot(u)`` times a stretch by ``α / sin α`` across u.
    """
    u = np.asarray(u, dtype=float)
    alpha = np.linalg.norm(u, axis=-1)
    small = alpha < 1e-2
    safe = np.where(small, 1.0, alpha)
    a2 = alpha**2
    coefficient = np.where(small, 1 / 3 + a2 / 45 + 2 * a2**2 / 945, (1 - safe / np.tan(safe)) / safe**2)
    skew = _skew(u)
    return np.eye(3) + skew + coefficient[..., None, None] * (skew @ skew)


def quat_exp_jacobian(w: np.ndarray) -> np.ndarray:
    """Derivative of ``Exp_e`` in body coordinates, ``(..., 3)`` → ``(..., 3, 3)``.

    ``Exp_e(w + ε) = Exp_e(w) ⊗ Exp_e(J(w) ε) + O(ε²)`` with, β = ‖w‖,

        J(w) = I − (sin²β / β²) [w]× + ((2β − sin 2β) / (2β³)) [w]×²   (coefficients → 1, 2/3 at 0),

    the right Jacobian of SO(3) at the rotation vector 2w in S³ units; ``J(u)⁻¹ = D(u)`` of
    :func:`quat_log_jacobian`.
    """
    w = np.asarray(w, dtype=float)
    beta = np.linalg.norm(w, axis=-1)
    small = beta < 1e-2
    safe = np.where(small, 1.0, beta)
    b2 = beta**2
    second = np.where(small, 2 / 3 - 2 * b2 / 15 + 4 * b2**2 / 315, (2 * safe - np.sin(2 * safe)) / (2 * safe**3))
    skew = _skew(w)
    return np.eye(3) - (_sinc(beta) ** 2)[..., None, None] * skew + second[..., None, None] * (skew @ skew)


def exp(x: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``Exp_x(v) = (p + vp, q ⊗ Exp_e(vq), e + ve)``; points ``(..., 7+m)``, tangents ``(..., 6+m)`` → points.

    The quaternion is renormalized after the product.
    """
    x = np.asarray(x, dtype=float)
    v = np.asarray(v, dtype=float)
    orientation = quaternion.normalize(quaternion.multiply(x[..., ORIENTATION], quat_exp(v[..., TANGENT_ORIENTATION])))
    shape = np.broadcast_shapes(x.shape, v.shape[:-1] + (x.shape[-1],))
    return np.concatenate([
        np.broadcast_to(x[..., POSITION] + v[..., POSITION], shape[:-1] + (3,)),
        np.broadcast_to(orientation, shape[:-1] + (4,)),
        np.broadcast_to(x[..., 7:] + v[..., 6:], shape[:-1] + (x.shape[-1] - 7,)),
    ], axis=-1)


def log(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``Log_x(y) = (p' − p, Log_e(q* ⊗ q'), e' − e)``; points ``(..., 7+m)`` (broadcast) → tangents ``(..., 6+m)``."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    relative = quaternion.multiply(quaternion.conjugate(x[..., ORIENTATION]), y[..., ORIENTATION])
    shape = np.broadcast_shapes(x.shape, y.shape)[:-1]
    return np.concatenate([
        np.broadcast_to(y[..., POSITION] - x[..., POSITION], shape + (3,)),
        np.broadcast_to(quat_log(relative), shape + (3,)),
        np.broadcast_to(y[..., 7:] - x[..., 7:], shape + (x.shape[-1] - 7,)),
    ], axis=-1)


def transport(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Parallel transport matrix ``Γ_{x→y} = blockdiag(I₃, Rot(−Log_{q_x}(q_y)), I_m)``, shape ``(..., 6+m, 6+m)``.

    Orthogonal with determinant 1; ``Γ_{y→x} = Γ_{x→y}ᵀ``; insensitive to the sign of either quaternion.
    A tangent vector ``v`` at ``x`` becomes ``Γ v`` at ``y``; a covariance ``Σ`` becomes ``Γ Σ Γᵀ``.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    relative = quaternion.multiply(quaternion.conjugate(x[..., ORIENTATION]), y[..., ORIENTATION])
    rotation = rotation_exp(-quat_log(relative))
    d = tangent_dim(x.shape[-1])
    gamma = np.broadcast_to(np.eye(d), rotation.shape[:-2] + (d, d)).copy()
    gamma[..., TANGENT_ORIENTATION, TANGENT_ORIENTATION] = rotation
    return gamma


def distance(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Geodesic distance ``‖Log_x(y)‖`` (metres and S³-radians mixed), shape ``(...)``."""
    return np.linalg.norm(log(x, y), axis=-1)


def orientation_angle(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Rotation angle in radians between the orientations of two points (twice the S³ distance), ``(...)``."""
    return 2.0 * np.linalg.norm(log(x, y)[..., TANGENT_ORIENTATION], axis=-1)
