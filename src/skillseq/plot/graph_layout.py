"""Layout of an HSMM graph for drawing: nodes in columns by their distance from an initial component, rows
ordered so that branches stay apart, long chains wrapped into bands (numpy only, no matplotlib).

    column, row = layers(model.trans, model.initial_components)
    xy, adjacent = positions(column, row)
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

#: Width / height the graph layout aims at (the graph panel of a 16 × 9 figure).
GRAPH_ASPECT = 1.8
#: Column spacing of the graph, in rows: at least MIN (short arrows stay visible), at most MAX.
MIN_COLUMN_SPACING, MAX_COLUMN_SPACING = 1.6, 6.0


def layers(trans: np.ndarray, initial: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Node columns ``(K,)`` and rows ``(K,)`` of the HSMM graph.

    Column: fewest transitions from an initial component (unreachable components get a last column).
    Rows: centred in each column, ordered by the mean row of each node's neighbours so that branches
    stay apart (a few barycentric sweeps; deterministic, ties keep index order).
    """
    n = len(trans)
    column = np.full(n, -1)
    column[initial] = 0
    frontier, depth = list(initial), 0
    while frontier:
        depth += 1
        frontier = sorted({k for h in frontier for k in np.flatnonzero(trans[h]) if column[k] < 0})
        column[frontier] = depth
    column[column < 0] = column.max() + 1
    members = [list(np.flatnonzero(column == c)) for c in range(column.max() + 1)]

    def rows() -> np.ndarray:
        row = np.zeros(n)
        for nodes in members:
            row[nodes] = np.arange(len(nodes))[::-1] - (len(nodes) - 1) / 2.0
        return row

    weights = trans + trans.T
    for _ in range(3):
        for sweep in (members[1:], members[-2::-1]):
            for nodes in sweep:
                row = rows()
                keys = [(row @ weights[k]) / weights[k].sum() if weights[k].sum() > 0 else row[k] for k in nodes]
                nodes[:] = [nodes[i] for i in np.argsort(-np.asarray(keys), kind="stable")]
    return column, rows()


def positions(column: np.ndarray, row: np.ndarray) -> tuple[np.ndarray, Callable[[int, int], bool]]:
    """Node positions ``(K, 2)`` (rows one unit apart) and whether an edge h→k joins neighbouring columns.

    Columns are spread to fill a panel of :data:`GRAPH_ASPECT`; a graph too long for it (a long chain,
    e.g. a one-branch skill with many components) is wrapped into bands stacked top to bottom, every other
    band running right to left so that the edge into the next band is a short step down.
    """
    n_columns, n_rows = column.max() + 1, np.bincount(column).max()

    def aspect(bands: int) -> float:
        per_band = -(-n_columns // bands)
        return (per_band * MIN_COLUMN_SPACING + 3.4) / (bands * (n_rows + 1.0) + 0.6)

    bands = min(range(1, n_columns + 1), key=lambda b: abs(np.log(aspect(b) / GRAPH_ASPECT)))
    per_band = -(-n_columns // bands)
    band, local = np.divmod(column, per_band)
    local = np.where(band % 2 == 1, per_band - 1 - local, local)
    height = bands * (n_rows + 1.0) - 1.0
    spacing = float(np.clip((GRAPH_ASPECT * (height + 1.6) - 3.4) / max(per_band - 1, 1), MIN_COLUMN_SPACING,
                            MAX_COLUMN_SPACING))
    positions = np.c_[local * spacing, row - band * (n_rows + 1.0)]

    def adjacent(h: int, k: int) -> bool:
        direction = 1 if band[h] % 2 == 0 else -1
        along = band[h] == band[k] and local[k] == local[h] + direction
        return along or (band[k] == band[h] + 1 and local[k] == local[h])

    return positions, adjacent
