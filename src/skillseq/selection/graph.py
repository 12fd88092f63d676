"""The transition graph's share of the search: reachability, closures and an upper bound of a skill's path
log-probability (:mod:`skillseq.selection`)."""

from __future__ import annotations

import numpy as np

from skillseq.skill import Skill


def path_bound(skill: Skill) -> float:
    """An upper bound of the log-probability a path through ``skill`` contributes inside any composed model:
    ``max over component paths of Σ max_d log p_k(d) + Σ log a + log ε`` (entry weight ≤ 1 taken as 1,
    durations truncated at the skill's own mean length, the shortest horizon it appears in)."""
    model = skill.model
    log_init, log_trans, log_exit = model.log_parameters()
    np.fill_diagonal(log_trans, -np.inf)
    stay = model.duration_log_pmf(model.mean_length).max(axis=1)
    best = np.where(np.isfinite(log_init), stay, -np.inf)
    for _ in range(model.n_components):            # Bellman-Ford on the max-product semiring; all weights ≤ 0
        grown = np.maximum(best, np.max(best[:, None] + log_trans, axis=0) + stay)
        if np.array_equal(grown, best):
            break
        best = grown
    return float(np.max(best + log_exit))


def closure(edges: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """``(K,)`` bool: the seeds and every component reachable from them along ``edges`` ``(K, K)``."""
    seen = seeds.copy()
    frontier = np.flatnonzero(seeds)
    while len(frontier):
        fresh = edges[frontier].any(axis=0) & ~seen
        seen |= fresh
        frontier = np.flatnonzero(fresh)
    return seen


def reachability(trans: np.ndarray) -> np.ndarray:
    """``(K, K)`` bool: component j is reachable from i (including i itself) in the transition graph."""
    reach = (np.asarray(trans) > 0) | np.eye(len(trans), dtype=bool)
    while True:
        grown = (reach.astype(np.int64) @ reach.astype(np.int64)) > 0
        if np.array_equal(grown, reach):
            return reach
        reach = grown
