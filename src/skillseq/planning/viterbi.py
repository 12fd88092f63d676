"""Modified HSMM Viterbi decoding (the paper's eq. (3); docs/theory.md §9).

Finds the jointly most probable segmentation of T time steps into component segments of an explicit-
duration HSMM, in log space, for any (T, K) emission table. The planning use is the table that is zero
except at the first and last step (only ξ_1 and ξ_T observed), but full tables work the same way, which
makes plain HSMM/HMM decoding a special case (docs/theory.md §16 check 9).

Recursion, with t = 1..T counting elapsed steps and S_j(t) = Σ_{t' ≤ t} log b_j(t'), S_j(0) = 0:

    ψ_0(j) = log π_j                                    (a virtual segment end at time 0)
    δ_t(j) = max_{d=1..min(t,D)} [ψ_{t−d}(j) + log p_j(d) + S_j(t) − S_j(t−d)]
    ψ_t(j) = max_{i≠j, a_ij>0} [δ_t(i) + log a_ij]
    score  = max_j [δ_T(j) + log ε_j]                   (or max_j δ_T(j) without the final restriction)

δ_t(j) is the log-probability of the best path whose segment of j ends exactly after step t.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from skillseq import validation
from skillseq.errors import InfeasibleHorizon, InvalidInput

#: ψ_t uses the edge list unless the graph is both large and dense (more edges than this many and more
#: than a third of K²); then the dense (K, K) max is faster. Measured with numpy 2.4 on one core
#: (bench/planning.py and random graphs): edge list 3.3 vs dense 4.1 ms at K = 3 (complete graph),
#: 32 vs 334 ms at K = 492 with 488 edges, but 58 vs 25 ms at K = 256 (complete graph, T = 200).
EDGE_LIST_MIN_EDGES = 64 * 64


class Segment(NamedTuple):
    """One segment of a decoded path: ``component`` occupies samples ``start .. stop − 1``."""

    component: int
    start: int
    stop: int


@dataclass(frozen=True, eq=False)
class ViterbiResult:
    """Result of :func:`hsmm_viterbi`.

    Attributes:
        path: (T,) int64, read-only; s*_t, the component active at sample t (0-based).
        segments: the run-length form of ``path`` in time order, as (component, start, stop) with
            ``stop`` exclusive; consecutive segments have different components.
        log_likelihood: log-probability of the path and the emissions (eq. (3) at T, with log ε of the last
            component added when the final restriction is on).
    """

    path: np.ndarray
    segments: list[Segment]
    log_likelihood: float


class _DensePredecessors:
    """ψ_t = max over predecessors with the full (K, K) table: O(K²) per step, no index overhead."""

    def __init__(self, log_trans: np.ndarray) -> None:
        self.log_trans = log_trans

    def __call__(self, delta_t: np.ndarray, out: np.ndarray) -> None:
        np.max(delta_t[:, None] + self.log_trans, axis=0, out=out)    # [i, j] = δ_t(i) + log a_ij


class _EdgeListPredecessors:
    """ψ_t = max over predecessors with the list of nonzero edges: O(edges) per step.

    Edges are sorted by destination, so a segmented max over each destination's run of edges gives ψ_t;
    components without incoming edges keep ψ_t = −inf.
    """

    def __init__(self, log_trans: np.ndarray) -> None:
        destination, source = np.nonzero(np.isfinite(log_trans.T))  # row-major over (dst, src)
        self.source = source
        self.weight = log_trans[source, destination]
        self.targets, self.run_starts = np.unique(destination, return_index=True)
        self.values = np.empty(source.size)

    def __call__(self, delta_t: np.ndarray, out: np.ndarray) -> None:
        out.fill(-np.inf)
        if self.source.size:
            np.add(delta_t[self.source], self.weight, out=self.values)
            out[self.targets] = np.maximum.reduceat(self.values, self.run_starts)


def _infeasible_message(delta_end: np.ndarray, log_exit: np.ndarray, n_steps: int, max_duration: int,
                        has_impossible_emission: bool) -> str:
    """Why every path scored −inf: no segment ends at T at all, or none of those that do is final."""
    n_components = delta_end.size
    ending = [int(j) for j in np.flatnonzero(np.isfinite(delta_end))]
    final = [int(j) for j in np.flatnonzero(np.isfinite(log_exit))]
    head = (f"hsmm_viterbi: no state sequence of T={n_steps} steps has nonzero probability "
            f"(K={n_components} components, durations 1..D={max_duration}). ")
    if not ending:
        reason = ("No segment of any component can end at step T: the horizon is too short or too long for the "
                  "durations and transitions (from log_init, log_trans, log_duration).")
    else:
        reason = (f"Segments can end at step T only in components {ending}, but the final components "
                  f"(log_exit > -inf) are {final}, so with restrict_final=True no path ends in a final component.")
    emission = (" Some log_emission entries are -inf, which also excludes components at those steps."
                if has_impossible_emission else "")
    return head + reason + emission + " Change T, or widen the durations (sigma_min)."


def _decode(log_emission: np.ndarray, log_init: np.ndarray, log_trans: np.ndarray, log_exit: np.ndarray,
            log_duration: np.ndarray, restrict_final: bool, edge_list: bool) -> ViterbiResult:
    """The recursion of :func:`hsmm_viterbi` on validated arrays (diagonal of log_trans already −inf).

    The forward pass keeps only the maxima δ and ψ (a max reduction is several times cheaper than an
    argmax along the same axis); the maximizing duration and predecessor are recomputed for the few
    segments of the returned path from the stored tables, with the same floating-point operations, so
    they are exactly the arguments of the maxima.
    """
    n_steps, n_components = log_emission.shape
    max_duration = log_duration.shape[1]

    # An emission of −inf would turn prefix-sum differences into −inf − (−inf) = NaN, so prefix-sum the
    # finite part and count the impossible entries separately: a segment is impossible iff it contains one.
    impossible = np.isneginf(log_emission)
    has_impossible = bool(impossible.any())
    prefix = np.zeros((n_steps + 1, n_components))
    with np.errstate(over="ignore"):                          # reported just below, naming the input
        np.cumsum(np.where(impossible, 0.0, log_emission), axis=0, out=prefix[1:])
    if not np.isfinite(prefix[-1]).all():
        component = int(np.flatnonzero(~np.isfinite(prefix[-1]))[0])
        raise InvalidInput(f"log_emission: the sum over time of component {component} overflows; "
                           "entries must be log-likelihoods of moderate size")
    impossible_count = np.zeros((n_steps + 1, n_components), dtype=np.int64)
    if has_impossible:
        np.cumsum(impossible, axis=0, out=impossible_count[1:])

    # start_score[t'] = ψ_{t'} − S(t'): the part of δ's candidate that depends on the segment start t',
    # so that δ_t = S(t) + max_d [start_score[t − d] + log p(d)] is one window slice plus a max per step.
    start_score = np.empty((n_steps + 1, n_components))
    start_score[0] = log_init
    delta = np.full((n_steps + 1, n_components), -np.inf)     # row t = δ_t; row 0 unused
    duration_by_d = np.ascontiguousarray(log_duration.T)     # (D, K), row d − 1
    candidates = np.empty((min(max_duration, n_steps), n_components))
    psi_t = np.empty(n_components)
    predecessors = _EdgeListPredecessors(log_trans) if edge_list else _DensePredecessors(log_trans)

    def duration_candidates(t: int, component: slice | int) -> np.ndarray:
        """Row d − 1: start_score[t − d] + log p(d), d = 1..min(t, D); −inf where a segment is impossible."""
        window = min(t, max_duration)
        values = np.add(start_score[t - window:t, component][::-1], duration_by_d[:window, component],
                        out=candidates[:window, component])
        if has_impossible:
            values[impossible_count[t - window:t, component][::-1] < impossible_count[t, component]] = -np.inf
        return values

    for t in range(1, n_steps + 1):
        np.add(duration_candidates(t, slice(None)).max(axis=0), prefix[t], out=delta[t])
        if t < n_steps:
            predecessors(delta[t], psi_t)
            np.subtract(psi_t, prefix[t], out=start_score[t])

    final_scores = delta[n_steps] + log_exit if restrict_final else delta[n_steps]
    last = int(final_scores.argmax())                        # lowest index on ties
    score = float(final_scores[last])
    if score == -np.inf:
        raise InfeasibleHorizon(_infeasible_message(delta[n_steps], log_exit, n_steps, max_duration,
                                                    has_impossible))

    path = np.empty(n_steps, dtype=np.int64)
    segments: list[Segment] = []
    t, component = n_steps, last
    while True:
        # first maximum: the shortest duration on ties
        start = t - (int(duration_candidates(t, component).argmax()) + 1)
        path[start:t] = component
        segments.append(Segment(component, start, t))
        if start == 0:
            break
        # ψ_start(component) came from this column; the first maximum is the lowest-index predecessor
        component, t = int((delta[start] + log_trans[:, component]).argmax()), start
    segments.reverse()
    path.flags.writeable = False
    return ViterbiResult(path=path, segments=segments, log_likelihood=score)


def hsmm_viterbi(log_emission: np.ndarray, log_init: np.ndarray, log_trans: np.ndarray, log_exit: np.ndarray,
                 log_duration: np.ndarray, restrict_final: bool = True) -> ViterbiResult:
    """Most probable state sequence of an HSMM given an emission table: modified Viterbi, eq. (3).

    Log-space max-product recursion of docs/theory.md §9 over segment ends (see the module docstring):
    ψ_0(j) = log π_j; δ_t(j) = max_{d ≤ min(t, D)} [ψ_{t−d}(j) + log p_j(d) + S_j(t) − S_j(t−d)] with
    prefix sums S of ``log_emission``; ψ_t(j) = max_{i≠j} [δ_t(i) + log a_ij] over the edges with
    a_ij > 0 (the diagonal of ``log_trans`` is ignored: an HSMM re-enters a state only through its
    duration); termination j* = argmax_j [δ_T(j) + log ε_j] (``restrict_final=True``: the path must end
    in a final component, docs/theory.md §15) or argmax_j δ_T(j) (the paper's plain eq. (3)); backtracking
    through the recorded argmax durations and predecessors. Ties go to the lowest index: the lowest
    component at the end and as predecessor, the shortest duration.

    For planning with only the first and last observation, ``log_emission`` is zero except rows 0 and
    T − 1 (the paper's b̃). Cost O(T·(edges + D·K)) time, O(T·K) memory.

    Args:
        log_emission: (T, K) log b_j(ξ_t); −inf allowed (component impossible at that step).
        log_init: (K,) log π_j.
        log_trans: (K, K) log a_ij, −inf for absent edges; the diagonal is not used.
        log_exit: (K,) log ε_j, the log-probability that the sequence ends after a segment of j.
        log_duration: (K, D) log p_j(d) for d = 1..D (e.g. :func:`skillseq.models.durations.duration_log_pmf`).
        restrict_final: end in a component with ε_j > 0 and add log ε_j to the log-likelihood.
    Returns:
        :class:`ViterbiResult` with the (T,) path, its segments and its log-probability.
    Raises:
        InvalidInput: a wrong shape, a NaN or +inf, or a log-probability table with entries > 0.
        InfeasibleHorizon: every state sequence of length T has probability 0 (the message says why).
    """
    emission = validation.log_table(log_emission, "log_emission", (None, None), "T time steps by K components", False)
    n_components = emission.shape[1]
    init = validation.log_table(log_init, "log_init", (n_components,), f"K={n_components} from log_emission", True)
    trans = validation.log_table(log_trans, "log_trans", (n_components, n_components),
                       f"K={n_components} from log_emission", True)
    exit_ = validation.log_table(log_exit, "log_exit", (n_components,), f"K={n_components} from log_emission", True)
    duration = validation.log_table(log_duration, "log_duration", (n_components, None),
                          f"K={n_components} components by D >= 1 durations", True)
    np.fill_diagonal(trans, -np.inf)                  # our own copy; self-transitions are not edges here
    n_edges = int(np.isfinite(trans).sum())
    edge_list = n_edges <= max(EDGE_LIST_MIN_EDGES, n_components * n_components // 3)
    return _decode(emission, init, trans, exit_, duration, bool(restrict_final), edge_list)
