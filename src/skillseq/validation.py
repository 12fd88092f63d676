"""The library's checks of user-supplied values: arrays (shape, finiteness, unit quaternions, log-probability
tables), numbers and horizons. Every check raises :class:`skillseq.errors.InvalidInput` (or the error class
given) naming the input, and returns a float64 copy or the checked number.

Layout conventions (docs/theory.md, "Conventions"): robot states are 8-vectors
``[x, y, z, qw, qx, qy, qz, gripper]``, object poses 7-vectors ``[x, y, z, qw, qx, qy, qz]``.
Quaternions within 1e-12 of unit norm are kept bit for bit (so files round-trip exactly), within 1e-3
they are renormalized, beyond that they are rejected.

Scalars (:func:`integer`, :func:`real`, :func:`text`, :func:`horizon`, :func:`period`) are checked for
type as well as range: a bool is not an integer, a string is not a number, and a float is not a number
of steps. The limits below keep every computation bounded in memory and time and away from float
overflow; docs/file-formats.md ("Limits") lists them.
"""

from __future__ import annotations

import math
import numbers
import operator
from collections.abc import Mapping

import numpy as np

from skillseq.errors import InvalidInput

QUATERNION_RENORMALIZE_TOL = 1e-3
QUATERNION_SLICE = slice(3, 7)

LOG_PROBABILITY_TOLERANCE = 1e-9
"""Log-probabilities may exceed 0 by this much (rounding in log(Σ p) of normalized tables)."""

MAX_HORIZON = 20_000
"""Longest plan or reproduction in time steps (400 s at 50 Hz; the paper's longest task is 521 steps).
The Viterbi tables grow with T·K·D_max, so a longer horizon is refused rather than run for minutes."""

MAX_COORDINATE = 1e6
"""Largest magnitude of a position or gripper coordinate (metres): squares of larger values approach
float64 overflow in covariances and LQT costs."""

MIN_PERIOD, MAX_PERIOD = 1e-6, 60.0
"""Accepted range of a sampling period ``dt`` in seconds (1 MHz .. one sample a minute)."""

MAX_INDEX = 2**31 - 1
"""Largest component or array index read from a file (numpy indexes with int64; far beyond any model)."""

MAX_SEED = 2**63 - 1
"""Seeds are integers in ``0..MAX_SEED`` (what :func:`numpy.random.default_rng` takes as one int64)."""



def float_array(value: object, name: str, error: type[InvalidInput] = InvalidInput) -> np.ndarray:
    """``value`` as a float64 copy, or ``error`` naming ``name`` when it cannot be read as real numbers
    (strings, mappings, None and complex arrays are refused rather than parsed or truncated)."""
    if isinstance(value, (str, bytes, Mapping)) or value is None:
        raise error(f"{name}: expected an array of numbers, got {_shown(value)}")
    kind = getattr(getattr(value, "dtype", None), "kind", None)
    if kind is not None and kind not in "biuf":
        raise error(f"{name}: expected real numbers, got dtype {value.dtype}")
    try:
        return np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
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


def bounded_coordinates(array: np.ndarray, name: str, error: type[InvalidInput] = InvalidInput) -> np.ndarray:
    """Refuse entries of magnitude above :data:`MAX_COORDINATE` (positions, gripper; quaternions are unit)."""
    large = np.abs(array) > MAX_COORDINATE
    if large.any():
        index = tuple(int(i) for i in np.argwhere(large)[0])
        raise error(f"{name}: value {array[index]:.6g} at index {index} exceeds the coordinate limit "
                    f"{MAX_COORDINATE:g} (metres)")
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
    """Validated robot states ``(..., 8)``: finite, coordinates within :data:`MAX_COORDINATE`, unit quaternion
    (renormalized)."""
    array = bounded_coordinates(as_array(value, name, (8,), ndim, error), name, error)
    return checked_quaternions(array, name, error)


def object_poses(value: object, name: str, ndim: int | None = None,
                 error: type[InvalidInput] = InvalidInput) -> np.ndarray:
    """Validated object poses ``(..., 7)``: finite, coordinates within :data:`MAX_COORDINATE`, unit quaternion
    (renormalized)."""
    array = bounded_coordinates(as_array(value, name, (7,), ndim, error), name, error)
    return checked_quaternions(array, name, error)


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
    """``value`` as a finite float ``> 0`` (``≥ 0`` with ``allow_zero``); bools and strings are refused."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Real, np.floating, np.integer)):
        raise InvalidInput(f"{name}: expected a real number, got {_shown(value)}")
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        raise InvalidInput(f"{name}: expected a real number, got {_shown(value)}") from None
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


# --------------------------------------------------------------------------------------------------
# scalars and containers


def integer(value: object, name: str, low: int | None = None, high: int | None = None,
            error: type[InvalidInput] = InvalidInput) -> int:
    """``value`` as a Python int in ``low..high`` (inclusive); bools, floats and strings are refused."""
    number = _index(value)
    if number is None:
        raise error(f"{name}: expected an integer, got {_shown(value)}")
    if (low is not None and number < low) or (high is not None and number > high):
        bounds = f"in {low}..{high}" if low is not None and high is not None else (
            f">= {low}" if low is not None else f"<= {high}")
        raise error(f"{name}: must be an integer {bounds}, got {number}")
    return number


def real(value: object, name: str, low: float | None = None, high: float | None = None, *,
         open_low: bool = False, error: type[InvalidInput] = InvalidInput) -> float:
    """``value`` as a finite Python float in ``[low, high]`` (``(low, high]`` with ``open_low``).

    Integers are accepted (they are exact reals); bools, strings, None and non-finite values are refused.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Real, np.floating, np.integer)):
        raise error(f"{name}: expected a real number, got {_shown(value)}")
    try:
        number = float(value)
    except OverflowError:  # an int beyond float64
        raise error(f"{name}: {value} overflows a float64") from None
    if not np.isfinite(number):
        raise error(f"{name}: expected a finite number, got {number}")
    if low is not None and (number < low or (open_low and number == low)):
        raise error(f"{name}: must be {'>' if open_low else '>='} {low:g}, got {number:g}")
    if high is not None and number > high:
        raise error(f"{name}: must be <= {high:g}, got {number:g}")
    return number


def text(value: object, name: str, error: type[InvalidInput] = InvalidInput, *, empty: bool = True) -> str:
    """``value`` if it is a str (non-empty unless ``empty``)."""
    if not isinstance(value, str):
        raise error(f"{name}: expected a string, got {_shown(value)}")
    if not empty and not value:
        raise error(f"{name}: must not be empty")
    return value


def names(value: object, name: str, error: type[InvalidInput] = InvalidInput, noun: str = "an entry") -> tuple[str, ...]:
    """A list of distinct, non-empty strings (a single string is not a list of names)."""
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, (list, tuple)):
        raise error(f"{name}: expected a list of names, got {_shown(value)}")
    checked = tuple(text(item, f"{name}[{i}]", error, empty=False) for i, item in enumerate(value))
    if len(set(checked)) != len(checked):
        raise error(f"{name}: {list(checked)} names {noun} twice")
    return checked


def mapping(value: object, name: str, error: type[InvalidInput] = InvalidInput) -> Mapping:
    """``value`` if it is a mapping (a dict, not a list of pairs or a string)."""
    if not isinstance(value, Mapping):
        raise error(f"{name}: expected a mapping (e.g. a dict), got {_shown(value)}")
    return value


def flag(value: object, name: str, error: type[InvalidInput] = InvalidInput) -> bool:
    """``value`` if it is a bool (numpy's included); 0, 1 and strings are refused."""
    if not isinstance(value, (bool, np.bool_)):
        raise error(f"{name}: expected True or False, got {_shown(value)}")
    return bool(value)


def horizon(value: object, name: str = "horizon", error: type[InvalidInput] = InvalidInput) -> int:
    """A number of time steps in ``1..MAX_HORIZON``; the error names the limit."""
    steps = _index(value)
    if steps is None or not 1 <= steps <= MAX_HORIZON:
        raise error(f"{name}: expected a positive integer number of time steps, at most MAX_HORIZON = "
                    f"{MAX_HORIZON}; got {_shown(value) if steps is None else steps}")
    return steps


def period(value: object, name: str = "dt", error: type[InvalidInput] = InvalidInput) -> float:
    """A sampling period in seconds within ``[MIN_PERIOD, MAX_PERIOD]``."""
    return real(value, f"{name} (seconds)", MIN_PERIOD, MAX_PERIOD, error=error)


def seed(value: object, name: str = "seed", error: type[InvalidInput] = InvalidInput) -> int:
    """A seed in ``0..MAX_SEED``."""
    return integer(value, name, 0, MAX_SEED, error)


def real_array(value: object, name: str, shape: tuple[int | None, ...], error: type[InvalidInput] = InvalidInput,
               kinds: str = "f") -> np.ndarray:
    """A stored array as float64, refusing dtypes outside ``kinds`` (``"f"`` float; ``"iu"`` integers; no
    complex, bool or strings) and shapes other than ``shape`` (None = any size on that axis)."""
    array = np.asarray(value)
    if array.dtype.kind not in kinds or array.dtype.fields is not None:
        wanted = {"f": "a real floating", "iu": "an integer"}.get(kinds, kinds)
        raise error(f"{name}: expected {wanted} dtype, got {array.dtype}")
    if array.ndim != len(shape) or any(s is not None and s != v for s, v in zip(shape, array.shape)):
        raise error(f"{name}: expected shape {tuple('*' if s is None else s for s in shape)}, got {array.shape}")
    if kinds == "iu":
        return array.astype(np.int64)
    return array.astype(np.float64)


def _index(value: object) -> int | None:
    """``value`` as a Python int if it is an integer (Python's or numpy's, not a bool), else None."""
    if isinstance(value, (bool, np.bool_)):
        return None
    try:
        return operator.index(value)
    except TypeError:
        return None


def _shown(value: object) -> str:
    """A short description of a wrong value for an error message."""
    shown = repr(value)
    if len(shown) > 60:
        shown = shown[:57] + "..."
    return f"{type(value).__name__} {shown}"
