"""Kullback–Leibler divergences between Gaussians and GMMs, and the skill-transition weights of eq. (4).

Everything follows docs/theory.md §10:

* Euclidean Gaussians (d-dim), closed form
  ``KL(N₀‖N₁) = ½[tr(Σ₁⁻¹Σ₀) + (m₁−m₀)ᵀΣ₁⁻¹(m₁−m₀) − d + log det Σ₁ − log det Σ₀]``,
  evaluated with Cholesky factors (never an explicit inverse).
* Gaussians on R³×S³×Rᵐ, evaluated in the tangent space at the first argument's mean [decision, §10]:
  ``KL_M(N(μ₀,Σ₀)‖N(μ₁,Σ₁)) = KL(N(0,Σ₀) ‖ N(Log_{μ₀}(μ₁), Γ_{μ₁→μ₀} Σ₁ Γ_{μ₁→μ₀}ᵀ))``.
* GMMs (Hershey & Olsen 2007): the variational approximation ``D_var`` (default) and the matched bound
  ``D_mb``. Both equal the exact KL when each GMM has one component.
* The transition weights between a final component of Θ₁ and the initial components of Θ₂ (the paper's
  eq. (4)): a softmax of ``−c/τ`` over the initial components ("paper") or ``exp(−c/τ)`` unnormalized
  ("feasibility"), from a cost matrix of summed KL divergences.

GMM and pairwise functions accept either Euclidean Gaussians (means ``(..., d)``, covariances
``(..., d, d)``) or Gaussians on R³×S³×Rᵐ (points ``(..., 7+m)`` with tangent covariances
``(..., 6+m, 6+m)``); the space is read from the shapes (a mean one entry longer than the covariance
side is a manifold point).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from skillseq.errors import InvalidInput, NumericalError
from skillseq.geometry import manifold
from skillseq.stats import gaussian
from skillseq.stats.logspace import logsumexp

__all__ = [
    "kl_gaussian",
    "kl_manifold",
    "pairwise_kl",
    "kl_gmm_variational",
    "kl_gmm_matched",
    "transition_log_weights",
]

# --------------------------------------------------------------------------------------------------
# numerical helpers


def _cholesky(cov: np.ndarray, what: str) -> np.ndarray:
    """Lower Cholesky factors ``(..., d, d)`` via :func:`skillseq.stats.gaussian.cholesky` (regularized
    retry of docs/theory.md §3), with the failing argument named in the error."""
    try:
        return gaussian.cholesky(cov)
    except NumericalError as exc:
        raise NumericalError(f"{what}: {exc}") from None


def _check_gaussians(mean: np.ndarray, cov: np.ndarray, mean_dim: int, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Float arrays, finite, covariance square with side ``mean_dim`` (or ``mean_dim − 1`` on the manifold)."""
    mean = np.asarray(mean, dtype=float)
    cov = np.asarray(cov, dtype=float)
    if mean.ndim < 1 or cov.ndim < 2 or cov.shape[-1] != cov.shape[-2]:
        raise InvalidInput(f"{name}: expected means (..., D) and square covariances (..., d, d), "
                           f"got shapes {mean.shape} and {cov.shape}")
    if mean.shape[-1] != mean_dim or cov.shape[-1] not in (mean_dim, mean_dim - 1):
        raise InvalidInput(f"{name}: mean of size {mean.shape[-1]} does not fit covariance of shape "
                           f"{cov.shape[-2:]}")
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))):
        raise InvalidInput(f"{name}: non-finite values in mean or covariance")
    return mean, cov


def _is_manifold(mean_dim: int, cov_dim: int, name: str) -> bool:
    """True for manifold points (``D = d + 1 ≥ 7``), False for Euclidean means (``D = d``)."""
    if mean_dim == cov_dim:
        return False
    if mean_dim == cov_dim + 1 and mean_dim >= 7:
        return True
    raise InvalidInput(f"{name}: means of size {mean_dim} with {cov_dim}x{cov_dim} covariances are neither "
                       f"Euclidean (sizes equal) nor points of R3 x S3 x R^m (size = side + 1 >= 7)")


# --------------------------------------------------------------------------------------------------
# single Gaussians


def kl_gaussian(mean0: np.ndarray, cov0: np.ndarray, mean1: np.ndarray, cov1: np.ndarray) -> np.ndarray:
    """Closed-form ``KL(N(m₀,Σ₀) ‖ N(m₁,Σ₁))`` between Euclidean Gaussians (docs/theory.md §10), batched.

    ``KL = ½[tr(Σ₁⁻¹Σ₀) + δᵀΣ₁⁻¹δ − d + log det Σ₁ − log det Σ₀]`` with ``δ = m₁ − m₀``. With Cholesky
    factors ``Σᵢ = LᵢLᵢᵀ``: ``tr(Σ₁⁻¹Σ₀) = ‖L₁⁻¹L₀‖²_F``, ``δᵀΣ₁⁻¹δ = ‖L₁⁻¹δ‖²``,
    ``log det Σᵢ = 2 Σ log diag Lᵢ``.

    Args:
        mean0, mean1: means ``(..., d)``.
        cov0, cov1: covariances ``(..., d, d)``, symmetric positive definite (a nearly singular one is
            regularized as in docs/theory.md §3).
        All leading axes broadcast.
    Returns:
        KL values ``(...)`` in nats. Rounding can make the exact value 0 come out as −1e-16; results are
        clipped at 0 because the divergence is non-negative.
    """
    mean0 = np.asarray(mean0, dtype=float)
    mean1 = np.asarray(mean1, dtype=float)
    cov0 = np.asarray(cov0, dtype=float)
    cov1 = np.asarray(cov1, dtype=float)
    d = cov0.shape[-1]
    if (mean0.shape[-1:] != (d,) or mean1.shape[-1:] != (d,) or cov0.shape[-2:] != (d, d)
            or cov1.shape[-2:] != (d, d)):
        raise InvalidInput(f"kl_gaussian: inconsistent shapes mean0 {mean0.shape}, cov0 {cov0.shape}, "
                           f"mean1 {mean1.shape}, cov1 {cov1.shape}")
    chol0 = _cholesky(cov0, "kl_gaussian: cov0")
    chol1 = _cholesky(cov1, "kl_gaussian: cov1")
    batch = np.broadcast_shapes(mean0.shape[:-1], mean1.shape[:-1], cov0.shape[:-2], cov1.shape[:-2])
    chol0 = np.broadcast_to(chol0, batch + (d, d))
    chol1 = np.broadcast_to(chol1, batch + (d, d))
    delta = np.broadcast_to(mean1 - mean0, batch + (d,))
    # Triangular systems solved with a general batched solver: still a solve, never an inverse.
    whitened_cov = np.linalg.solve(chol1, chol0)                     # L₁⁻¹ L₀
    whitened_delta = np.linalg.solve(chol1, delta[..., None])[..., 0]  # L₁⁻¹ δ
    trace_term = np.sum(whitened_cov**2, axis=(-2, -1))
    mahalanobis = np.sum(whitened_delta**2, axis=-1)
    logdet0 = 2.0 * np.sum(np.log(np.diagonal(chol0, axis1=-2, axis2=-1)), axis=-1)
    logdet1 = 2.0 * np.sum(np.log(np.diagonal(chol1, axis1=-2, axis2=-1)), axis=-1)
    kl = 0.5 * (trace_term + mahalanobis - d + logdet1 - logdet0)
    return np.maximum(kl, 0.0)


def kl_manifold(mean0: np.ndarray, cov0: np.ndarray, mean1: np.ndarray, cov1: np.ndarray) -> np.ndarray:
    """``KL_M(N(μ₀,Σ₀) ‖ N(μ₁,Σ₁))`` on R³×S³×Rᵐ in the tangent space at μ₀ (docs/theory.md §10 [decision]), batched.

    ``KL_M = KL(N(0, Σ₀) ‖ N(Log_{μ₀}(μ₁), Γ_{μ₁→μ₀} Σ₁ Γ_{μ₁→μ₀}ᵀ))``: the second Gaussian is moved into
    μ₀'s tangent space (mean offset by Log, covariance by parallel transport, docs/theory.md §3) because the
    expectation in the KL is taken under the first one. It is invariant under a common frame action
    (``f_X`` on both means, ``A_X Σ A_Xᵀ`` on both covariances, docs/theory.md §4), since Log is equivariant
    (``Log_{f_X μ₀}(f_X μ₁) = A_X Log_{μ₀}(μ₁)``), Γ is unchanged and commutes with ``A_X``.

    Args:
        mean0, mean1: points ``(..., 7+m)`` ``[x, y, z, qw, qx, qy, qz, e...]`` (robot states m = 1, poses m = 0).
        cov0, cov1: tangent covariances ``(..., 6+m, 6+m)`` at μ₀ and μ₁. Leading axes broadcast.
    Returns:
        KL values ``(...)`` in nats.
    """
    mean0 = np.asarray(mean0, dtype=float)
    mean1 = np.asarray(mean1, dtype=float)
    cov0 = np.asarray(cov0, dtype=float)
    cov1 = np.asarray(cov1, dtype=float)
    if mean0.shape[-1:] == () or mean0.shape[-1] < 7:
        raise InvalidInput(f"kl_manifold: points of R3 x S3 x R^m have at least 7 entries, got shape {mean0.shape}")
    d = manifold.tangent_dim(mean0.shape[-1])
    if mean1.shape[-1] != mean0.shape[-1] or cov0.shape[-2:] != (d, d) or cov1.shape[-2:] != (d, d):
        raise InvalidInput(f"kl_manifold: inconsistent shapes mean0 {mean0.shape}, cov0 {cov0.shape}, "
                           f"mean1 {mean1.shape}, cov1 {cov1.shape} (points of size D need (D-1)x(D-1) "
                           f"covariances)")
    offset, cov1_at_mean0 = gaussian.seen_from(mean0, mean1, cov1)
    # Transport is orthogonal, but rounding breaks exact symmetry; symmetrize (docs/theory.md §3).
    cov1_at_mean0 = 0.5 * (cov1_at_mean0 + np.swapaxes(cov1_at_mean0, -1, -2))
    return kl_gaussian(np.zeros_like(offset), cov0, offset, cov1_at_mean0)


def pairwise_kl(means0: np.ndarray, covs0: np.ndarray, means1: np.ndarray, covs1: np.ndarray) -> np.ndarray:
    """Matrix ``K[a, b] = KL(N(means0[a], covs0[a]) ‖ N(means1[b], covs1[b]))``.

    Euclidean (means ``(A, d)``, covs ``(A, d, d)``) or on R³×S³×Rᵐ (means ``(A, 7+m)``, covs
    ``(A, 6+m, 6+m)``, :func:`kl_manifold`), decided from the shapes. Returns ``(A, B)``.
    """
    means0 = np.asarray(means0, dtype=float)
    means1 = np.asarray(means1, dtype=float)
    covs0 = np.asarray(covs0, dtype=float)
    covs1 = np.asarray(covs1, dtype=float)
    if means0.ndim != 2 or means1.ndim != 2 or covs0.ndim != 3 or covs1.ndim != 3:
        raise InvalidInput(f"pairwise_kl: expected means (A, D) and covariances (A, d, d), got "
                           f"{means0.shape}, {covs0.shape}, {means1.shape}, {covs1.shape}")
    on_manifold = _is_manifold(means0.shape[-1], covs0.shape[-1], "pairwise_kl")
    kl = kl_manifold if on_manifold else kl_gaussian
    # Broadcast (A, 1, ...) against (1, B, ...): one vectorized call for the whole matrix.
    return kl(means0[:, None], covs0[:, None], means1[None, :], covs1[None, :])


# --------------------------------------------------------------------------------------------------
# Gaussian mixtures (Hershey & Olsen 2007)


def _check_gmm(weights: np.ndarray, means: np.ndarray, covs: np.ndarray, name: str) -> tuple[np.ndarray, ...]:
    """Validate one GMM; returns (normalized weights ``(A,)``, means ``(A, D)``, covs ``(A, d, d)``)."""
    weights = np.asarray(weights, dtype=float)
    means = np.asarray(means, dtype=float)
    covs = np.asarray(covs, dtype=float)
    if weights.ndim != 1 or means.ndim != 2 or covs.ndim != 3:
        raise InvalidInput(f"{name}: expected weights (A,), means (A, D), covariances (A, d, d); got "
                           f"{weights.shape}, {means.shape}, {covs.shape}")
    if not (weights.shape[0] == means.shape[0] == covs.shape[0]) or weights.shape[0] == 0:
        raise InvalidInput(f"{name}: need the same positive number of weights, means and covariances; got "
                           f"{weights.shape[0]}, {means.shape[0]}, {covs.shape[0]}")
    _check_gaussians(means, covs, means.shape[-1], name)
    if not np.all(np.isfinite(weights)) or np.any(weights < 0) or weights.sum() <= 0:
        raise InvalidInput(f"{name}: weights must be finite, non-negative and not all zero, got {weights}")
    return weights / weights.sum(), means, covs


def _log(weights: np.ndarray) -> np.ndarray:
    """``log w`` with ``log 0 = −∞`` and no warning."""
    with np.errstate(divide="ignore"):
        return np.log(weights)


def kl_gmm_variational(weights_f: np.ndarray, means_f: np.ndarray, covs_f: np.ndarray,
                       weights_g: np.ndarray, means_g: np.ndarray, covs_g: np.ndarray) -> float:
    """Hershey–Olsen variational approximation ``D_var(f‖g)`` of the KL between two GMMs (docs/theory.md §10).

    With ``f = Σ_a π_a f_a`` and ``g = Σ_b ω_b g_b``:

        D_var(f‖g) = Σ_a π_a [ log Σ_{a'} π_{a'} e^{−KL(f_a‖f_{a'})} − log Σ_b ω_b e^{−KL(f_a‖g_b)} ],

    both inner sums by logsumexp. ``D_var(f‖f) = 0`` exactly, and for single components it is the exact
    KL. Unlike the true KL it can be slightly negative for general mixtures.

    Args:
        weights_f: ``(A,)`` non-negative (normalized here). means_f ``(A, D)``, covs_f ``(A, d, d)``:
            Euclidean (D = d) or points of R³×S³×Rᵐ with tangent covariances (D = d + 1).
        weights_g, means_g, covs_g: likewise with B components, same space.
    Returns:
        The divergence in nats (float).
    """
    pi, means_f, covs_f = _check_gmm(weights_f, means_f, covs_f, "kl_gmm_variational: f")
    omega, means_g, covs_g = _check_gmm(weights_g, means_g, covs_g, "kl_gmm_variational: g")
    _check_same_space(means_f, covs_f, means_g, covs_g, "kl_gmm_variational")
    kl_ff = pairwise_kl(means_f, covs_f, means_f, covs_f)   # (A, A)
    kl_fg = pairwise_kl(means_f, covs_f, means_g, covs_g)   # (A, B)
    log_self = logsumexp(_log(pi)[None, :] - kl_ff, axis=1)
    log_other = logsumexp(_log(omega)[None, :] - kl_fg, axis=1)
    # Components with π_a = 0 contribute nothing; skip them to keep 0·(anything) out of the sum.
    used = pi > 0
    return float(np.sum(pi[used] * (log_self[used] - log_other[used])))


def kl_gmm_matched(weights_f: np.ndarray, means_f: np.ndarray, covs_f: np.ndarray,
                   weights_g: np.ndarray, means_g: np.ndarray, covs_g: np.ndarray) -> float:
    """Hershey–Olsen matched bound ``D_mb(f‖g)`` (docs/theory.md §10).

    Each component of f is matched to ``m(a) = argmin_b [KL(f_a‖g_b) − log ω_b]``, then

        D_mb(f‖g) = Σ_a π_a [ KL(f_a‖g_{m(a)}) + log(π_a / ω_{m(a)}) ].

    Equals the exact KL for single components. Arguments and return value as
    :func:`kl_gmm_variational`.
    """
    pi, means_f, covs_f = _check_gmm(weights_f, means_f, covs_f, "kl_gmm_matched: f")
    omega, means_g, covs_g = _check_gmm(weights_g, means_g, covs_g, "kl_gmm_matched: g")
    _check_same_space(means_f, covs_f, means_g, covs_g, "kl_gmm_matched")
    kl_fg = pairwise_kl(means_f, covs_f, means_g, covs_g)                # (A, B)
    match = np.argmin(kl_fg - _log(omega)[None, :], axis=1)              # zero-weight g_b never matched
    matched_kl = kl_fg[np.arange(len(pi)), match]
    # Components with π_a = 0 contribute nothing (and log π_a = −∞ must not enter the sum).
    used = pi > 0
    terms = matched_kl[used] + np.log(pi[used]) - np.log(omega[match[used]])
    return float(np.sum(pi[used] * terms))


def _check_same_space(means_f: np.ndarray, covs_f: np.ndarray, means_g: np.ndarray, covs_g: np.ndarray,
                      name: str) -> None:
    if means_f.shape[-1] != means_g.shape[-1] or covs_f.shape[-1] != covs_g.shape[-1]:
        raise InvalidInput(f"{name}: f and g live in different spaces (means of size {means_f.shape[-1]} "
                           f"and {means_g.shape[-1]}, covariances {covs_f.shape[-1]} and {covs_g.shape[-1]})")


# --------------------------------------------------------------------------------------------------
# eq. (4): transitions between skills

TransitionMode = Literal["paper", "feasibility", "relative"]


def transition_log_weights(costs: np.ndarray, temperature: float = 1.0, mode: TransitionMode = "paper",
                           prune_below: float = 0.0) -> np.ndarray:
    """Log transition weights ``log ã(k_f, k_i)`` from a final component of Θ₁ to the initial ones of Θ₂.

    ``costs[f, i] = c(k_f, k_i) = Σ_{p ∈ P_c} D_var(Γ_T,₁^{(p)}(k_f) ‖ Γ_1,₂^{(p)}(k_i))`` (docs/theory.md §10).

    * ``mode="paper"`` (eq. (4)): ``ã(k_f, k_i) = exp(−c/τ) / Σ_{k'} exp(−c(k_f,k')/τ)``, a softmax over
      the initial components, computed by logsumexp; every row sums to 1.
    * ``mode="feasibility"``: ``ã = exp(−max(c, 0)/τ)`` without normalization, so every entry is ≤ 1 and a
      final component whose end matches no precondition passes on little mass. Costs are clipped at 0
      because a variational GMM divergence can be slightly negative, and only c ≥ 0 guarantees ã ≤ 1.
    * ``mode="relative"``: the feasibility weights divided by the largest row sum,
      ``ã = exp(−c/τ) / max_f Σ_i exp(−c(f, i)/τ)`` (in log space). Every path through the composed model
      crosses each junction once, so this scales all of them by the same factor and s* is that of
      "feasibility" (restrict_final=True); but the best-matching final component keeps its whole exit
      mass and every row still sums to ≤ 1, where "feasibility" underflows to zero transitions (an
      infeasible task) once every cost of the junction exceeds ~745 nats (float64), which happens with
      few or very consistent demonstrations.

    Pruning (paper §VI-C): entries with ``ã < prune_below`` become 0 (log weight −∞); in paper mode the
    row is then renormalized. In paper mode the largest entry of a row is never pruned, so rows keep
    summing to 1 (if ``prune_below`` exceeds it, only the maxima survive); in feasibility mode a whole row
    may be pruned, which marks the junction as infeasible.

    Args:
        costs: ``(n_final, n_initial)`` summed divergences; finite or +inf (+inf = never). In paper mode
            each row needs at least one finite cost.
        temperature: τ_KL > 0; 1 reproduces the paper, larger values soften the nearly hard softmax of
            tight Gaussians.
        mode: ``"paper"``, ``"feasibility"`` or ``"relative"``.
        prune_below: threshold τ_prune in [0, 1]; 0 disables pruning.
    Returns:
        ``(n_final, n_initial)`` log weights, −inf where the weight is 0.
    """
    costs = np.asarray(costs, dtype=float)
    if costs.ndim != 2 or costs.shape[1] == 0:
        raise InvalidInput(f"transition_log_weights: costs must be (n_final, n_initial) with n_initial >= 1, "
                           f"got shape {costs.shape}")
    if np.any(np.isnan(costs)) or np.any(costs == -np.inf):
        raise InvalidInput("transition_log_weights: costs contain NaN or -inf")
    if not (np.isfinite(temperature) and temperature > 0):
        raise InvalidInput(f"transition_log_weights: temperature must be positive, got {temperature}")
    if not (0.0 <= prune_below <= 1.0):
        raise InvalidInput(f"transition_log_weights: prune_below must be in [0, 1], got {prune_below}")
    if mode == "paper":
        finite_rows = np.any(np.isfinite(costs), axis=1)
        if not np.all(finite_rows):
            raise InvalidInput(f"transition_log_weights: rows {np.flatnonzero(~finite_rows).tolist()} have no "
                               f"finite cost, so the softmax of eq. (4) is undefined")
        scores = -costs / temperature
        log_weights = scores - logsumexp(scores, axis=1)[:, None]
        if prune_below > 0:
            keep = (log_weights >= np.log(prune_below)) | (log_weights == log_weights.max(axis=1, keepdims=True))
            log_weights = np.where(keep, log_weights, -np.inf)
            log_weights = log_weights - logsumexp(log_weights, axis=1)[:, None]
        return log_weights
    if mode in ("feasibility", "relative"):
        log_weights = -np.maximum(costs, 0.0) / temperature
        if mode == "relative" and np.any(np.isfinite(costs)):
            log_weights = log_weights - logsumexp(log_weights, axis=1).max()
        if prune_below > 0:
            log_weights = np.where(log_weights >= np.log(prune_below), log_weights, -np.inf)
        return log_weights
    raise InvalidInput(f"transition_log_weights: mode must be 'paper', 'feasibility' or 'relative', got {mode!r}")
