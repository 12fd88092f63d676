"""Unit quaternions in (w, x, y, z) order with the Hamilton product.

All functions are batched over leading axes: a quaternion array has shape ``(..., 4)``.
Conventions (docs/theory.md §2):

* ``(a0, a) ⊗ (b0, b) = (a0 b0 − a·b, a0 b + b0 a + a × b)``
* ``R(q)`` is the active rotation: ``R(q) v = Im(q ⊗ (0, v) ⊗ q*)``, ``R(q1 ⊗ q2) = R(q1) R(q2)``.
* scipy's ``Rotation`` uses (x, y, z, w): convert at the border with :func:`from_xyzw` / :func:`to_xyzw`.
"""

from __future__ import annotations

import numpy as np

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def multiply(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Hamilton product ``q1 ⊗ q2`` of arrays ``(..., 4)`` (broadcast), shape ``(..., 4)``."""
    q1 = np.asarray(q1, dtype=float)
    q2 = np.asarray(q2, dtype=float)
    w1, x1, y1, z1 = np.moveaxis(q1, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(q2, -1, 0)
    return np.stack([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ], axis=-1)


def conjugate(q: np.ndarray) -> np.ndarray:
    """Conjugate ``q* = (w, −x, −y, −z)``, the inverse of a unit quaternion, shape ``(..., 4)``."""
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def normalize(q: np.ndarray) -> np.ndarray:
    """``q / ‖q‖`` over the last axis, shape ``(..., 4)``."""
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def left_matrix(q: np.ndarray) -> np.ndarray:
    """Left-multiplication matrix ``QL(q)`` with ``q ⊗ p = QL(q) p``, shape ``(..., 4, 4)``."""
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    return np.stack([
        np.stack([w, -x, -y, -z], -1),
        np.stack([x, w, -z, y], -1),
        np.stack([y, z, w, -x], -1),
        np.stack([z, -y, x, w], -1),
    ], axis=-2)


def to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix ``R(q)`` of unit quaternions ``(..., 4)``, shape ``(..., 3, 3)``; ``R(−q) = R(q)``."""
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], axis=-2)


def from_matrix(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion with ``w ≥ 0`` of rotation matrices ``(..., 3, 3)``, shape ``(..., 4)``.

    Shepperd's method: pick the largest of ``4w², 4x², 4y², 4z²`` for numerical stability.
    """
    m = np.asarray(rotation, dtype=float)
    trace = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    candidates = np.stack([
        np.stack([1 + trace, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
        np.stack([m[..., 2, 1] - m[..., 1, 2], 1 + 2 * m[..., 0, 0] - trace, m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0]], -1),
        np.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0], 1 + 2 * m[..., 1, 1] - trace, m[..., 1, 2] + m[..., 2, 1]], -1),
        np.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1], 1 + 2 * m[..., 2, 2] - trace], -1),
    ], axis=-2)  # row i is proportional to q, with entry i equal to 4 q_i²
    diagonal = np.stack([1 + trace, 1 + 2 * m[..., 0, 0] - trace, 1 + 2 * m[..., 1, 1] - trace,
                         1 + 2 * m[..., 2, 2] - trace], -1)
    best = np.argmax(diagonal, axis=-1)
    q = np.take_along_axis(candidates, best[..., None, None], axis=-2)[..., 0, :]
    q = normalize(q)
    return np.where(q[..., :1] < 0, -q, q)


def rotate(q: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Rotate 3-vectors by unit quaternions: ``R(q) v``, shapes ``(..., 4)``, ``(..., 3)`` → ``(..., 3)``."""
    return np.einsum("...ij,...j->...i", to_matrix(q), np.asarray(vectors, dtype=float))


def from_xyzw(q_xyzw: np.ndarray) -> np.ndarray:
    """Reorder scipy/ROS (x, y, z, w) quaternions to skillseq's (w, x, y, z), shape ``(..., 4)``."""
    return np.roll(np.asarray(q_xyzw, dtype=float), 1, axis=-1)


def to_xyzw(q: np.ndarray) -> np.ndarray:
    """Reorder (w, x, y, z) quaternions to scipy/ROS (x, y, z, w), shape ``(..., 4)``."""
    return np.roll(np.asarray(q, dtype=float), -1, axis=-1)


def make_continuous(q: np.ndarray) -> np.ndarray:
    """Flip signs along axis 0 so that consecutive quaternions have ``q_t · q_{t−1} ≥ 0`` (plots only).

    Shape ``(T, 4)`` → ``(T, 4)``; the orientations are unchanged (``q`` and ``−q`` are the same rotation).
    """
    q = np.array(q, dtype=float)
    signs = np.ones(len(q))
    for t in range(1, len(q)):
        signs[t] = signs[t - 1] * (1.0 if np.dot(q[t], q[t - 1]) >= 0 else -1.0)
    return q * signs[:, None]
