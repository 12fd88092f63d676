"""Duration probabilities of an HSMM: truncated, renormalized Gaussian pmfs (docs/theory.md §6.6).

The paper writes p_j(d) = N(d | μ_j^D, σ_j^D) inside eq. (3). Evaluated on the integer durations
d = 1..D_max and renormalized there, it becomes a proper pmf, which is what the Viterbi recursion of
:mod:`skillseq.planning.viterbi` needs (its scores are then true log-probabilities of paths).
"""

from __future__ import annotations

import math

import numpy as np

from skillseq import validation
from skillseq.errors import InvalidInput

#: D_max covers μ + this many standard deviations (docs/theory.md §6.6).
DURATION_SUPPORT_SIGMAS = 4.0


def _checked(duration_mean: object, duration_std: object) -> tuple[np.ndarray, np.ndarray]:
    mean = validation.as_array(duration_mean, "duration_mean", (), ndim=1)
    if mean.shape[0] == 0:
        raise InvalidInput(f"duration_mean: expected shape (K,) with K >= 1, got shape {mean.shape}")
    return mean, validation.positive_vector(duration_std, "duration_std", len(mean))


def max_duration(duration_mean: np.ndarray, duration_std: np.ndarray, horizon: int) -> int:
    """Largest duration D_max the duration table keeps (docs/theory.md §6.6, used by eq. (3)).

    D_max = min(T, max_k ⌈μ_D,k + 4 σ_D,k⌉), and at least 1.

    Args:
        duration_mean: (K,) mean durations μ_D in time steps.
        duration_std: (K,) standard deviations σ_D in time steps, > 0.
        horizon: T, the number of time steps of the plan (>= 1); no segment can be longer.
    Returns:
        D_max as a Python int.
    """
    mu, sigma = _checked(duration_mean, duration_std)
    steps = validation.horizon(horizon)
    longest = math.ceil(float(np.max(mu + DURATION_SUPPORT_SIGMAS * sigma)))
    # a (meaningless) mean below 1 step would give a non-positive support; one step is the minimum
    return max(1, min(steps, longest))


def duration_log_pmf(duration_mean: np.ndarray, duration_std: np.ndarray, horizon: int) -> np.ndarray:
    """Log pmf of every component's duration on d = 1..D_max (docs/theory.md §6.6; p_j(d) of eq. (3)).

    log p_k(d) = −½((d − μ_D,k)/σ_D,k)² − logsumexp_{d'=1..D_max}(−½((d' − μ_D,k)/σ_D,k)²),
    with D_max = :func:`max_duration` (μ, σ, T). Each row is a proper pmf on {1..D_max}: the Gaussian
    is truncated to that support and renormalized (a mean beyond D_max puts the mass near D_max).
    All entries are finite.

    Args:
        duration_mean: (K,) mean durations μ_D in time steps.
        duration_std: (K,) standard deviations σ_D in time steps, > 0.
        horizon: T, the number of time steps of the plan (>= 1).
    Returns:
        (K, D_max) array; column d − 1 holds log p_k(d).
    """
    mu, sigma = _checked(duration_mean, duration_std)
    support = max_duration(mu, sigma, horizon)
    durations = np.arange(1, support + 1, dtype=float)
    exponent = -0.5 * ((durations[None, :] - mu[:, None]) / sigma[:, None]) ** 2  # (K, D_max)
    # max-shifted logsumexp: far from the mean every exponent is hugely negative, and exp would
    # underflow to 0 without the shift
    peak = exponent.max(axis=1, keepdims=True)
    log_norm = peak + np.log(np.exp(exponent - peak).sum(axis=1, keepdims=True))
    return exponent - log_norm
