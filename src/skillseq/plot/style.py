"""The figures' common style: size, colours (one per component, the same in every figure) and saving."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
from matplotlib import patheffects
from matplotlib.colors import LinearSegmentedColormap
from matplotlib.figure import Figure

from skillseq.errors import InvalidInput

#: 1600 × 900 pixels.
FIGURE_SIZE = (16.0, 9.0)
DPI = 100

#: The two planes of positions in :func:`plot_skill`: x–y (from above, for an upright object frame) and x–z.
PROJECTIONS = ((0, 1), (0, 2))
AXIS_NAMES = "xyz"

#: Transition arrows shade from light grey (a_hk → 0) to black (a_hk = 1), as in the paper's Fig. 3.
TRANSITION_CMAP = LinearSegmentedColormap.from_list("transition", ["#d0d0d0", "#000000"])

REFERENCE_COLOR = "black"
EXECUTED_COLOR = "tab:red"
DEMONSTRATION_COLOR = "0.45"
OTHER_BRANCH_COLOR = "0.85"

OUTLINE = [patheffects.withStroke(linewidth=2.5, foreground="white")]


def component_colors(n_components: int) -> np.ndarray:
    """Deterministic, distinct colours ``(n_components, 4)`` RGBA for components 0..K−1.

    Up to 10 components: matplotlib's ``tab10``. Beyond: 60 colours from ``tab20``, ``tab20b`` and
    ``tab20c``, reordered so that the darkest shades come first and neighbouring indices differ in hue
    (the tables list the shades of one hue side by side); more than 60 components repeat them.
    """
    if n_components <= 10:
        rgb = np.asarray(matplotlib.colormaps["tab10"].colors)[:n_components]
    else:
        tab20 = np.asarray(matplotlib.colormaps["tab20"].colors)
        palette = [tab20[0::2], tab20[1::2]]                     # 10 saturated hues, then their light partners
        for name in ("tab20b", "tab20c"):
            table = np.asarray(matplotlib.colormaps[name].colors).reshape(5, 4, 3)   # 5 hues × 4 shades
            palette.extend(table[:, shade] for shade in range(4))
        table = np.concatenate(palette)
        rgb = table[np.arange(n_components) % len(table)]
    return np.c_[rgb, np.ones(len(rgb))]


def save_figure(figure: Figure, path: str | Path | None) -> None:
    """Save ``figure`` to ``path`` (PNG unless the suffix names another format matplotlib writes; parent
    directories are created); nothing for None."""
    if path is None:
        return
    path = Path(path)
    suffix = path.suffix.lower().lstrip(".") or "png"
    supported = figure.canvas.get_supported_filetypes()
    if suffix not in supported:
        raise InvalidInput(f"path: {path}: cannot write '.{suffix}' figures; use one of "
                           f"{', '.join('.' + name for name in sorted(supported))}")
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, format=suffix)
