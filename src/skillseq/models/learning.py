"""Learning a TP-HSMM from demonstrations in several frames (docs/theory.md §6.3–§6.5).

0. Unless given, find the skill instances B from the demonstrations' end poses and choose K by BIC
   (:mod:`skillseq.models.model_selection`).
1. Initialize hard assignments and per-frame Gaussians from them: k-bins for one branch; for several,
   each instance's demonstrations get their own left-right chain (k-bins within the instance, components
   allotted in proportion to its demonstrations, the chain's last component ending them all), or
   k-means++ on all samples (``initialization="kmeans"``; :mod:`.initialization`).
2. TP-HMM Baum–Welch in log space; the emission of component k is the product over frames,
   ``log b_k(t) = Σ_p log N_M(ξ_t^(p) | μ_k^(p), Σ_k^(p))``; M-step with weighted Karcher means. The
   emissions, forward–backward and M-step of each iteration are compiled (:mod:`.em_kernel`), each
   beside its numpy reference.
3. Viterbi-decode every demonstration, run-length encode it, and count initial components,
   transitions between different components, exits and segment durations: this gives π, a (zero
   diagonal), ε and the Gaussian durations of the HSMM. Components never visited are removed.

Why one file of more than 400 lines: steps 1–3 are one pipeline whose helpers share the EM state and the
options; choosing B and K and the initial assignments, which read apart, already live in
:mod:`skillseq.models.model_selection` and :mod:`skillseq.models.initialization`.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from skillseq import validation
from skillseq.errors import InvalidInput, NotEnoughData
from skillseq.models import em_kernel, hmm
from skillseq.models.initialization import (FEATURE_SCALINGS, allot_components, branch_kbins_labels, kmeans_labels,
                                             sample_features)
from skillseq.models.model_selection import BranchSelection, bic, find_branches, partition
from skillseq.models.tphsmm import MIN_DURATION_STD, TPHSMM, Provenance
from skillseq.stats import gaussian

DEFAULT_MIN_DURATION_STD = 2.0
"""σ_min in time steps: σ_D = sqrt(var(D) + σ_min²) (docs/theory.md §6.5)."""

MAX_ITERATIONS = 100_000
"""Largest ``max_iterations`` of EM accepted."""


INITIALIZATIONS = ("branches", "kmeans")
"""Initializations of a multi-branch skill (see :class:`LearningOptions`)."""

COVARIANCE_STRUCTURES = ("auto", "full", "blocks")
"""Covariances of the factors (see :class:`LearningOptions`): ``"full"``, ``"blocks"`` (position,
orientation and gripper uncorrelated) or ``"auto"``: ``"blocks"`` with velocity features, ``"full"``
without (the paper's model, which the e-bike results were measured with)."""

QUANTITIES = (np.r_[0:3], np.r_[3:6], np.r_[6:7])
"""Tangent coordinates of the position, the orientation and the gripper in a pose's 7."""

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
        branches: the instances (B and the instance of every demonstration; the candidates tried when
            B was not given).
        component_scores: ``(K, BIC)`` of every K tried when K was not given, else empty.
    """

    model: TPHSMM
    log_likelihoods: np.ndarray
    sequences: tuple[np.ndarray, ...]
    converged: bool
    branches: BranchSelection | None = None
    component_scores: tuple[tuple[int, float], ...] = ()


@dataclass(frozen=True, eq=False)
class LearningOptions:
    """How EM is run and how the HSMM is read off it (the defaults need no tuning for the e-bike skills).

    Attributes:
        max_iterations, tol: EM stops when the gain is below ``tol·|LL|`` after ≥ 5 iterations, or after
            ``max_iterations``.
        regularization: per tangent coordinate variance floor ``(7,)``.
        min_duration_std: σ_min of the durations, in steps.
        initialization: for B > 1, ``"branches"`` (the demonstrations are partitioned into B instances by
            their end poses, each instance gets its own left-right chain of components by k-bins, sized in
            proportion to its demonstrations) or ``"kmeans"`` (k-means++ on all samples, every transition
            allowed).
        feature_scaling: ``"column"`` or ``"block"``, how the k-means++ features of ``initialization="kmeans"``
            are scaled (:func:`skillseq.models.initialization.sample_features`).
        velocities: learn every factor as a joint Gaussian of the pose and its velocity (the tangent
            bundle, docs/theory.md §6.7; the reproduction then tracks velocity targets too). False (default)
            is the paper's position-only model.
        velocity_regularization: variance floor ``(7,)`` of the velocity block, (m/s)² and (S³-rad/s)².
        covariance_structure: ``"full"``, ``"blocks"`` or ``"auto"`` (default; :data:`COVARIANCE_STRUCTURES`).
            ``"blocks"`` constrains every factor's covariance to be block diagonal over the quantities:
            position, orientation and gripper are uncorrelated (with velocity features each keeps its
            correlation with its own velocity). Why: a frame's position–orientation covariance is estimated
            from as many configurations as there are demonstrations, and in a frame a component does not
            depend on it mostly records how the *other* frames' positions and orientations co-varied in the
            demonstration set; in the product (eq. (1)) such a correlation moves the position by the
            orientation's disagreement between the frames (docs/theory.md §6.8, docs/reproduction.md).
    """

    max_iterations: int = 100
    tol: float = 1e-5
    regularization: np.ndarray = field(default_factory=lambda: gaussian.TRAJECTORY_REGULARIZATION.copy())
    min_duration_std: float = DEFAULT_MIN_DURATION_STD
    initialization: str = "branches"
    feature_scaling: str = "column"
    velocities: bool = False
    velocity_regularization: np.ndarray = field(default_factory=lambda: gaussian.VELOCITY_REGULARIZATION.copy())
    covariance_structure: str = "auto"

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
        if not isinstance(self.initialization, str) or self.initialization not in INITIALIZATIONS:
            raise InvalidInput(f"initialization: expected one of {list(INITIALIZATIONS)}, got {self.initialization!r}")
        if not isinstance(self.feature_scaling, str) or self.feature_scaling not in FEATURE_SCALINGS:
            raise InvalidInput(f"feature_scaling: expected one of {list(FEATURE_SCALINGS)}, got {self.feature_scaling!r}")
        object.__setattr__(self, "velocities", validation.flag(self.velocities, "velocities"))
        velocity_floor = validation.as_array(self.velocity_regularization, "velocity_regularization", (7,), ndim=1)
        if np.any(velocity_floor < floor):
            raise InvalidInput(f"velocity_regularization: expected 7 variance floors >= {floor:g}, got "
                               f"{velocity_floor.tolist()}")
        object.__setattr__(self, "velocity_regularization", velocity_floor)
        if not isinstance(self.covariance_structure, str) or self.covariance_structure not in COVARIANCE_STRUCTURES:
            raise InvalidInput(f"covariance_structure: expected one of {list(COVARIANCE_STRUCTURES)}, got "
                               f"{self.covariance_structure!r}")

    @property
    def blocks(self) -> bool:
        """Whether the factors' covariances are block diagonal over the quantities (``covariance_structure``
        resolved: ``"auto"`` is ``"blocks"`` with velocity features)."""
        return self.covariance_structure == "blocks" or (self.covariance_structure == "auto" and self.velocities)



def learn_tphsmm(local_points: Sequence[np.ndarray], frames: Sequence[str], n_components: int | None = None, *,
                 seed: int = 0, branches: int | None = None, options: LearningOptions = LearningOptions(),
                 skill_name: str = "", local_velocities: Sequence[np.ndarray] | None = None,
                 on_iteration: Callable[[int, float], None] | None = None) -> LearningResult:
    """Learn Θ from demonstrations already expressed in every frame.

    Args:
        local_points: per demonstration, ``(T_m, P, 8)``: sample t seen from frame p, ``f_{X_p}⁻¹(ξ_t)``.
        frames: the P frame names, in the order of axis 1.
        n_components: K; None chooses it by BIC over :data:`COMPONENTS_PER_BRANCH` components per branch.
        seed: seeds every random choice (k-means starts; k-bins is deterministic).
        branches: number of skill instances B; None finds it from the demonstrations' end poses
            (:func:`skillseq.models.model_selection.find_branches`). B = 1 selects k-bins.
        options: EM's limits, the variance floors and the multi-branch initialization.
        local_velocities: per demonstration, ``(T_m, P, 7)``: the velocity of sample t seen from frame p
            (:func:`skillseq.geometry.velocity.tangent_velocities` of the local points); needed when
            ``options.velocities``.
        on_iteration: called with (iteration, log-likelihood) after each E-step (progress display).
    Raises:
        InvalidInput: an option of the wrong type or out of range, naming it.
        NotEnoughData: fewer samples than components.
    """
    if n_components is not None:
        n_components = validation.integer(n_components, "n_components", 1)
    seed = validation.seed(seed)
    if branches is not None:
        largest = len(local_points) if n_components is None else min(n_components, len(local_points))
        branches = validation.integer(branches, f"branches (1..{largest}: at most the components and the "
                                      f"demonstrations)", 1, max(largest, 1))
    if not isinstance(options, LearningOptions):
        raise InvalidInput(f"options: expected a LearningOptions, got {type(options).__name__}")
    if on_iteration is not None and not callable(on_iteration):
        raise InvalidInput(f"on_iteration: expected a callable or None, got {type(on_iteration).__name__}")
    max_iterations, tol, regularization = options.max_iterations, options.tol, options.regularization
    min_duration_std, feature_scaling = options.min_duration_std, options.feature_scaling
    initialization = options.initialization
    lengths = np.array([len(points) for points in local_points])
    if n_components is not None and lengths.sum() < n_components:
        raise NotEnoughData(f"{lengths.sum()} samples in {len(lengths)} demonstrations are fewer than "
                            f"the {n_components} components requested")
    if branches is None:
        selection = find_branches(local_points, seed=seed)
    elif branches > 1 and initialization == "branches":
        selection = partition(local_points, branches, seed=seed)
    else:
        selection = BranchSelection(branches, np.zeros(len(lengths), dtype=int))
    n_branches = selection.n_branches
    if n_branches == 1 and n_components is not None and lengths.min() < n_components:
        raise NotEnoughData(f"demonstration {int(np.argmin(lengths))} has {lengths.min()} samples, fewer than "
                            f"the {n_components} components (k-bins needs one sample per component)")
    stacked = np.concatenate(local_points)                              # (N, P, 8)
    by_frame = np.ascontiguousarray(np.swapaxes(stacked, 0, 1))           # (P, N, 8)
    velocities = None
    if options.velocities:
        if local_velocities is None or len(local_velocities) != len(local_points) or any(
                np.shape(v) != np.shape(x)[:2] + (7,) for v, x in zip(local_velocities, local_points)):
            raise InvalidInput("local_velocities: options.velocities needs one (T_m, P, 7) array per demonstration")
        velocities = _Velocities(np.ascontiguousarray(np.swapaxes(np.concatenate(local_velocities), 0, 1)),
                                 options.velocity_regularization)
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    fit = functools.partial(_fit_em, by_frame, lengths, offsets, regularization=regularization,
                            max_iterations=max_iterations, tol=tol, on_iteration=on_iteration, velocities=velocities,
                            blocks=options.blocks)
    if n_branches > 1 and initialization == "kmeans":
        if n_components is None:
            raise InvalidInput("n_components: initialization='kmeans' needs a given number of components")
        features = sample_features(local_points, feature_scaling)
        labels = kmeans_labels(features, n_components, np.random.default_rng(seed))
        em = fit(labels, np.full(n_components, 1.0 / n_components),
                 np.full((n_components, n_components), 1.0 / n_components), None)
        scores = ()
    elif n_components is not None:
        em = fit(*_chains(lengths, selection.labels, n_branches, n_components))
        scores = ()
    else:
        em, scores = _select_components(fit, lengths, selection.labels, n_branches, len(frames),
                                        parameters_per_factor=_GAUSSIAN_PARAMETERS[velocities is not None,
                                                                                   options.blocks])
    if not em.converged:
        warnings.warn(f"EM stopped after {max_iterations} iterations before converging", LearningWarning, stacklevel=2)
    sequences = hmm.viterbi_batch(em.log_emission, lengths, em.init, em.trans)
    model, sequences = _hsmm_from_sequences(sequences, frames, em.means, em.covariances, lengths, min_duration_std,
                                            skill_name, em.velocity_means)
    return LearningResult(model=model, log_likelihoods=np.array(em.history), sequences=tuple(sequences),
                          converged=em.converged, branches=selection, component_scores=scores)


COMPONENTS_PER_BRANCH = (3, 5, 8, 12, 16)
"""Components per branch tried when K is not given (K = B times this, allotted by
:func:`skillseq.models.initialization.allot_components`), in order; the search stops after BIC rose
twice in a row."""

SELECTION_ITERATIONS = 10
"""EM iterations of every candidate K before BIC compares them; the chosen one then runs to convergence."""


_GAUSSIAN_PARAMETERS = {(False, False): 35, (True, False): 119, (False, True): 20, (True, True): 59}
"""Free parameters of a factor, by (velocities, blocks): a 7-dimensional Gaussian (7 + 28), with velocities a
14-dimensional one (14 + 105); with block-diagonal covariances (:class:`LearningOptions`) 7 + 6 + 6 + 1, and with
velocities 14 + 21 + 21 + 3 (position and orientation with their velocities, 6 × 6 each, the gripper with its
rate, 2 × 2)."""


@dataclass(frozen=True)
class _Velocities:
    """The velocity features of all samples in every frame ``(P, N, 7)`` and their variance floor ``(7,)``."""

    by_frame: np.ndarray
    regularization: np.ndarray


@dataclass(frozen=True)
class _EM:
    """The state at the end of EM: Gaussians, Markov chain, log-likelihood history, last emissions.

    With velocity features ``covariances`` are the joint ``(K, P, 14, 14)`` and ``velocity_means`` ``(K, P, 7)``."""

    means: np.ndarray
    covariances: np.ndarray
    init: np.ndarray
    trans: np.ndarray
    history: list[float]
    converged: bool
    log_emission: np.ndarray
    groups: _Groups
    velocity_means: np.ndarray | None = None


_Groups = "tuple[tuple[np.ndarray, np.ndarray], ...] | None"
"""Per instance (demonstrations, components): a demonstration may visit only its instance's components
(None: every demonstration every component)."""


def _chains(lengths: np.ndarray, branch_of_demo: np.ndarray, n_branches: int,
            n_components: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, _Groups]:
    """Initial labels ``(N,)``, π and a of one left-right chain per branch (k-bins within branches), and
    the groups: each demonstration stays on its instance's chain.

    Branch b's chain advances with probability ``min(K_b / T̄_b, 1)`` per step (T̄_b: its mean
    demonstration length) and ends in a component of its own that only its demonstrations' last slices
    start in; π puts each branch's share of the demonstrations on its first component.

    [decision] A demonstration's instance is kept fixed during EM (its emissions of other instances'
    components are −∞): the instances are found well separated (docs/model-selection.md), so their
    posteriors would be 0 or 1 anyway, and the E-step then evaluates K/B instead of K Gaussians per sample."""
    sizes = np.bincount(branch_of_demo, minlength=n_branches)
    allotment = allot_components(sizes, n_components) if n_branches > 1 else np.array([n_components])
    labels = branch_kbins_labels(lengths, branch_of_demo, allotment)
    init = np.zeros(n_components)
    trans = np.zeros((n_components, n_components))
    start = 0
    for b, size in enumerate(allotment):
        step = min(size / lengths[branch_of_demo == b].mean(), 1.0)
        chain = np.arange(start, start + size)
        trans[chain, chain] = 1.0 - step
        trans[chain[:-1], chain[1:]] = step
        trans[chain[-1], chain[-1]] = 1.0
        init[start] = sizes[b] / len(lengths)
        start += size
    offsets = np.concatenate([[0], np.cumsum(allotment)])
    groups = None if n_branches == 1 else tuple(
        (np.flatnonzero(branch_of_demo == b), np.arange(offsets[b], offsets[b + 1])) for b in range(n_branches))
    return labels, init, trans, groups


def _select_components(fit: Callable[..., _EM], lengths: np.ndarray, branch_of_demo: np.ndarray, n_branches: int,
                       n_frames: int, parameters_per_factor: int = 35) -> tuple[_EM, tuple[tuple[int, float], ...]]:
    """Fit K = B·c for c in :data:`COMPONENTS_PER_BRANCH` (while every demonstration has ≥ K_b samples)
    and keep the lowest BIC (:func:`skillseq.models.model_selection.bic`); returns it and every ``(K, BIC)``."""
    fits, scores = [], []
    n_samples = int(lengths.sum())
    for per_branch in COMPONENTS_PER_BRANCH:
        n_components = per_branch * n_branches
        if n_components > lengths.min() or n_components > n_samples:
            break
        em = fit(*_chains(lengths, branch_of_demo, n_branches, n_components), iterations=SELECTION_ITERATIONS)
        n_edges = int(np.count_nonzero(em.trans) - np.count_nonzero(np.diag(em.trans)))
        scores.append((n_components, bic(em.history[-1], n_components, n_frames, n_edges,
                                         int(np.count_nonzero(em.init)), n_samples, parameters_per_factor)))
        fits.append(em)
        if len(scores) >= 3 and scores[-1][1] > scores[-2][1] > scores[-3][1]:
            break
    if not fits:
        raise NotEnoughData(f"demonstrations of {lengths.min()} samples are too short for "
                            f"{COMPONENTS_PER_BRANCH[0]} components per branch")
    best = int(np.argmin([score for _, score in scores]))
    chosen = fits[best]
    if not chosen.converged:
        chosen = fit(None, chosen.init, chosen.trans, chosen.groups, start=chosen)
    return chosen, tuple((k, float(round(score, 2))) for k, score in scores)


def _fit_em(by_frame: np.ndarray, lengths: np.ndarray, offsets: np.ndarray, labels: np.ndarray | None,
            init: np.ndarray, trans: np.ndarray, groups: _Groups, *, regularization: np.ndarray, max_iterations: int, tol: float,
            on_iteration: Callable[[int, float], None] | None, iterations: int | None = None,
            start: _EM | None = None, velocities: _Velocities | None = None, blocks: bool = False) -> _EM:
    """TP-HMM Baum–Welch from hard ``labels (N,)`` and an initial chain (module docstring, step 2), or
    continued from ``start``; at most ``iterations`` E-steps when given (else ``max_iterations`` in all);
    ``blocks``: block-diagonal covariances (:class:`LearningOptions`)."""
    n_components = len(init)
    if start is None:
        hard = np.eye(n_components)[labels].T                           # (K, N)
        means, covariances, velocity_means = _fit_components(by_frame, hard, None, regularization, velocities=velocities,
                                                             blocks=blocks)
        history = []
    else:
        # ``start`` ended with an M-step (it ran out of iterations): its parameters are the next E-step's
        means, covariances, history = start.means, start.covariances, list(start.history)
        velocity_means = start.velocity_means
    converged = False
    budget = max_iterations - len(history) if iterations is None else iterations
    for iteration in range(len(history), len(history) + max(budget, 1)):
        log_emission = padded_emissions(by_frame, means, covariances, offsets, groups, velocities, velocity_means)
        posteriors = hmm.forward_backward(log_emission, lengths, init, trans)
        history.append(float(posteriors.log_likelihood.sum()))
        if on_iteration is not None:
            on_iteration(iteration, history[-1])
        if iteration >= 5 and history[-1] - history[-2] < tol * abs(history[-2]):
            converged = True
            break
        init, trans = _update_markov_chain(posteriors, init, trans)
        weights = np.concatenate([posteriors.gamma[m, :length] for m, length in enumerate(lengths)]).T  # (K, N)
        means, covariances, velocity_means = _fit_components(by_frame, weights, (means, covariances, velocity_means),
                                                             regularization, velocities=velocities, blocks=blocks)
    else:
        log_emission = padded_emissions(by_frame, means, covariances, offsets, groups, velocities, velocity_means)
    return _EM(means, covariances, init, trans, history, converged, log_emission, groups, velocity_means)


def padded_emissions(by_frame: np.ndarray, means: np.ndarray, covariances: np.ndarray,
                     offsets: np.ndarray, groups: _Groups = None, velocities: _Velocities | None = None,
                     velocity_means: np.ndarray | None = None) -> np.ndarray:
    """``log b_k(t)`` summed over frames, padded per demo: ``(M, T_max, K)``; −∞ where ``groups`` keeps a
    demonstration off a component. Compiled (:func:`skillseq.models.em_kernel.emissions`); the result of
    :func:`padded_emissions_reference` up to rounding. With velocity features the factors are joint
    Gaussians of pose and velocity (``covariances (K, P, 14, 14)``), in plain numpy."""
    if velocities is not None:
        return padded_emissions_reference(by_frame, means, covariances, offsets, groups, velocities, velocity_means)
    n_demos, n_components = len(offsets) - 1, means.shape[0]
    if groups is None:
        allowed = np.ones((n_demos, n_components), dtype=bool)
    else:
        allowed = np.zeros((n_demos, n_components), dtype=bool)
        for demos, components in groups:
            allowed[np.ix_(demos, components)] = True
    factors = gaussian.cholesky(covariances)                            # (K, P, 7, 7), regularized retry
    log_dets = 2.0 * np.sum(np.log(np.diagonal(factors, axis1=-2, axis2=-1)), axis=-1)
    return em_kernel.emissions(by_frame, np.asarray(offsets, dtype=np.int64), allowed,
                               np.ascontiguousarray(means), np.linalg.inv(factors), log_dets)


def padded_emissions_reference(by_frame: np.ndarray, means: np.ndarray, covariances: np.ndarray,
                               offsets: np.ndarray, groups: _Groups = None, velocities: _Velocities | None = None,
                               velocity_means: np.ndarray | None = None) -> np.ndarray:
    """``log b_k(t)`` summed over frames, padded per demo: ``(M, T_max, K)``; −∞ where ``groups`` keeps a
    demonstration off a component. Plain numpy (the reference of :func:`padded_emissions`)."""
    lengths = np.diff(offsets)
    n_components = means.shape[0]
    padded = np.zeros((len(lengths), lengths.max(), n_components))
    if groups is None:
        groups = ((np.arange(len(lengths)), np.arange(n_components)),)
    else:
        allowed = np.zeros((len(lengths), n_components), dtype=bool)
        for demos, components in groups:
            allowed[np.ix_(demos, components)] = True
        demo, component = np.nonzero(~allowed)
        padded[demo, :, component] = -np.inf
    for demos, components in groups:
        rows = np.concatenate([np.arange(offsets[m], offsets[m + 1]) for m in demos])
        if velocities is None:
            table = sum(gaussian.log_density_table(by_frame[p, rows], means[components, p], covariances[components, p])
                        for p in range(len(by_frame)))
        else:
            table = sum(gaussian.bundle_log_density_table(by_frame[p, rows], velocities.by_frame[p, rows],
                                                          means[components, p], velocity_means[components, p],
                                                          covariances[components, p])
                        for p in range(len(by_frame)))
        start = 0
        for m in demos:
            padded[m][:lengths[m], components] = table[start:start + lengths[m]]
            start += lengths[m]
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


def _fit_components(by_frame: np.ndarray, weights: np.ndarray, previous: tuple | None,
                    regularization: np.ndarray, karcher_iterations: int = KARCHER_STEPS_PER_M_STEP,
                    velocities: _Velocities | None = None, blocks: bool = False
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Weighted Karcher means and covariances of all components in all frames.

    ``by_frame (P, N, 8)``, ``weights (K, N)`` → ``means (K, P, 8)``, ``covariances (K, P, 7, 7)`` and None;
    with velocities (``(P, N, 7)``) the joint covariances ``(K, P, 14, 14)`` of ``[Log_μ(x); v − v̄]`` and the
    velocity means ``(K, P, 7)`` (docs/theory.md §6.7). ``previous`` is ``(means, covariances, velocity
    means)``. A component whose total weight is below 1e-8 keeps its previous parameters (docs/theory.md §6.4).
    With ``blocks`` the covariances are block diagonal over the quantities (:func:`quantity_blocks`): the
    maximum-likelihood covariance under that constraint, the mean being fixed, is the weighted scatter
    with the other entries set to zero.
    """
    n_components = weights.shape[0]
    mass = weights.sum(axis=1)
    dead = mass < 1e-8
    if previous is None and np.any(dead):
        raise NotEnoughData(f"initialization left component(s) {np.flatnonzero(dead).tolist()} without samples")
    live = np.where(dead[:, None], 1.0, weights)           # dead rows get dummy weights, restored below
    n_frames = by_frame.shape[0]
    velocity_means = None
    if velocities is not None:
        # with velocity features: joint Gaussians of pose and velocity, in plain numpy
        means = np.empty((n_components, n_frames, 8))
        covariances = np.empty((n_components, n_frames, 14, 14))
        velocity_means = np.empty((n_components, n_frames, 7))
        for p in range(n_frames):
            initial = None if previous is None else previous[0][:, p]
            iterations = 100 if previous is None else karcher_iterations
            means[:, p] = gaussian.karcher_means(by_frame[p], live, initial, iterations, warn=previous is None)
            velocity_means[:, p], covariances[:, p] = gaussian.weighted_bundle_statistics(
                by_frame[p], velocities.by_frame[p], means[:, p], live, regularization, velocities.regularization)
    elif previous is None:
        # a cold start converges fully (once per learning: plain numpy)
        means = np.empty((n_components, n_frames, 8))
        covariances = np.empty((n_components, n_frames, 7, 7))
        for p in range(n_frames):
            means[:, p] = gaussian.karcher_means(by_frame[p], live, None, 100)
            covariances[:, p] = gaussian.weighted_covariances(by_frame[p], means[:, p], live, regularization)
    else:
        # a warm start needs a few Gauss–Newton steps per M-step: gaussian.karcher_means and
        # weighted_covariances compiled (their skipped-weight floor and steps)
        means, covariances = em_kernel.components(by_frame, np.ascontiguousarray(live), previous[0],
                                                  gaussian.WEIGHT_FLOOR, karcher_iterations,
                                                  np.asarray(regularization, dtype=float))
    if blocks:
        covariances = np.where(quantity_blocks(covariances.shape[-1]), covariances, 0.0)
    if previous is not None and np.any(dead):
        warnings.warn(f"component(s) {np.flatnonzero(dead).tolist()} received no weight; kept their parameters",
                      LearningWarning, stacklevel=3)
        means[dead], covariances[dead] = previous[0][dead], previous[1][dead]
        if velocity_means is not None:
            velocity_means[dead] = previous[2][dead]
    return means, covariances, velocity_means


def quantity_blocks(size: int) -> np.ndarray:
    """``(size, size)`` bool, True within the quantities of :data:`QUANTITIES`: for a pose (size 7) the
    position, orientation and gripper blocks; for a pose and its velocity (size 14, ``[Log_μ(ξ); ξ̇]``)
    each quantity together with its own velocity."""
    mask = np.zeros((size, size), dtype=bool)
    for quantity in QUANTITIES:
        rows = quantity if size == 7 else np.concatenate([quantity, quantity + 7])
        mask[np.ix_(rows, rows)] = True
    return mask


def _segments(sequence: np.ndarray) -> list[tuple[int, int]]:
    """Run-length encoding ``[(component, duration), ...]`` of a state sequence."""
    change = np.flatnonzero(np.diff(sequence)) + 1
    starts = np.concatenate([[0], change])
    stops = np.concatenate([change, [len(sequence)]])
    return [(int(sequence[s]), int(e - s)) for s, e in zip(starts, stops)]


def _hsmm_from_sequences(sequences: list[np.ndarray], frames: Sequence[str], means: np.ndarray, covariances: np.ndarray,
                         lengths: np.ndarray, min_duration_std: float, skill_name: str,
                         velocity_means: np.ndarray | None = None) -> tuple[TPHSMM, list[np.ndarray]]:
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
    velocity_fields = {}
    if velocity_means is not None:       # covariances are the joint ones: split them into the stored blocks
        velocity_fields = {"factor_velocity_means": velocity_means[used],
                           "factor_velocity_cross": covariances[used][..., 7:, :7],
                           "factor_velocity_covariances": covariances[used][..., 7:, 7:]}
        covariances = covariances[..., :7, :7]
    model = TPHSMM(
        frames=tuple(frames),
        factor_frames=np.tile(np.arange(n_frames), (len(used), 1)),
        factor_means=means[used], factor_covariances=covariances[used], **velocity_fields,
        init=n_init[used] / len(sequences),
        trans=n_trans[np.ix_(used, used)] / visits[used, None],
        exit=n_exit[used] / visits[used],
        duration_mean=duration_mean, duration_std=duration_std,
        mean_length=int(round(lengths.mean())),
        provenance=tuple(Provenance(0, skill_name, i) for i in range(len(used))),
    )
    return model, [remap[sequence] for sequence in sequences]
