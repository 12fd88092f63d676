"""Frames (task parameters): object poses acting on robot states and poses by rigid motion.

A frame is the world pose ``X = (t, q)`` of an entity, a 7-vector ``[x, y, z, qw, qx, qy, qz]``.
It acts on a point ``x = (p, q_x, e)`` of R³ × S³ × Rᵐ (docs/theory.md §4):

    f_X(x)   = (R(q) p + t,  q ⊗ q_x,  e)            (local → world)
    f_X⁻¹(x) = (R(q)ᵀ (p − t),  q* ⊗ q_x,  e)        (world → local)

In left-trivialized tangent coordinates the action is exactly linear:
``Log_{f_X(μ)}(f_X(x)) = A_X Log_μ(x)`` with the constant ``A_X = blockdiag(R(q), I₃, I_m)``,
the paper's A^(p). The global frame ``g`` is :data:`IDENTITY_POSE`.
"""

from __future__ import annotations

import numpy as np

from skillseq.geometry import quaternion
from skillseq.geometry.manifold import ORIENTATION, POSITION, tangent_dim

IDENTITY_POSE = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])


def to_world(frame: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``f_X(x)``: express local points in the world; frame ``(..., 7)``, points ``(..., 7+m)`` → ``(..., 7+m)``."""
    frame = np.asarray(frame, dtype=float)
    x = np.asarray(x, dtype=float)
    position = quaternion.rotate(frame[..., ORIENTATION], x[..., POSITION]) + frame[..., POSITION]
    orientation = quaternion.normalize(quaternion.multiply(frame[..., ORIENTATION], x[..., ORIENTATION]))
    shape = np.broadcast_shapes(frame.shape[:-1], x.shape[:-1])
    return np.concatenate([np.broadcast_to(position, shape + (3,)), np.broadcast_to(orientation, shape + (4,)),
                           np.broadcast_to(x[..., 7:], shape + (x.shape[-1] - 7,))], axis=-1)


def to_local(frame: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``f_X⁻¹(x)``: express world points in the frame; frame ``(..., 7)``, points ``(..., 7+m)`` → ``(..., 7+m)``."""
    return to_world(inverse(frame), x)


def compose(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """``X₁ ∘ X₂ = (R(q₁) t₂ + t₁, q₁ ⊗ q₂)`` so that ``f_{X₁} ∘ f_{X₂} = f_{X₁∘X₂}``; poses ``(..., 7)``."""
    return to_world(first, second)


def inverse(frame: np.ndarray) -> np.ndarray:
    """``X⁻¹ = (−R(q)ᵀ t, q*)``, poses ``(..., 7)``."""
    frame = np.asarray(frame, dtype=float)
    conjugate = quaternion.conjugate(frame[..., ORIENTATION])
    return np.concatenate([-quaternion.rotate(conjugate, frame[..., POSITION]), conjugate], axis=-1)


def tangent_jacobian(frame: np.ndarray, point_dim: int = 8) -> np.ndarray:
    """The paper's ``A^(p) = blockdiag(R(q), I₃, I_m)`` for points of size ``point_dim``; frame ``(..., 7)``.

    Returns ``(..., d, d)`` with ``d = point_dim − 1``. A covariance in the frame maps to the world as
    ``A Σ Aᵀ``; a world covariance to the frame as ``Aᵀ Σ A``.
    """
    frame = np.asarray(frame, dtype=float)
    d = tangent_dim(point_dim)
    jacobian = np.broadcast_to(np.eye(d), frame.shape[:-1] + (d, d)).copy()
    jacobian[..., POSITION, POSITION] = quaternion.to_matrix(frame[..., ORIENTATION])
    return jacobian


def pose_of(state: np.ndarray) -> np.ndarray:
    """The pose part ``[x, y, z, qw, qx, qy, qz]`` of robot states ``(..., 8)`` → ``(..., 7)``."""
    return np.asarray(state, dtype=float)[..., :7]
