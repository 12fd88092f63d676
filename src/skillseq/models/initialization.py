"""Initial hard assignments of samples to components before EM (math.md §6.3).

* :func:`kbins_labels` — single-branch skills: every demonstration is cut into K equal time slices and
  slice k goes to component k (Calinon's k-bins).
* :func:`kmeans_labels` — multi-branch skills: k-means++ (several restarts, lowest inertia kept) on
  standardized per-sample features: position and ``Log_e(q)`` in every frame, the gripper, and the phase
  ``t / T_m``. Branches then separate by where they go in the frames, not by time alone.

[decision] The orientation features are the entries of the rotation matrix R(q), not ``Log_e(q)`` as in
math.md §6.3: ``Log_e`` jumps between ±(π/2)n where a demonstration passes a half turn (common for a tool
pointing down, q ≈ (0, 1, 0, 0)), which splits one phase of a demonstration into two alternating clusters;
R(q) is smooth and the same for q and −q.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from skillseq.geometry import quaternion


def kbins_labels(lengths: Sequence[int], n_components: int) -> np.ndarray:
    """Component of every sample (demos concatenated) from K equal time slices per demo, shape ``(N,)``."""
    labels = [np.minimum((np.arange(length) * n_components) // length, n_components - 1) for length in lengths]
    return np.concatenate(labels)


def sample_features(local_points: Sequence[np.ndarray]) -> np.ndarray:
    """Standardized features ``(N, 12P + 2)`` of demos ``[(T_m, P, 8)]``: per frame position and R(q),
    gripper, phase; every column divided by its standard deviation (constant columns are left as they are)."""
    rows = []
    for points in local_points:
        length = len(points)
        position = points[:, :, :3].reshape(length, -1)
        rotation = quaternion.to_matrix(points[:, :, 3:7]).reshape(length, -1)
        gripper = points[:, 0, 7:8]
        phase = (np.arange(length) / max(length - 1, 1))[:, None]
        rows.append(np.concatenate([position, rotation, gripper, phase], axis=1))
    features = np.concatenate(rows)
    spread = features.std(axis=0)
    return features / np.where(spread > 1e-12, spread, 1.0)


def kmeans_labels(features: np.ndarray, n_components: int, rng: np.random.Generator, restarts: int = 10,
                  max_iterations: int = 100) -> np.ndarray:
    """k-means++ labels ``(N,)`` of ``features (N, D)``: the lowest-inertia of ``restarts`` seeded runs."""
    best_labels, best_inertia = None, np.inf
    for _ in range(restarts):
        labels, inertia = _lloyd(features, _kmeanspp_centers(features, n_components, rng), max_iterations)
        if inertia < best_inertia:
            best_labels, best_inertia = labels, inertia
    return best_labels


def _kmeanspp_centers(features: np.ndarray, n_components: int, rng: np.random.Generator) -> np.ndarray:
    """k-means++ seeding: each new center drawn with probability proportional to the squared distance."""
    centers = [features[rng.integers(len(features))]]
    closest = np.sum((features - centers[0]) ** 2, axis=1)
    for _ in range(1, n_components):
        total = closest.sum()
        index = rng.choice(len(features), p=closest / total) if total > 0 else rng.integers(len(features))
        centers.append(features[index])
        closest = np.minimum(closest, np.sum((features - features[index]) ** 2, axis=1))
    return np.array(centers)


def _lloyd(features: np.ndarray, centers: np.ndarray, max_iterations: int) -> tuple[np.ndarray, float]:
    """Lloyd iterations from ``centers``; an empty cluster takes the sample farthest from its center."""
    labels = np.full(len(features), -1)
    for _ in range(max_iterations):
        distances = np.sum((features[:, None, :] - centers[None]) ** 2, axis=2)
        new_labels = np.argmin(distances, axis=1)
        for k in range(len(centers)):
            if not np.any(new_labels == k):
                farthest = int(np.argmax(distances[np.arange(len(features)), new_labels]))
                new_labels[farthest] = k
        if np.array_equal(new_labels, labels):
            break
        labels = new_labels
        centers = np.array([features[labels == k].mean(axis=0) for k in range(len(centers))])
    inertia = float(np.sum((features - centers[labels]) ** 2))
    return labels, inertia
