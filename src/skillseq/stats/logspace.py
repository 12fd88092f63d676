"""Log-space arithmetic: max-shifted logsumexp and log of probabilities with exact −inf for zeros."""

from __future__ import annotations

import numpy as np


def logsumexp(values: np.ndarray, axis: int | tuple[int, ...] | None = -1) -> np.ndarray:
    """``log Σ exp(values)`` along ``axis``, max-shifted; an all-(−inf) slice gives −inf (never NaN, no warning)."""
    values = np.asarray(values, dtype=float)
    shift = np.max(values, axis=axis, keepdims=True)
    shift = np.where(np.isfinite(shift), shift, 0.0)
    with np.errstate(divide="ignore"):
        total = np.log(np.sum(np.exp(values - shift), axis=axis, keepdims=True)) + shift
    return np.squeeze(total, axis=axis) if axis is not None else total.reshape(())


def log_probabilities(probabilities: np.ndarray) -> np.ndarray:
    """``log p`` with −inf where ``p = 0`` (no divide warning)."""
    with np.errstate(divide="ignore"):
        return np.log(np.asarray(probabilities, dtype=float))
