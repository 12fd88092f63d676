"""Duration probabilities of an HSMM: truncated, renormalized Gaussian pmfs (docs/theory.md §6.6).

The paper writes p_j(d) = N(d | μ_j^D, σ_j^D) inside eq. (3). Evaluated on the integer durations
d within μ ± 4σ (and 1..T) and renormalized there, it becomes a proper pmf, which is what the Viterbi recursion of
:mod:`skillseq.planning.viterbi` needs (its scores are then true log-probabilities of paths).
"""

from __future__ import annotations

import numpy as np

from skillseq import validation
from skillseq.errors import InvalidInput

#: each component's pmf keeps the durations within μ ± this many standard deviations.
DURATION_SUPPORT_SIGMAS = 4.0


def _checked(duration_mean: object, duration_std: object) -> tuple[np.ndarray, np.ndarray]:
    mean = validation.as_array(duration_mean, "duration_mean", (), ndim=1)
    if mean.shape[0] == 0:
        raise InvalidInput(f"duration_mean: expected shape (K,) with K >= 1, got shape {mean.shape}")
    return mean, validation.positive_vector(duration_std, "duration_std", len(mean))


def duration_support(duration_mean: np.ndarray, duration_std: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """The durations each component's pmf keeps: ``lo_k ≤ d ≤ hi_k`` (docs/theory.md §6.6; p_j(d) of eq. (3)).

    hi_k = min(T, ⌈μ_D,k + 4 σ_D,k⌉), lo_k = max(1, ⌈μ_D,k − 4 σ_D,k⌉), and 1 ≤ lo_k ≤ hi_k (a mean beyond
    T keeps the single duration T; a meaningless mean below 1 step keeps d = 1). The Gaussian outside μ ± 4σ
    holds less than 7·10⁻⁵ of its mass; dropping it lets the Viterbi recursion skip those durations.

    Args:
        duration_mean: (K,) mean durations μ_D in time steps.
        duration_std: (K,) standard deviations σ_D in time steps, > 0.
        horizon: T, the number of time steps of the plan (>= 1); no segment can be longer.
    Returns:
        ``lo (K,)``, ``hi (K,)`` int64, 1-based durations, both inclusive.
    """
    mu, sigma = _checked(duration_mean, duration_std)
    steps = validation.horizon(horizon)
    hi = np.clip(np.ceil(mu + DURATION_SUPPORT_SIGMAS * sigma), 1, steps).astype(np.int64)
    lo = np.clip(np.ceil(mu - DURATION_SUPPORT_SIGMAS * sigma), 1, None).astype(np.int64)
    return np.minimum(lo, hi), hi


def max_duration(duration_mean: np.ndarray, duration_std: np.ndarray, horizon: int) -> int:
    """Largest duration D_max any component keeps: ``max_k hi_k`` of :func:`duration_support`.

    D_max = min(T, max_k ⌈μ_D,k + 4 σ_D,k⌉), and at least 1.

    Args:
        duration_mean: (K,) mean durations μ_D in time steps.
        duration_std: (K,) standard deviations σ_D in time steps, > 0.
        horizon: T, the number of time steps of the plan (>= 1); no segment can be longer.
    Returns:
        D_max as a Python int.
    """
    return int(duration_support(duration_mean, duration_std, horizon)[1].max())


def duration_log_pmf(duration_mean: np.ndarray, duration_std: np.ndarray, horizon: int) -> np.ndarray:
    """Log pmf of every component's duration on d = 1..D_max (docs/theory.md §6.6; p_j(d) of eq. (3)).

    log p_k(d) = −½((d − μ_D,k)/σ_D,k)² − logsumexp_{d'=lo_k..hi_k}(−½((d' − μ_D,k)/σ_D,k)²) for
    lo_k ≤ d ≤ hi_k (:func:`duration_support`) and −inf outside, with D_max = :func:`max_duration`. Each
    row is a proper pmf on its support: the Gaussian truncated to μ ± 4σ within 1..T and renormalized (a
    mean beyond T puts the mass at T).

    Args:
        duration_mean: (K,) mean durations μ_D in time steps.
        duration_std: (K,) standard deviations σ_D in time steps, > 0.
        horizon: T, the number of time steps of the plan (>= 1).
    Returns:
        (K, D_max) array; column d − 1 holds log p_k(d).
    """
    mu, sigma = _checked(duration_mean, duration_std)
    lo, hi = duration_support(mu, sigma, horizon)
    durations = np.arange(1, int(hi.max()) + 1, dtype=float)
    exponent = -0.5 * ((durations[None, :] - mu[:, None]) / sigma[:, None]) ** 2  # (K, D_max)
    exponent[(durations[None, :] < lo[:, None]) | (durations[None, :] > hi[:, None])] = -np.inf
    # max-shifted logsumexp: far from the mean every exponent is hugely negative, and exp would
    # underflow to 0 without the shift
    peak = exponent.max(axis=1, keepdims=True)
    log_norm = peak + np.log(np.exp(exponent - peak).sum(axis=1, keepdims=True))
    return exponent - log_norm
