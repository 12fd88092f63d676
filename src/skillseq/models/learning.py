"""Learning a TP-HSMM from demonstrations in several frames (docs/theory.md §6.3–§6.5).

1. Initialize hard assignments (k-bins for one branch, k-means++ for several; :mod:`.initialization`)
   and per-frame Gaussians from them.
2. TP-HMM Baum–Welch in log space; the emission of component k is the product over frames,
   ``log b_k(t) = Σ_p log N_M(ξ_t^(p) | μ_k^(p), Σ_k^(p))``; M-step with weighted Karcher means.
3. Viterbi-decode every demonstration, run-length encode it, and count initial components,
   transitions between different components, exits and segment durations: this gives π, a (zero
   diagonal), ε and the Gaussian durations of the HSMM. Components never visited are removed.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from skillseq import validation
from skillseq.errors import InvalidInput, NotEnoughData
from skillseq.models import hmm
from skillseq.models.initialization import FEATURE_SCALINGS, kbins_labels, kmeans_labels, sample_features
from skillseq.models.tphsmm import MIN_DURATION_STD, TPHSMM, Provenance
from skillseq.stats import gaussian

DEFAULT_MIN_DURATION_STD = 2.0
"""σ_min in time steps: σ_D = sqrt(var(D) + σ_min²) (docs/theory.md §6.5)."""

MAX_ITERATIONS = 100_000
"""Largest ``max_iterations`` of EM accepted."""


TRANSITION_FLOOR = 1e-8
"""HMM transitions below this are set to 0 after each M-step (rows renormalized)."""

KARCHER_STEPS_PER_M_STEP = 3
"""Gauss–Newton steps of the warm-started Karcher means in each M-step (a generalized EM step)."""


class LearningWarning(UserWarning):
    """A learning diagnostic: a component died or EM stopped before convergence."""


@dataclass(frozen=True)
class LearningResult:
    """A learned model with its diagnostics.

    Attributes:
        model: the TP-HSMM.
        log_likelihoods: ``(I,)`` total log-likelihood Σ_m log p(ξ^m) after each E-step.
        sequences: decoded component sequence ``(T_m,)`` of every demonstration (indices of ``model``).
        converged: whether the relative log-likelihood gain fell below the tolerance.
    """

    model: TPHSMM
    log_likelihoods: np.ndarray
    sequences: tuple[np.ndarray, ...]
    converged: bool


@dataclass(frozen=True, eq=False)
class LearningOptions:
    """How EM is run and how the HSMM is read off it (the defaults need no tuning for the e-bike skills).

    Attributes:
        max_iterations, tol: EM stops when the gain is below ``tol·|LL|`` after ≥ 5 iterations, or after
            ``max_iterations``.
        regularization: per tangent coordinate variance floor ``(7,)``.
        min_duration_std: σ_min of the durations, in steps.
        feature_scaling: ``"column"`` or ``"block"``, how the k-means++ features of a multi-branch skill are
            scaled (:func:`skillseq.models.initialization.sample_features`).
    """

    max_iterations: int = 100
    tol: float = 1e-5
    regularization: np.ndarray = field(default_factory=lambda: gaussian.TRAJECTORY_REGULARIZATION.copy())
    min_duration_std: float = DEFAULT_MIN_DURATION_STD
    feature_scaling: str = "column"

    def __post_init__(self) -> None:
        validation.integer(self.max_iterations, "max_iterations", 1, MAX_ITERATIONS)
        validation.real(self.tol, "tol", 0.0)
        regularization = validation.as_array(self.regularization, "regularization", (7,), ndim=1)
        floor = gaussian.COVARIANCE_EIGENVALUE_RANGE[0]
        if np.any(regularization < floor):
            raise InvalidInput(f"regularization: expected 7 variance floors >= {floor:g} (a model with a singular "
                               f"covariance could not be saved and loaded), got {regularization.tolist()}")
        object.__setattr__(self, "regularization", regularization)
        validation.real(self.min_duration_std, "min_duration_std (steps)", MIN_DURATION_STD, validation.MAX_HORIZON)
        if not isinstance(self.feature_scaling, str) or self.feature_scaling not in FEATURE_SCALINGS:
            raise InvalidInput(f"feature_scaling: expected one of {list(FEATURE_SCALINGS)}, got {self.feature_scaling!r}")

def learn_tphsmm(local_points: Sequence[np.ndarray], frames: Sequence[str], n_components: int, *, seed: int = 0,
                 branches: int = 1, options: LearningOptions = LearningOptions(), skill_name: str = "",
                 on_iteration: Callable[[int, float], None] | None = None) -> LearningResult:
    """Learn Θ from demonstrations already expressed in every frame.

    Args:
        local_points: per demonstration, ``(T_m, P, 8)``: sample t seen from frame p, ``f_{X_p}⁻¹(ξ_t)``.
        frames: the P frame names, in the order of axis 1.
        n_components: K.
        seed: seeds the k-means++ initialization (k-bins is deterministic).
        branches: number of skill instances B; 1 selects k-bins, more select k-means++.
        options: EM's limits, the variance floors and the initialization's feature scaling.
        on_iteration: called with (iteration, log-likelihood) after each E-step (progress display).
    Raises:
        InvalidInput: an option of the wrong type or out of range, naming it.
        NotEnoughData: fewer samples than components.
    """
    n_components = validation.integer(n_components, "n_components", 1)
    seed = validation.seed(seed)
    branches = validation.integer(branches, f"branches (1..n_components={n_components})", 1, n_components)
    if not isinstance(options, LearningOptions):
        raise InvalidInput(f"options: expected a LearningOptions, got {type(options).__name__}")
    if on_iteration is not None and not callable(on_iteration):
        raise InvalidInput(f"on_iteration: expected a callable or None, got {type(on_iteration).__name__}")
    max_iterations, tol, regularization = options.max_iterations, options.tol, options.regularization
    min_duration_std, feature_scaling = options.min_duration_std, options.feature_scaling
    lengths = np.array([len(points) for points in local_points])
    if lengths.sum() < n_components:
        raise NotEnoughData(f"{lengths.sum()} samples in {len(lengths)} demonstrations are fewer than "
                            f"the {n_components} components requested")
    if branches == 1 and lengths.min() < n_components:
        raise NotEnoughData(f"demonstration {int(np.argmin(lengths))} has {lengths.min()} samples, fewer than "
                            f"the {n_components} components (k-bins needs one sample per component)")
    stacked = np.concatenate(local_points)                              # (N, P, 8)
    by_frame = np.ascontiguousarray(np.swapaxes(stacked, 0, 1))           # (P, N, 8)
    if branches == 1:
        labels = kbins_labels(lengths, n_components)
        mean_length = lengths.mean()
        step = min(n_components / mean_length, 1.0)
        trans = np.diag(np.full(n_components, 1.0 - step)) + np.diag(np.full(n_components - 1, step), 1)
        trans[-1, -1] = 1.0
        init = np.eye(n_components)[0]
    else:
        features = sample_features(local_points, feature_scaling)
        labels = kmeans_labels(features, n_components, np.random.default_rng(seed))
        trans = np.full((n_components, n_components), 1.0 / n_components)
        init = np.full(n_components, 1.0 / n_components)
    hard = np.eye(n_components)[labels].T                               # (K, N)
    means, covariances = _fit_components(by_frame, hard, None, regularization)

    offsets = np.concatenate([[0], np.cumsum(lengths)])
    history, converged = [], False
    for iteration in range(max_iterations):
        log_emission = _padded_emissions(by_frame, means, covariances, offsets)
        posteriors = hmm.forward_backward(log_emission, lengths, init, trans)
        history.append(float(posteriors.log_likelihood.sum()))
        if on_iteration is not None:
            on_iteration(iteration, history[-1])
        if iteration >= 5 and history[-1] - history[-2] < tol * abs(history[-2]):
            converged = True
            break
        init, trans = _update_markov_chain(posteriors, init, trans)
        weights = np.concatenate([posteriors.gamma[m, :length] for m, length in enumerate(lengths)]).T  # (K, N)
        means, covariances = _fit_components(by_frame, weights, (means, covariances), regularization)
    if not converged:
        warnings.warn(f"EM stopped after {max_iterations} iterations before converging", LearningWarning, stacklevel=2)

    log_emission = _padded_emissions(by_frame, means, covariances, offsets)
    sequences = [hmm.viterbi(log_emission[m, :length], init, trans)[0] for m, length in enumerate(lengths)]
    model, sequences = _hsmm_from_sequences(sequences, frames, means, covariances, lengths, min_duration_std, skill_name)
    return LearningResult(model=model, log_likelihoods=np.array(history), sequences=tuple(sequences),
                          converged=converged)


def _padded_emissions(by_frame: np.ndarray, means: np.ndarray, covariances: np.ndarray,
                      offsets: np.ndarray) -> np.ndarray:
    """``log b_k(t)`` summed over frames, padded per demo: ``(M, T_max, K)``."""
    table = sum(gaussian.log_density_table(by_frame[p], means[:, p], covariances[:, p]) for p in range(len(by_frame)))
    lengths = np.diff(offsets)
    padded = np.zeros((len(lengths), lengths.max(), means.shape[0]))
    for m, (start, length) in enumerate(zip(offsets[:-1], lengths)):
        padded[m, :length] = table[start:start + length]
    return padded


def _update_markov_chain(posteriors: hmm.Posteriors, init: np.ndarray, trans: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """M-step of π and a: ``π_k = mean_m γ_1^m(k)``, ``a_hk = Σ ζ(h, k) / Σ_k' Σ ζ(h, k')`` (rows with no mass kept)."""
    new_init = posteriors.gamma[:, 0].mean(axis=0)
    totals = posteriors.transition_counts.sum(axis=1, keepdims=True)
    new_trans = np.where(totals > 1e-12, posteriors.transition_counts / np.where(totals > 1e-12, totals, 1.0), trans)
    # Transitions below 1e-8 cannot be estimated from a handful of demonstrations; dropping them keeps
    # the E-step sparse (O(edges) per step) once a multi-branch model has found its structure.
    new_trans[new_trans < TRANSITION_FLOOR] = 0.0
    new_trans /= new_trans.sum(axis=1, keepdims=True)
    return new_init / new_init.sum(), new_trans


def _fit_components(by_frame: np.ndarray, weights: np.ndarray, previous: tuple[np.ndarray, np.ndarray] | None,
                    regularization: np.ndarray, karcher_iterations: int = KARCHER_STEPS_PER_M_STEP) -> tuple[np.ndarray, np.ndarray]:
    """Weighted Karcher means and covariances of all components in all frames.

    ``by_frame (P, N, 8)``, ``weights (K, N)`` → ``means (K, P, 8)``, ``covariances (K, P, 7, 7)``.
    A component whose total weight is below 1e-8 keeps its previous parameters (docs/theory.md §6.4).
    """
    n_components = weights.shape[0]
    mass = weights.sum(axis=1)
    dead = mass < 1e-8
    if previous is None and np.any(dead):
        raise NotEnoughData(f"initialization left component(s) {np.flatnonzero(dead).tolist()} without samples")
    live = np.where(dead[:, None], 1.0, weights)           # dead rows get dummy weights, restored below
    n_frames = by_frame.shape[0]
    means = np.empty((n_components, n_frames, 8))
    covariances = np.empty((n_components, n_frames, 7, 7))
    for p in range(n_frames):
        # a cold start converges fully; a warm start needs a few Gauss–Newton steps per M-step
        initial = None if previous is None else previous[0][:, p]
        iterations = 100 if previous is None else karcher_iterations
        means[:, p] = gaussian.karcher_means(by_frame[p], live, initial, iterations, warn=previous is None)
        covariances[:, p] = gaussian.weighted_covariances(by_frame[p], means[:, p], live, regularization)
    if previous is not None and np.any(dead):
        warnings.warn(f"component(s) {np.flatnonzero(dead).tolist()} received no weight; kept their parameters",
                      LearningWarning, stacklevel=3)
        means[dead], covariances[dead] = previous[0][dead], previous[1][dead]
    return means, covariances


def _segments(sequence: np.ndarray) -> list[tuple[int, int]]:
    """Run-length encoding ``[(component, duration), ...]`` of a state sequence."""
    change = np.flatnonzero(np.diff(sequence)) + 1
    starts = np.concatenate([[0], change])
    stops = np.concatenate([change, [len(sequence)]])
    return [(int(sequence[s]), int(e - s)) for s, e in zip(starts, stops)]


def _hsmm_from_sequences(sequences: list[np.ndarray], frames: Sequence[str], means: np.ndarray, covariances: np.ndarray,
                         lengths: np.ndarray, min_duration_std: float, skill_name: str) -> tuple[TPHSMM, list[np.ndarray]]:
    """Count initial components, transitions, exits and durations from decoded sequences (docs/theory.md §6.5)."""
    n_components = means.shape[0]
    n_init = np.zeros(n_components)
    n_trans = np.zeros((n_components, n_components))
    n_exit = np.zeros(n_components)
    durations: list[list[int]] = [[] for _ in range(n_components)]
    for sequence in sequences:
        segments = _segments(sequence)
        n_init[segments[0][0]] += 1
        n_exit[segments[-1][0]] += 1
        for (current, duration), (following, _) in zip(segments, segments[1:] + [(None, 0)]):
            durations[current].append(duration)
            if following is not None:
                n_trans[current, following] += 1
    visits = n_trans.sum(axis=1) + n_exit
    used = np.flatnonzero(visits > 0)
    if len(used) < n_components:
        warnings.warn(f"component(s) {np.setdiff1d(np.arange(n_components), used).tolist()} are never visited "
                      f"by the decoded demonstrations; removed", LearningWarning, stacklevel=3)
    remap = np.full(n_components, -1)
    remap[used] = np.arange(len(used))
    duration_mean = np.array([np.mean(durations[k]) for k in used])
    duration_std = np.sqrt(np.array([np.var(durations[k]) for k in used]) + min_duration_std**2)
    n_frames = len(frames)
    model = TPHSMM(
        frames=tuple(frames),
        factor_frames=np.tile(np.arange(n_frames), (len(used), 1)),
        factor_means=means[used], factor_covariances=covariances[used],
        init=n_init[used] / len(sequences),
        trans=n_trans[np.ix_(used, used)] / visits[used, None],
        exit=n_exit[used] / visits[used],
        duration_mean=duration_mean, duration_std=duration_std,
        mean_length=int(round(lengths.mean())),
        provenance=tuple(Provenance(0, skill_name, i) for i in range(len(used))),
    )
    return model, [remap[sequence] for sequence in sequences]
