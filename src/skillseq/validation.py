"""The library's checks of user-supplied values: arrays (shape, finiteness, unit quaternions, log-probability
tables), numbers and horizons. Every check raises :class:`skillseq.errors.InvalidInput` (or the error class
given) naming the input, and returns a float64 copy or the checked number.

Layout conventions (docs/theory.md, "Conventions"): robot states are 8-vectors
``[x, y, z, qw, qx, qy, qz, gripper]``, object poses 7-vectors ``[x, y, z, qw, qx, qy, qz]``.
Quaternions within 1e-12 of unit norm are kept bit for bit (so files round-trip exactly), within 1e-3
they are renormalized, beyond that they are rejected.
"""

from __future__ import annotations

import numpy as np

import math
import operator

from skillseq.errors import InvalidInput

QUATERNION_RENORMALIZE_TOL = 1e-3
QUATERNION_SLICE = slice(3, 7)

LOG_PROBABILITY_TOLERANCE = 1e-9
"""Log-probabilities may exceed 0 by this much (rounding in log(Σ p) of normalized tables)."""


def float_array(value: object, name: str, error: type[InvalidInput] = InvalidInput) -> np.ndarray:
    """``value`` as a float64 copy, or ``error`` naming ``name`` when it cannot be read as numbers."""
    try:
        return np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise error(f"{name}: cannot be read as a float array ({exc})") from None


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
    array = float_array(value, name, error)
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


def log_table(value: object, name: str, shape: tuple[int | None, ...], meaning: str,
              log_probability: bool) -> np.ndarray:
    """Float64 copy of a table of logarithms after checking its shape (None = any size ≥ 1) and entries.

    −inf (probability 0) is allowed everywhere; NaN and +inf are not. Tables of log-probabilities must
    not exceed 0 (by more than :data:`LOG_PROBABILITY_TOLERANCE`), which catches probabilities passed where
    their logarithm is expected. ``meaning`` says in words what the shape stands for.
    """
    array = float_array(value, name)
    shape_text = "(" + ", ".join("?" if n is None else str(n) for n in shape) + ("," if len(shape) == 1 else "") + ")"
    if array.ndim != len(shape) or any(
            (n is None and m < 1) or (n is not None and m != n) for n, m in zip(shape, array.shape)):
        raise InvalidInput(f"{name}: expected shape {shape_text} ({meaning}), got shape {array.shape}")
    bad = np.isnan(array) | (array == np.inf)
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        raise InvalidInput(f"{name}: {array[index]} at index {index}; entries must be finite or -inf")
    if log_probability and array.size and np.max(array) > LOG_PROBABILITY_TOLERANCE:
        index = tuple(int(i) for i in np.argwhere(array > LOG_PROBABILITY_TOLERANCE)[0])
        raise InvalidInput(f"{name}: {array[index]} at index {index} is not a log-probability (must be <= 0); "
                           "pass np.log of the probabilities")
    return array


def positive_vector(value: object, name: str, length: int | None = None) -> np.ndarray:
    """A float64 vector ``(K,)`` (K ≥ 1, or exactly ``length``) of finite entries > 0."""
    array = as_array(value, name, (), ndim=1)
    if array.shape[0] == 0 or (length is not None and array.shape[0] != length):
        expected = "K >= 1" if length is None else f"K = {length}"
        raise InvalidInput(f"{name}: expected shape (K,) with {expected}, got shape {array.shape}")
    if np.any(array <= 0.0):
        index = int(np.flatnonzero(array <= 0.0)[0])
        raise InvalidInput(f"{name}: entries must be > 0, got {array[index]} at index {index}")
    return array


def positive_number(value: object, name: str, allow_zero: bool = False) -> float:
    """``value`` as a finite float ``> 0`` (``≥ 0`` with ``allow_zero``)."""
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InvalidInput(f"{name}: expected a real number, got {value!r}") from None
    if not math.isfinite(number) or number < 0 or (number == 0 and not allow_zero):
        bound = "≥ 0" if allow_zero else "> 0"
        raise InvalidInput(f"{name}: expected a finite number {bound}, got {value!r}")
    return number


def positive_integer(value: object, name: str, what: str = "") -> int:
    """``value`` as a Python int ≥ 1 (Python and numpy integers; not bool, not floats); ``what`` names the unit."""
    message = f"{name}: expected a positive integer{' number of ' + what if what else ''}, got {value!r}"
    if isinstance(value, bool):
        raise InvalidInput(message)
    try:
        number = operator.index(value)  # type: ignore[arg-type]
    except TypeError:
        raise InvalidInput(message) from None
    if number < 1:
        raise InvalidInput(message)
    return number


def horizon(value: object) -> int:
    """A planning horizon T: a positive integer number of time steps."""
    return positive_integer(value, "horizon", "time steps")
