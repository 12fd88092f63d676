"""Checks on user-supplied arrays: shape, finiteness and unit quaternions.

Layout conventions (see docs/conventions.md): robot states are 8-vectors
``[x, y, z, qw, qx, qy, qz, gripper]``, object poses 7-vectors ``[x, y, z, qw, qx, qy, qz]``.
Quaternions within 1e-12 of unit norm are kept bit for bit (so files round-trip exactly), within 1e-3
they are renormalized, beyond that they are rejected.
"""

from __future__ import annotations

import numpy as np

from skillseq.errors import InvalidInput

QUATERNION_RENORMALIZE_TOL = 1e-3
QUATERNION_SLICE = slice(3, 7)


def as_array(value: object, name: str, trailing: tuple[int, ...], ndim: int | None = None,
             error: type[InvalidInput] = InvalidInput) -> np.ndarray:
    """Convert ``value`` to a float64 array whose last axes are ``trailing`` and whose entries are finite.

    Args:
        value: array-like input.
        name: how the input is called in error messages (e.g. ``"demo 3: robot"``).
        trailing: required sizes of the last axes, e.g. ``(8,)`` for robot states.
        ndim: required total number of axes (None: any number of leading batch axes).
        error: exception type to raise.
    Returns:
        A float64 copy of the input.
    """
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise error(f"{name}: cannot be read as a float array ({exc})") from None
    if ndim is not None and array.ndim != ndim:
        raise error(f"{name}: expected {ndim} axes with trailing shape {trailing}, got shape {array.shape}")
    if array.ndim < len(trailing) or array.shape[array.ndim - len(trailing):] != tuple(trailing):
        raise error(f"{name}: expected trailing shape {trailing}, got shape {array.shape}")
    bad = ~np.isfinite(array)
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        raise error(f"{name}: non-finite value {array[index]} at index {index}")
    return array


def checked_quaternions(array: np.ndarray, name: str, error: type[InvalidInput] = InvalidInput) -> np.ndarray:
    """Renormalize the quaternion block ``array[..., 3:7]`` in place after checking its norm.

    Raises ``error`` naming the first sample whose quaternion norm differs from 1 by more than 1e-3.
    """
    quaternions = array[..., QUATERNION_SLICE]
    norms = np.linalg.norm(quaternions, axis=-1)
    deviation = np.abs(norms - 1.0)
    if np.any(deviation > QUATERNION_RENORMALIZE_TOL):
        index = tuple(int(i) for i in np.argwhere(deviation > QUATERNION_RENORMALIZE_TOL)[0])
        raise error(f"{name}: quaternion at index {index} has norm {norms[index]:.6g}, expected 1 "
                    f"(accepted within {QUATERNION_RENORMALIZE_TOL:g})")
    off = deviation > 1e-12
    array[off, QUATERNION_SLICE] = quaternions[off] / norms[off][:, None]
    return array


def robot_states(value: object, name: str, ndim: int | None = None,
                 error: type[InvalidInput] = InvalidInput) -> np.ndarray:
    """Validated robot states ``(..., 8)``: finite, unit quaternion (renormalized)."""
    return checked_quaternions(as_array(value, name, (8,), ndim, error), name, error)


def object_poses(value: object, name: str, ndim: int | None = None,
                 error: type[InvalidInput] = InvalidInput) -> np.ndarray:
    """Validated object poses ``(..., 7)``: finite, unit quaternion (renormalized)."""
    return checked_quaternions(as_array(value, name, (7,), ndim, error), name, error)
