"""Model selection from the demonstrations: the number of skill instances B and of components K.

**Instances (branches).** A skill instance is a way of doing the skill that ends somewhere else in at
least one task frame (grasp from the top or from the side ends at another pose in the cap frame). Each
demonstration m is summarized by its final sample seen from every frame, ``e_m = (x_T, R(q_T))`` per
frame plus the gripper: ``12P + 1`` numbers (:func:`end_features`). For B = 1..B_max a mixture of B
Gaussians with diagonal covariances is fitted to the e_m by EM, the variances floored at
:data:`END_FLOORS` (poses closer than the floors count as the same); the mixture is started from k-means
on every frame's block alone and on all blocks together, and the start with the highest likelihood
is kept (k-means on all frames lets broad frames — the robot's random start, the world — swamp a frame
in which the instances are tight). Each B is scored by

    BIC(B) = −2 Σ_m log p(e_m) + (2BD + B − 1) log M,

and B is the lowest-BIC candidate whose clusters all hold ≥ 2 demonstrations and are pairwise
*separated*: some coordinate's cluster means differ by at least :data:`MIN_SEPARATION` pooled
(floored) within-cluster standard deviations. BIC alone splits broad, non-Gaussian spreads (a ring of
end orientations in a frame that turns by up to ±180°); such splits are separated by a few standard
deviations, instances by tens (docs/model-selection.md has the measurements).

**Components.** With the instances fixed, K is chosen by the BIC of the learned TP-HMM over a coarse
range of components per branch (:func:`bic`), see :func:`skillseq.models.learning.learn_tphsmm`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from skillseq.geometry import quaternion
from skillseq.models.initialization import kmeans_labels

END_FLOORS = np.array([0.005] * 3 + [0.02] * 9)
"""Per-frame floors of the end-pose standard deviations: position 5 mm, rotation-matrix entries 0.02
(≈ 1.1°); the gripper's floor is :data:`GRIPPER_FLOOR`."""

GRIPPER_FLOOR = 0.002
"""Floor of the end gripper opening's standard deviation, m."""

MIN_SEPARATION = 30.0
"""Clusters count as different instances only if their means differ by this many pooled standard
deviations in some coordinate (measured: instances ≥ 50, spurious splits ≤ 18)."""

MAX_BRANCHES = 6
"""Largest number of instances tried by :func:`find_branches` (fewer when there are few demonstrations)."""

_EM_ITERATIONS = 200


@dataclass(frozen=True)
class BranchCandidate:
    """One tried number of instances: B, its BIC, the smallest cluster and the separation (inf for B = 1)."""

    n_branches: int
    bic: float
    smallest: int
    separation: float

    def as_dict(self) -> dict:
        return {"B": self.n_branches, "bic": round(self.bic, 2), "smallest": self.smallest,
                "separation": None if not np.isfinite(self.separation) else round(self.separation, 2)}


@dataclass(frozen=True)
class BranchSelection:
    """Instances found from the demonstrations: B, the instance of every demonstration ``(M,)`` and the
    candidates tried (empty when B was given)."""

    n_branches: int
    labels: np.ndarray
    candidates: tuple[BranchCandidate, ...] = ()


def end_features(local_points: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Final samples of the demos ``[(T_m, P, 8)]`` as ``(M, 12P + 1)`` features (per frame position and
    R(q) entries, then the gripper) and their variance floors ``(12P + 1,)``."""
    n_frames = local_points[0].shape[1]
    ends = np.stack([points[-1] for points in local_points])                        # (M, P, 8)
    rotation = quaternion.to_matrix(ends[:, :, 3:7]).reshape(len(ends), n_frames, 9)
    per_frame = np.concatenate([ends[:, :, :3], rotation], axis=2).reshape(len(ends), -1)
    features = np.concatenate([per_frame, ends[:, 0, 7:8]], axis=1)
    floors = np.concatenate([np.tile(END_FLOORS, n_frames), [GRIPPER_FLOOR]]) ** 2
    return features, floors


def _mixture(features: np.ndarray, floors: np.ndarray, labels: np.ndarray, n_branches: int) -> tuple[float, np.ndarray]:
    """EM of a diagonal Gaussian mixture from hard ``labels``; returns Σ_m log p(e_m) and responsibilities ``(M, B)``."""
    n_demos = len(features)
    responsibilities = np.eye(n_branches)[labels]
    log_likelihood = -np.inf
    for _ in range(_EM_ITERATIONS):
        weight = responsibilities.sum(axis=0) + 1e-12
        mean = responsibilities.T @ features / weight[:, None]
        variance = np.maximum(responsibilities.T @ features**2 / weight[:, None] - mean**2, floors)
        log_joint = (-0.5 * np.sum(np.log(2 * np.pi * variance)[None]
                                   + (features[:, None] - mean[None]) ** 2 / variance[None], axis=2)
                     + np.log(weight / n_demos))                                       # (M, B)
        peak = log_joint.max(axis=1, keepdims=True)
        log_evidence = peak[:, 0] + np.log(np.exp(log_joint - peak).sum(axis=1))
        updated = np.exp(log_joint - log_evidence[:, None])
        log_likelihood = float(log_evidence.sum())
        if np.max(np.abs(updated - responsibilities)) < 1e-8:
            return log_likelihood, updated
        responsibilities = updated
    return log_likelihood, responsibilities


def _best_mixture(features: np.ndarray, floors: np.ndarray, n_branches: int, n_frames: int,
                  seed: int) -> tuple[float, np.ndarray]:
    """The highest-likelihood mixture over the k-means starts (each frame's block alone, then all)."""
    if n_branches == 1:
        return _mixture(features, floors, np.zeros(len(features), dtype=int), 1)
    scaled = features / np.sqrt(np.maximum(features.var(axis=0), floors))
    blocks = [slice(12 * p, 12 * p + 12) for p in range(n_frames)] if n_frames > 1 else []
    best = None
    for block in blocks + [slice(None)]:
        labels = kmeans_labels(scaled[:, block], n_branches, np.random.default_rng(seed))
        fitted = _mixture(features, floors, labels, n_branches)
        if best is None or fitted[0] > best[0]:
            best = fitted
    return best


def _separation(features: np.ndarray, floors: np.ndarray, labels: np.ndarray, n_branches: int) -> float:
    """min over cluster pairs of max over coordinates of |Δmean| / pooled std (floored)."""
    worst = np.inf
    for a in range(n_branches):
        for b in range(a + 1, n_branches):
            first, second = features[labels == a], features[labels == b]
            scatter = ((first - first.mean(axis=0)) ** 2).sum(axis=0) + ((second - second.mean(axis=0)) ** 2).sum(axis=0)
            pooled = np.maximum(scatter / max(len(first) + len(second) - 2, 1), floors)
            worst = min(worst, float(np.max(np.abs(first.mean(axis=0) - second.mean(axis=0)) / np.sqrt(pooled))))
    return worst


def find_branches(local_points: Sequence[np.ndarray], seed: int = 0, max_branches: int = MAX_BRANCHES,
                  min_separation: float = MIN_SEPARATION) -> BranchSelection:
    """Number of instances B and the instance of every demonstration (module docstring).

    Args:
        local_points: per demonstration ``(T_m, P, 8)``, the samples seen from every frame.
        seed: seeds the k-means starts.
        max_branches: largest B tried (at most M // 2: every instance needs two demonstrations).
    """
    features, floors = end_features(local_points)
    n_demos, n_features = features.shape
    n_frames = local_points[0].shape[1]
    candidates, labelings = [], []
    for n_branches in range(1, max(1, min(max_branches, n_demos // 2)) + 1):
        log_likelihood, responsibilities = _best_mixture(features, floors, n_branches, n_frames, seed)
        labels = np.argmax(responsibilities, axis=1)
        n_parameters = n_branches * 2 * n_features + n_branches - 1
        bic = -2.0 * log_likelihood + n_parameters * np.log(n_demos)
        smallest = int(np.bincount(labels, minlength=n_branches).min())
        if n_branches == 1:
            separation = np.inf
        else:   # a cluster of fewer than two demonstrations is not admissible anyway
            separation = _separation(features, floors, labels, n_branches) if smallest >= 2 else 0.0
        candidates.append(BranchCandidate(n_branches, float(bic), smallest, separation))
        labelings.append(labels)
    admissible = [i for i, c in enumerate(candidates)
                  if c.n_branches == 1 or (c.smallest >= 2 and c.separation >= min_separation)]
    chosen = min(admissible, key=lambda i: candidates[i].bic)
    return BranchSelection(candidates[chosen].n_branches, _relabelled(labelings[chosen]), tuple(candidates))


def partition(local_points: Sequence[np.ndarray], n_branches: int, seed: int = 0) -> BranchSelection:
    """The instance of every demonstration when B is given: the best mixture of B clusters (module docstring)."""
    features, floors = end_features(local_points)
    if n_branches > len(features):
        return BranchSelection(n_branches, np.arange(len(features)) % n_branches)
    _, responsibilities = _best_mixture(features, floors, n_branches, local_points[0].shape[1], seed)
    return BranchSelection(n_branches, _relabelled(np.argmax(responsibilities, axis=1)))


def _relabelled(labels: np.ndarray) -> np.ndarray:
    """Labels renumbered in order of first appearance (branch 0 holds demonstration 0)."""
    order = {}
    for label in labels:
        order.setdefault(int(label), len(order))
    return np.array([order[int(label)] for label in labels])


def bic(log_likelihood: float, n_components: int, n_frames: int, n_edges: int, n_initial: int,
        n_samples: int, parameters_per_factor: int = 35) -> float:
    """BIC of a TP-HMM: ``−2 LL + n log N`` with n = 35·K·P Gaussian parameters (7 mean and 28 covariance entries
    per component and frame; ``parameters_per_factor`` = 119 for a 14-dimensional pose-and-velocity Gaussian)
    plus the free transition and initial probabilities ``(E − K) + (K_i − 1)``, and N samples."""
    n_parameters = (n_components * n_frames * parameters_per_factor + max(n_edges - n_components, 0)
                    + max(n_initial - 1, 0))
    return -2.0 * log_likelihood + n_parameters * np.log(n_samples)
