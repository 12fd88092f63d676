"""The HSMM Viterbi recursion of eq. (3) compiled with numba, restricted to the cells a path can use.

    lo, hi = supports(log_duration)
    first, last = end_windows(log_init, source, target, log_exit, lo, hi, T, restrict_final)
    delta, start_score, prefix, blocked, below = forward(rows, values, impossible, log_init, ..., T)
    path, segments = backtrack(delta, start_score, blocked, below, ..., last_component, T)

Same recursion, floating-point operations and tie-breaking as the plain numpy reference
(:func:`skillseq.planning.viterbi.decode_reference`), so both return the same s*; what it skips:

* **Unobserved rows.** The emission table is given as its observed rows only (``rows`` ``(R,)``, ``values``
  ``(R, K)``): planning observes ξ_1 and ξ_T, so the prefix sums ``S_j(t)`` are piecewise constant and a
  dense ``(T, K)`` table is never built.
* **Durations outside each component's support.** ``log p_j(d) = −inf`` outside ``lo_j..hi_j``
  (:func:`skillseq.models.durations.duration_support`), so δ_t(j) maximizes over those durations only.
* **Unreachable times.** A segment of j can end at t only if some path from an initial component gets
  there (``t ∈ [a_j, b_j]``, the shortest and longest sums of supports along the graph) and can still end
  in a final component exactly at T (``T − t ∈ [r_j, R_j]``); other cells are −inf in the reference too,
  or cannot lie on an optimal path, so they are not computed.

Cost ``O(T·E + Σ_j (b̃_j − ã_j)(hi_j − lo_j + 1))`` instead of ``O(T·(E + D·K))``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

NEG_INF = -np.inf


@njit(cache=True)
def supports(log_duration):
    """``lo (K,)``, ``hi (K,)``: first and last duration (1-based) with a finite log p; 0, −1 if none."""
    n_components, max_duration = log_duration.shape
    lo = np.zeros(n_components, np.int64)
    hi = np.full(n_components, -1, np.int64)
    for j in range(n_components):
        for d in range(max_duration):
            if log_duration[j, d] > NEG_INF:
                if hi[j] < 0:
                    lo[j] = d + 1
                hi[j] = d + 1
    return lo, hi


@njit(cache=True)
def _relax(tails, heads, through, lo, hi, low, high, n_steps):
    """Relax ``low``/``high`` (in place) along the edges ``tails[e] → heads[e]`` until nothing changes:
    ``low[head] ≤ low[tail] + lo[k]`` and ``high[head] ≥ min(high[tail] + hi[k], T)`` with ``k = through[e]``,
    the component whose duration the edge adds; tails with ``high < 0`` (unreached) are skipped."""
    changed = True
    while changed:
        changed = False
        for e in range(tails.size):
            i, j, k = tails[e], heads[e], through[e]
            if high[i] < 0 or hi[k] < 1:
                continue
            if low[i] + lo[k] < low[j]:
                low[j] = low[i] + lo[k]
                changed = True
            candidate = min(high[i] + hi[k], n_steps)
            if candidate > high[j]:
                high[j] = candidate
                changed = True


@njit(cache=True)
def end_windows(log_init, source, target, log_exit, lo, hi, n_steps, restrict_final):
    """``first (K,)``, ``last (K,)``: the steps at which a segment of j may end on a path of T steps.

    Bellman–Ford style relaxations over the edges (``source[e] → target[e]``) for the earliest/latest end
    (``a_j = lo_j + min_pred a``, ``b_j = hi_j + max_pred b``, capped at T) and the fewest/most steps left
    after it (``r_j = min_succ (lo + r)``, ``R_j = max_succ (hi + R)``, 0 at a final component). A cycle
    only drives the latest values up to the cap, so the loops end.
    """
    n_components = lo.size
    big = n_steps + 1
    early = np.full(n_components, big, np.int64)
    late = np.full(n_components, -1, np.int64)
    for j in range(n_components):
        if log_init[j] > NEG_INF and hi[j] >= 1:
            early[j] = lo[j]
            late[j] = min(hi[j], n_steps)
    _relax(source, target, target, lo, hi, early, late, n_steps)
    fewest = np.full(n_components, big, np.int64)
    most = np.full(n_components, -1, np.int64)
    for j in range(n_components):
        if not restrict_final or log_exit[j] > NEG_INF:
            fewest[j] = 0
            most[j] = n_steps if not restrict_final else 0
    _relax(target, source, target, lo, hi, fewest, most, n_steps)
    first = np.maximum(early, n_steps - most)
    last = np.minimum(late, n_steps - fewest)
    return first, last


@njit(cache=True)
def forward(rows, values, impossible, log_init, in_start, in_source, in_weight, log_duration, lo, hi, first, last,
            n_steps):
    """δ and the start scores ``ψ_t − S(t)``, both component-major ``(K, T+1)`` so that the duration loop
    reads contiguous memory and defined only inside the windows (read them through :func:`final_scores` and
    :func:`backtrack`); the prefix sums ``(R+1, K)`` of the observed rows, their impossible counts and the
    row index of every t."""
    n_rows, n_components = values.shape
    prefix = np.zeros((n_rows + 1, n_components))
    blocked = np.zeros((n_rows + 1, n_components), np.int64)
    any_blocked = False
    for r in range(n_rows):
        for j in range(n_components):
            prefix[r + 1, j] = prefix[r, j] + values[r, j]
            blocked[r + 1, j] = blocked[r, j] + impossible[r, j]
            if impossible[r, j]:
                any_blocked = True
    below = np.zeros(n_steps + 1, np.int64)          # number of observed rows < t
    r = 0
    for t in range(n_steps + 1):
        while r < n_rows and rows[r] < t:
            r += 1
        below[t] = r
    # Only cells inside the windows are written, and only those are read: a segment of j ends in
    # [first_j, last_j] and starts in [first_j − hi_j, last_j − lo_j] (ψ is needed there only).
    start_score = np.empty((n_components, n_steps + 1))
    delta = np.empty((n_components, n_steps + 1))
    start_score[:, 0] = log_init
    start_first = np.maximum(first - hi, 1)
    start_last = np.minimum(last - lo, n_steps - 1)
    for t in range(1, n_steps + 1):
        m = below[t]
        for j in range(n_components):
            if t < first[j] or t > last[j]:
                continue
            best = NEG_INF
            top = min(hi[j], t)
            scores = start_score[j]
            durations = log_duration[j]
            for d in range(lo[j], top + 1):
                if any_blocked and blocked[below[t - d], j] < blocked[m, j]:
                    continue
                value = scores[t - d] + durations[d - 1]
                if value > best:
                    best = value
            delta[j, t] = best + prefix[m, j]
        if t < n_steps:
            for j in range(n_components):
                if t < start_first[j] or t > start_last[j]:
                    continue
                psi = NEG_INF
                for e in range(in_start[j], in_start[j + 1]):
                    i = in_source[e]
                    if t < first[i] or t > last[i]:
                        continue
                    value = delta[i, t] + in_weight[e]
                    if value > psi:
                        psi = value
                start_score[j, t] = psi - prefix[m, j]
    return delta, start_score, prefix, blocked, below


@njit(cache=True)
def final_scores(delta, first, last, n_steps):
    """δ_T ``(K,)``: −inf for components that cannot end at T."""
    scores = np.full(delta.shape[0], NEG_INF)
    for j in range(delta.shape[0]):
        if first[j] <= n_steps <= last[j]:
            scores[j] = delta[j, n_steps]
    return scores


@njit(cache=True)
def backtrack(delta, start_score, blocked, below, in_start, in_source, in_weight, log_duration, lo, hi, first, last,
              last_component, n_steps):
    """s* from the end: the shortest maximizing duration and the lowest-index maximizing predecessor."""
    path = np.empty(n_steps, np.int64)
    segments = np.empty((n_steps, 3), np.int64)
    n_segments = 0
    t, component = n_steps, last_component
    while True:
        best, best_d = NEG_INF, 1
        m = below[t]
        for d in range(lo[component], min(hi[component], t) + 1):
            if blocked[below[t - d], component] < blocked[m, component]:
                continue
            value = start_score[component, t - d] + log_duration[component, d - 1]
            if value > best:
                best, best_d = value, d
        start = t - best_d
        path[start:t] = component
        segments[n_segments, 0], segments[n_segments, 1], segments[n_segments, 2] = component, start, t
        n_segments += 1
        if start == 0:
            break
        best, chosen = NEG_INF, -1
        for e in range(in_start[component], in_start[component + 1]):
            if start < first[in_source[e]] or start > last[in_source[e]]:
                continue
            value = delta[in_source[e], start] + in_weight[e]
            if value > best:
                best, chosen = value, in_source[e]
        component, t = chosen, start
    return path, segments[:n_segments][::-1].copy()
