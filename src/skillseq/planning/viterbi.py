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
#: than a third of K²); then the dense (K, K) max is faster (measurements: docs/decisions.md).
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
    """The recursion of :func:`hsmm_viterbi` in plain numpy on validated arrays (diagonal of log_trans
    already −inf): the reference the compiled kernel (:mod:`skillseq.planning.viterbi_kernel`) must equal.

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


@dataclass(frozen=True, eq=False)
class HSMMGraph:
    """The validated graph of an HSMM, prepared once for many decodings (e.g. every replanning cycle).

    Attributes:
        log_init, log_exit: ``(K,)`` log π and log ε; log_trans: ``(K, K)`` log a with a −inf diagonal.
        source, target: ``(E,)`` the edges ``a_ij > 0`` (i ≠ j), sorted by target then source.
        in_start: ``(K+1,)`` edges ``in_start[j]..in_start[j+1]−1`` enter j; in_weight: ``(E,)`` their log a.
    """

    log_init: np.ndarray
    log_trans: np.ndarray
    log_exit: np.ndarray
    source: np.ndarray
    target: np.ndarray
    in_start: np.ndarray
    in_weight: np.ndarray

    @property
    def n_components(self) -> int:
        """K."""
        return self.log_init.size


def hsmm_graph(log_init: np.ndarray, log_trans: np.ndarray, log_exit: np.ndarray) -> HSMMGraph:
    """Check ``log π (K,)``, ``log a (K, K)``, ``log ε (K,)`` and list the edges (see :class:`HSMMGraph`).

    Raises:
        InvalidInput: a wrong shape, a NaN or +inf, or an entry > 0 (probabilities passed for their logs).
    """
    init = validation.log_table(log_init, "log_init", (None,), "K components", True)
    n_components = init.size
    trans = validation.log_table(log_trans, "log_trans", (n_components, n_components), f"K={n_components} from log_init", True)
    exit_ = validation.log_table(log_exit, "log_exit", (n_components,), f"K={n_components} from log_init", True)
    np.fill_diagonal(trans, -np.inf)                  # our own copy; self-transitions are not edges here
    target, source = np.nonzero(np.isfinite(trans.T))  # row-major over (target, source)
    in_start = np.searchsorted(target, np.arange(n_components + 1)).astype(np.int64)
    return HSMMGraph(log_init=init, log_trans=trans, log_exit=exit_, source=source.astype(np.int64),
                     target=target.astype(np.int64), in_start=in_start, in_weight=trans[source, target])


def viterbi_observed(graph: HSMMGraph, log_duration: np.ndarray, n_steps: int, rows: np.ndarray,
                     log_emission_rows: np.ndarray, restrict_final: bool = True) -> ViterbiResult:
    """:func:`hsmm_viterbi` with the emission table given by its observed rows only (the compiled kernel).

    Rows of the ``(T, K)`` table that are not listed are zero (unobserved: ``b_j(ξ_t) = 1``), so planning
    with ξ_1 and ξ_T passes ``rows = [0, T − 1]`` and never builds the table. Same result as
    :func:`hsmm_viterbi` on the dense table, to the last bit (same operations, same tie-breaking).

    Args:
        graph: :func:`hsmm_graph` of the model.
        log_duration: ``(K, D)`` log p_j(d), d = 1..D.
        n_steps: T ≥ 1.
        rows: ``(R,)`` strictly increasing steps in 0..T−1; log_emission_rows: ``(R, K)`` log b_j(ξ_t) there.
        restrict_final: as in :func:`hsmm_viterbi`.
    Raises:
        InvalidInput: wrong shapes or entries; InfeasibleHorizon: no path of T steps (the message says why).
    """
    from skillseq.planning import viterbi_kernel as kernel

    n_components = graph.n_components
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise InvalidInput(f"n_steps: expected an integer number of time steps >= 1, got {n_steps!r}")
    n_steps = int(n_steps)
    duration = validation.log_table(log_duration, "log_duration", (n_components, None),
                          f"K={n_components} components by D >= 1 durations", True)
    rows = np.asarray(rows)
    if rows.ndim != 1 or (rows.size and (not np.issubdtype(rows.dtype, np.integer) or rows[0] < 0
                                         or rows[-1] >= n_steps or np.any(np.diff(rows) <= 0))):
        raise InvalidInput(f"rows: expected strictly increasing integer steps in 0..{n_steps - 1}, got {rows!r}")
    values = validation.log_table(log_emission_rows, "log_emission_rows", (rows.size, n_components),
                        f"one row of K={n_components} per observed step", False) if rows.size else \
        np.zeros((0, n_components))
    impossible = np.isneginf(values)
    finite = np.where(impossible, 0.0, values)
    with np.errstate(over="ignore"):                  # reported just below, naming the input
        totals = np.sum(finite, axis=0)
    if not np.isfinite(totals).all():
        component = int(np.flatnonzero(~np.isfinite(totals))[0])
        raise InvalidInput(f"log_emission: the sum over time of component {component} overflows; "
                           "entries must be log-likelihoods of moderate size")
    lo, hi = kernel.supports(duration)
    restrict = bool(restrict_final)
    first, last = kernel.end_windows(graph.log_init, graph.source, graph.target, graph.log_exit, lo, hi, n_steps,
                                     restrict)
    delta, start_score, _, blocked, below = kernel.forward(
        rows.astype(np.int64), finite, impossible.astype(np.int64), graph.log_init, graph.in_start, graph.source,
        graph.in_weight, duration, lo, hi, first, last, n_steps)
    delta_end = kernel.final_scores(delta, first, last, n_steps)
    final_scores = delta_end + graph.log_exit if restrict else delta_end
    last_component = int(final_scores.argmax())                 # lowest index on ties
    score = float(final_scores[last_component])
    if score == -np.inf:
        if restrict:   # which components can end at T at all, whether final or not, for the message
            first, last = kernel.end_windows(graph.log_init, graph.source, graph.target, graph.log_exit, lo, hi,
                                             n_steps, False)
            delta = kernel.forward(rows.astype(np.int64), finite, impossible.astype(np.int64), graph.log_init,
                                   graph.in_start, graph.source, graph.in_weight, duration, lo, hi, first, last,
                                   n_steps)[0]
            delta_end = kernel.final_scores(delta, first, last, n_steps)
        raise InfeasibleHorizon(_infeasible_message(delta_end, graph.log_exit, n_steps, duration.shape[1],
                                                    bool(impossible.any())))
    path, segments = kernel.backtrack(delta, start_score, blocked, below, graph.in_start, graph.source,
                                      graph.in_weight, duration, lo, hi, first, last, last_component, n_steps)
    path.flags.writeable = False
    return ViterbiResult(path=path, segments=[Segment(int(c), int(a), int(b)) for c, a, b in segments],
                         log_likelihood=score)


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

    Runs the compiled kernel (:func:`viterbi_observed` with every row observed); :func:`decode_reference`
    is the same recursion in plain numpy. For planning with only the first and last observation, call
    :func:`viterbi_observed` with those two rows. Cost O(T·(edges + Σ_j |support_j|)) time, O(T·K) memory.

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
    validation.log_table(log_init, "log_init", (n_components,), f"K={n_components} from log_emission", True)
    graph = hsmm_graph(log_init, log_trans, log_exit)
    return viterbi_observed(graph, log_duration, emission.shape[0], np.arange(emission.shape[0]), emission,
                            restrict_final)


def decode_reference(log_emission: np.ndarray, log_init: np.ndarray, log_trans: np.ndarray, log_exit: np.ndarray,
                     log_duration: np.ndarray, restrict_final: bool = True,
                     edge_list: bool | None = None) -> ViterbiResult:
    """:func:`hsmm_viterbi` in plain numpy, over every cell of the (T, K) table: the reference the compiled
    kernel is tested against (same arguments, same result). ``edge_list`` forces ψ_t's max over the edge
    list (True) or the dense (K, K) table (False); None chooses by :data:`EDGE_LIST_MIN_EDGES`."""
    emission = validation.log_table(log_emission, "log_emission", (None, None), "T time steps by K components", False)
    n_components = emission.shape[1]
    validation.log_table(log_init, "log_init", (n_components,), f"K={n_components} from log_emission", True)
    graph = hsmm_graph(log_init, log_trans, log_exit)
    duration = validation.log_table(log_duration, "log_duration", (n_components, None),
                          f"K={n_components} components by D >= 1 durations", True)
    if edge_list is None:
        edge_list = graph.source.size <= max(EDGE_LIST_MIN_EDGES, n_components * n_components // 3)
    return _decode(emission, graph.log_init, graph.log_trans, graph.log_exit, duration, bool(restrict_final),
                   edge_list)
