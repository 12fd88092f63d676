"""Initial hard assignments of samples to components before EM (docs/theory.md §6.3).

* :func:`kbins_labels` — single-branch skills: every demonstration is cut into K equal time slices and
  slice k goes to component k (Calinon's k-bins).
* :func:`kmeans_labels` — multi-branch skills: k-means++ (several restarts, lowest inertia kept) on
  scaled per-sample features (:func:`sample_features`): position and orientation in every frame, the
  gripper, and the phase ``t / T_m``. Branches then separate by where they go in the frames, not by time
  alone.

[decision] The orientation features are the entries of the rotation matrix R(q), not ``Log_e(q)``
(docs/theory.md §6.3): ``Log_e`` jumps between ±(π/2)n where a demonstration passes a half turn (common for a tool
pointing down, q ≈ (0, 1, 0, 0)), which splits one phase of a demonstration into two alternating clusters;
R(q) is smooth and the same for q and −q.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from skillseq.errors import InvalidInput
from skillseq.geometry import quaternion


def kbins_labels(lengths: Sequence[int], n_components: int) -> np.ndarray:
    """Component of every sample (demos concatenated) from K equal time slices per demo, shape ``(N,)``."""
    labels = [np.minimum((np.arange(length) * n_components) // length, n_components - 1) for length in lengths]
    return np.concatenate(labels)


FEATURE_SCALINGS = ("column", "block")
"""How :func:`sample_features` scales the k-means features (see there)."""


def sample_features(local_points: Sequence[np.ndarray], scaling: str = "column") -> np.ndarray:
    """Scaled features ``(N, 12P + 2)`` of demos ``[(T_m, P, 8)]``: per frame position and R(q), gripper, phase.

    ``scaling="column"`` (default): every column is divided by its standard deviation (constant columns are
    left as they are). ``scaling="block"``: each frame's position block (3 columns) and rotation block (9
    columns) is divided by the square root of its total variance, and the gripper and the phase
    ``t / (T_m − 1)`` are scaled to variance P each; every frame then weighs the same and time and the
    gripper together weigh as much as all frames, whatever the number of frames P.

    [decision] Why "block" exists: per column, an entry that barely varies (a rotation entry of a hand that
    keeps its orientation up to a few degrees between demonstrations) weighs as much as a whole motion, and
    with several frames the phase is one column among 12P + 2, so k-means may cluster by small offsets
    instead of by phase. Why "column" stays the default, and what each does on the simulated skills:
    docs/decisions.md ("Learning").
    """
    if scaling not in FEATURE_SCALINGS:
        raise InvalidInput(f"feature_scaling: expected one of {FEATURE_SCALINGS}, got {scaling!r}")
    positions, rotations, grippers, phases = [], [], [], []
    for points in local_points:
        length = len(points)
        positions.append(points[:, :, :3].reshape(length, -1))
        rotations.append(quaternion.to_matrix(points[:, :, 3:7]).reshape(length, -1))
        grippers.append(points[:, 0, 7:8])
        phases.append((np.arange(length) / max(length - 1, 1))[:, None])
    position, rotation = np.concatenate(positions), np.concatenate(rotations)
    gripper, phase = np.concatenate(grippers), np.concatenate(phases)
    if scaling == "column":
        features = np.concatenate([position, rotation, gripper, phase], axis=1)
        spread = features.std(axis=0)
        return features / np.where(spread > 1e-12, spread, 1.0)
    n_frames = local_points[0].shape[1]
    blocks = []
    for p in range(n_frames):
        blocks += [position[:, 3 * p:3 * p + 3], rotation[:, 9 * p:9 * p + 9]]
    scaled = [block / _spread(block) for block in blocks]
    scaled += [np.sqrt(n_frames) * gripper / _spread(gripper), np.sqrt(n_frames) * phase / _spread(phase)]
    return np.concatenate(scaled, axis=1)


def _spread(block: np.ndarray) -> float:
    """Square root of the total variance of the columns of ``block (N, D)``; 1 for a constant block."""
    spread = float(np.sqrt(block.var(axis=0).sum()))
    return spread if spread > 1e-12 else 1.0


def kmeans_labels(features: np.ndarray, n_components: int, rng: np.random.Generator, restarts: int = 10,
                  max_iterations: int = 100) -> np.ndarray:
    """k-means++ labels ``(N,)`` of ``features (N, D)``: the lowest-inertia of ``restarts`` seeded runs.

    The restarts run side by side (one batched distance product per Lloyd iteration).
    """
    seeds = np.stack([_kmeanspp_centers(features, n_components, rng) for _ in range(restarts)])
    labels, inertia = _lloyd(features, seeds, max_iterations)
    return labels[int(np.argmin(inertia))]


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


def _lloyd(features: np.ndarray, centers: np.ndarray, max_iterations: int) -> tuple[np.ndarray, np.ndarray]:
    """Lloyd iterations of R runs at once from ``centers (R, K, D)`` → labels ``(R, N)``, inertia ``(R,)``.

    An empty cluster takes the sample farthest from its center.
    """
    n_runs, n_clusters, _ = centers.shape
    n_samples = len(features)
    centers = centers.copy()
    labels = np.full((n_runs, n_samples), -1)
    squared_norms = np.sum(features**2, axis=1)
    samples = np.arange(n_samples)
    active = np.arange(n_runs)                           # runs whose labels still change
    for _ in range(max_iterations):
        runs = len(active)
        # ‖x − c‖² = ‖x‖² − 2 x·c + ‖c‖², the cross term of all runs as one (N, D) × (D, R·K) product
        cross = (features @ centers[active].reshape(runs * n_clusters, -1).T).reshape(n_samples, runs, n_clusters)
        distances = np.maximum(squared_norms[None, :, None] - 2.0 * np.swapaxes(cross, 0, 1)
                               + np.sum(centers[active] ** 2, axis=2)[:, None, :], 0.0)      # (R, N, K)
        new_labels = np.argmin(distances, axis=2)
        for run in range(runs):
            counts = np.bincount(new_labels[run], minlength=n_clusters)
            for empty in np.flatnonzero(counts == 0):
                own = distances[run, samples, new_labels[run]]
                farthest = int(np.argmax(np.where(counts[new_labels[run]] > 1, own, -1.0)))
                counts[new_labels[run, farthest]] -= 1
                new_labels[run, farthest] = empty
                counts[empty] = 1
        changed = ~np.all(new_labels == labels[active], axis=1)
        labels[active] = new_labels
        active = active[changed]
        if not len(active):
            break
        cluster = (labels[active] + n_clusters * np.arange(len(active))[:, None]).ravel()
        size = len(active) * n_clusters
        sizes = np.bincount(cluster, minlength=size)
        sums = np.stack([np.bincount(cluster, weights=np.tile(column, len(active)), minlength=size)
                         for column in features.T], axis=1)
        centers[active] = (sums / sizes[:, None]).reshape(len(active), n_clusters, -1)
    inertia = np.sum((features[None] - centers[np.arange(n_runs)[:, None], labels]) ** 2, axis=(1, 2))
    return labels, inertia


MIN_COMPONENTS_PER_BRANCH = 2
"""Fewest components a branch gets from :func:`allot_components` (a motion and its final dwell)."""


def allot_components(branch_sizes: Sequence[int], n_components: int,
                     minimum: int = MIN_COMPONENTS_PER_BRANCH) -> np.ndarray:
    """Components per branch ``(B,)``: proportional to the branch's demonstrations (largest remainders),
    at least ``minimum`` each (fewer only when K < B·minimum), summing to K."""
    sizes = np.asarray(branch_sizes, dtype=float)
    n_branches = len(sizes)
    if n_components < n_branches:
        raise InvalidInput(f"n_components: {n_components} components cannot hold {n_branches} branches")
    floor = min(minimum, n_components // n_branches)
    spare = n_components - floor * n_branches
    share = spare * sizes / sizes.sum()
    allotment = floor + np.floor(share).astype(int)
    remainder = n_components - allotment.sum()
    # largest remainders first; ties go to the earlier branch
    allotment[np.argsort(-(share - np.floor(share)), kind="stable")[:remainder]] += 1
    return allotment


def branch_kbins_labels(lengths: Sequence[int], branch_of_demo: Sequence[int], allotment: Sequence[int]) -> np.ndarray:
    """k-bins within branches: a demonstration of branch b is cut into ``allotment[b]`` equal time slices,
    slice j going to component ``offset_b + j`` (branch b owns the components ``offset_b ..
    offset_b + allotment[b] − 1``, its last one ending every one of its demonstrations). Shape ``(N,)``."""
    offsets = np.concatenate([[0], np.cumsum(allotment)])
    labels = [offsets[b] + kbins_labels([length], int(allotment[b])) for length, b in zip(lengths, branch_of_demo)]
    return np.concatenate(labels)
