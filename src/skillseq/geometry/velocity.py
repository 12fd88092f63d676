"""Velocities of trajectories on R³ × S³ × Rᵐ: the tangent-bundle features of docs/theory.md §6.7.

The velocity of a sampled trajectory ``x_1 … x_T`` (period Δt) at ``x_t`` is the central difference in the
tangent space at ``x_t``, one-sided at the ends:

    v_t = (Log_{x_t}(x_{t+1}) − Log_{x_t}(x_{t−1})) / (2Δt),   v_1 = Log_{x_1}(x_2)/Δt,   v_T = −Log_{x_T}(x_{T−1})/Δt,

in the left-trivialized (body) coordinates of :mod:`skillseq.geometry.manifold`: linear velocity in m/s,
the body angular velocity in S³-rad/s (half the rotation rate in rad/s), the gripper's rate in m/s. It is
exact for a constant body twist ``x_t = Exp_{x_1}((t − 1) Δt w)`` and for positions quadratic in time.

A frame X = (t, q) acts on velocities by the same constant Jacobian as on tangent vectors,
``A_X = blockdiag(R(q), I₃, I_m)`` (:func:`skillseq.geometry.frames.tangent_jacobian`): the linear velocity
rotates with the frame and does not translate; the body angular velocity and the gripper rate are the same
in every frame, because ``(q_X q_t)* (q_X q_{t+1}) = q_t* q_{t+1}``.
"""

from __future__ import annotations

import numpy as np

from skillseq.errors import InvalidInput
from skillseq.geometry import frames, manifold


def tangent_velocities(states: np.ndarray, dt: float) -> np.ndarray:
    """Velocities ``(T, d)`` of a trajectory ``(T, n)`` (n = 8 robot states, 7 poses) sampled every ``dt`` s.

    A single sample has velocity zero. Raises :class:`InvalidInput` for fewer than one sample or a
    non-positive ``dt``.
    """
    states = np.asarray(states, dtype=float)
    if states.ndim != 2 or states.shape[0] < 1 or states.shape[1] < 7:
        raise InvalidInput(f"states: expected a trajectory (T >= 1, 7 or 8 columns), got shape {states.shape}")
    if not dt > 0:
        raise InvalidInput(f"dt: expected a positive sampling period in seconds, got {dt!r}")
    velocities = np.zeros((states.shape[0], states.shape[1] - 1))
    if states.shape[0] < 2:
        return velocities
    forward = manifold.log(states[:-1], states[1:])       # Log_{x_t}(x_{t+1}), t = 1..T−1
    backward = manifold.log(states[1:], states[:-1])      # Log_{x_{t+1}}(x_t)
    velocities[0] = forward[0] / dt
    velocities[-1] = -backward[-1] / dt
    velocities[1:-1] = (forward[1:] - backward[:-1]) / (2.0 * dt)
    return velocities


def velocities_to_world(frame: np.ndarray, velocities: np.ndarray) -> np.ndarray:
    """Velocities ``(..., d)`` seen in a frame ``(..., 7)`` expressed in the world: ``A_X v``."""
    velocities = np.asarray(velocities, dtype=float)
    jacobian = frames.tangent_jacobian(frame, velocities.shape[-1] + 1)
    return (jacobian @ velocities[..., None])[..., 0]


def velocities_to_local(frame: np.ndarray, velocities: np.ndarray) -> np.ndarray:
    """World velocities ``(..., d)`` seen in a frame ``(..., 7)``: ``A_Xᵀ v``."""
    velocities = np.asarray(velocities, dtype=float)
    jacobian = frames.tangent_jacobian(frame, velocities.shape[-1] + 1)
    return (np.swapaxes(jacobian, -1, -2) @ velocities[..., None])[..., 0]
