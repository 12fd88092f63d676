"""The skill figure, in the style of the paper's Fig. 3: components in one frame, the HSMM graph, durations.

    plot_skill(grasp, demos, path="grasp.png")
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Ellipse, FancyArrowPatch

from skillseq.demonstration import Demonstration
from skillseq.errors import UnknownFrame
from skillseq.geometry import frames as frame_ops
from skillseq.plot import graph_layout
from skillseq.plot.style import (AXIS_NAMES, DEMONSTRATION_COLOR, DPI, FIGURE_SIZE, OUTLINE, PROJECTIONS, TRANSITION_CMAP,
                                 component_colors, save_figure)
from skillseq.skill import Skill
from skillseq.state import RESERVED_FRAMES

def plot_skill(skill: Skill, demonstrations: Sequence[Demonstration] | None = None, frame: str | None = None,
               path: str | Path | None = None) -> Figure:
    """The skill in the style of the paper's Fig. 3: its components in one frame, and its HSMM.

    Left, positions in the local coordinates of ``frame``, where all demonstrations align, on its x–y and
    x–z planes (equal scales; ``+`` marks the frame's origin): every demonstration sample is a dot
    coloured by its component in :meth:`Skill.decode` (the fully observed Viterbi path), and every
    component with a factor in the frame is drawn as its 1-σ ellipse (the marginal of its position
    covariance on the plane) numbered k. Right, the HSMM: one node per component in its colour, in
    columns by the number of transitions from an initial component (long chains wrap into bands);
    initial components (π_k > 0) have an incoming stub labelled π_k, final components (ε_k > 0) a double
    ring labelled ε_k, and every transition a_hk > 0 is an arrow shaded from light grey (low) to black
    (high). Below, the duration pmf p_k(d) of every component over d in steps (bottom axis) and seconds
    (top axis), one row per component, each scaled to its peak.

    Args:
        skill: a learned or loaded skill.
        demonstrations: drawn when given (each must hold ``frame``); None or empty draws the model only.
        frame: one of ``skill.frames``; default: the first object frame (the first frame if the skill
            has only ``"r"``/``"g"``).
        path: where to save the figure.
    Returns:
        The figure (1600 × 900 px). Axes labels: ``"projection xy"``, ``"projection xz"``, ``"graph"``,
        ``"durations"``. Gids: ellipses ``"ellipse k"`` (:class:`~matplotlib.patches.Ellipse`, one per
        projection and component with a factor in ``frame``), nodes ``"node k"`` and the outer ring of
        final components ``"final k"`` (:class:`~matplotlib.patches.Circle`).
    Raises:
        UnknownFrame: ``frame`` is not a frame of the skill, or a demonstration lacks it.
    """
    frame, frame_index = checked_frame(skill, frame)
    model = skill.model
    colors = component_colors(model.n_components)
    demonstrations = list(demonstrations or [])
    local = [frame_ops.to_local(demo.frame_pose(frame, 0), demo.robot) for demo in demonstrations]
    sequences = [skill.decode(demo) for demo in demonstrations]

    figure = Figure(figsize=FIGURE_SIZE, dpi=DPI, layout="constrained")
    outer = figure.add_gridspec(1, 2, width_ratios=[1.0, 1.25])
    left = outer[0].subgridspec(2, 1)
    right = outer[1].subgridspec(2, 1, height_ratios=[1.7, 1.0])

    factor_means, factor_covariances = _frame_factors(skill, frame_index)
    for row, (i, j) in enumerate(PROJECTIONS):
        axes = figure.add_subplot(left[row], label=f"projection {AXIS_NAMES[i]}{AXIS_NAMES[j]}")
        _draw_projection(axes, frame, local, sequences, factor_means, factor_covariances, colors, (i, j))
        axes.set_title(f"frame '{frame}', {AXIS_NAMES[i]}–{AXIS_NAMES[j]}: components (1 σ)"
                       + (f", {len(demonstrations)} demonstrations by decoded component" if demonstrations else ""),
                       fontsize=11)
    _draw_graph(figure.add_subplot(right[0], label="graph"), skill, colors)
    _draw_durations(figure.add_subplot(right[1], label="durations"), skill, colors)

    branches = skill.info.get("branches")
    figure.suptitle(f"skill '{skill.name}':  K = {model.n_components}"
                    + (f",  {branches} branch{'es' if branches != 1 else ''}" if branches is not None else "")
                    + f",  frames {', '.join(model.frames)},  mean length {model.mean_length} steps "
                      f"({model.mean_length * skill.dt:.2f} s)", fontsize=14)
    save_figure(figure, path)
    return figure


def checked_frame(skill: Skill, frame: str | None) -> tuple[str, int]:
    if frame is None:
        objects = [name for name in skill.frames if name not in RESERVED_FRAMES]
        frame = objects[0] if objects else skill.frames[0]
    if frame not in skill.frames:
        raise UnknownFrame(f"frame '{frame}' is not a frame of skill '{skill.name}' (its frames: {list(skill.frames)})")
    return frame, skill.frames.index(frame)


def _frame_factors(skill: Skill, frame_index: int) -> tuple[np.ndarray, np.ndarray]:
    """Position means ``(K, 3)`` and covariances ``(K, 3, 3)`` of every component's factor in the frame;
    NaN for components without one (possible in composed models)."""
    model = skill.model
    means = np.full((model.n_components, 3), np.nan)
    covariances = np.full((model.n_components, 3, 3), np.nan)
    for k in range(model.n_components):
        slots = np.flatnonzero(model.factor_frames[k] == frame_index)
        if len(slots):
            means[k] = model.factor_means[k, slots[0], :3]
            covariances[k] = model.factor_covariances[k, slots[0], :3, :3]
    return means, covariances


def _draw_projection(axes: Axes, frame: str, local: list[np.ndarray], sequences: list[np.ndarray],
                     means: np.ndarray, covariances: np.ndarray, colors: np.ndarray, plane: tuple[int, int]) -> None:
    i, j = plane
    for points in local:
        axes.plot(points[:, i], points[:, j], color=DEMONSTRATION_COLOR, linewidth=0.6, alpha=0.6, zorder=1)
    if local:
        points = np.concatenate(local)
        axes.scatter(points[:, i], points[:, j], s=7, c=colors[np.concatenate(sequences)], linewidths=0, zorder=2)
    for k in np.flatnonzero(np.isfinite(means[:, 0])):
        block = covariances[k][np.ix_(plane, plane)]
        variances, directions = np.linalg.eigh(block)             # ascending: the major axis is the last
        width, height = 2.0 * np.sqrt(variances[::-1])          # full 1-σ extents along the major, minor axis
        angle = np.degrees(np.arctan2(directions[1, 1], directions[0, 1]))
        center = (means[k, i], means[k, j])
        axes.add_patch(Ellipse(center, width, height, angle=angle, facecolor=(*colors[k, :3], 0.25),
                               edgecolor=colors[k], linewidth=1.8, zorder=3, gid=f"ellipse {k}"))
        axes.text(*center, str(k), ha="center", va="center", fontsize=10, fontweight="bold", color="black",
                  path_effects=OUTLINE, zorder=4)
    axes.plot(0.0, 0.0, marker="+", markersize=14, markeredgewidth=2, color="black", zorder=5)
    axes.annotate(f"'{frame}'", (0.0, 0.0), xytext=(6, -12), textcoords="offset points", fontsize=9)
    axes.set_xlabel(f"{AXIS_NAMES[i]} [m]")
    axes.set_ylabel(f"{AXIS_NAMES[j]} [m]")
    # equal scales: the ellipses keep their true shape and the two views read alike
    axes.set_aspect("equal", adjustable="datalim")
    axes.autoscale_view()
    axes.grid(alpha=0.3)


def _draw_graph(axes: Axes, skill: Skill, colors: np.ndarray) -> None:
    model = skill.model
    column, row = graph_layout.layers(model.trans, model.initial_components)
    positions, adjacent = graph_layout.positions(column, row)
    radius = 0.35
    extent = np.ptp(positions, axis=0)
    fontsize = float(np.clip(100.0 / max(extent[1] + 1.0, extent[0] / graph_layout.GRAPH_ASPECT + 1.0), 6.0, 12.0))
    nodes = []
    for k, center in enumerate(positions):
        node = Circle(center, radius, facecolor=colors[k], edgecolor="black", linewidth=1.0, zorder=3, gid=f"node {k}")
        axes.add_patch(node)
        nodes.append(node)
        axes.text(*center, str(k), ha="center", va="center", fontsize=fontsize, fontweight="bold", zorder=4,
                  path_effects=OUTLINE)
    normalize = Normalize(0.0, 1.0)
    for h, k in zip(*np.nonzero(model.trans)):
        # straight arrows one column ahead; others bend, so that h→k and k→h do not overlap
        bend = 0.0 if adjacent(h, k) else 0.35
        axes.add_patch(FancyArrowPatch(positions[h], positions[k], patchA=nodes[h], patchB=nodes[k],
                                       arrowstyle="-|>", mutation_scale=14, connectionstyle=f"arc3,rad={bend}",
                                       color=TRANSITION_CMAP(normalize(model.trans[h, k])),
                                       linewidth=1.0 + 1.5 * model.trans[h, k], zorder=2))
    for k in model.initial_components:
        start = positions[k] - (2.4 * radius, 0.0)
        axes.add_patch(FancyArrowPatch(start, positions[k], patchB=nodes[k], arrowstyle="-|>", mutation_scale=12,
                                       color="black", linewidth=1.2, zorder=2))
        axes.text(start[0] - 0.05, start[1], f"π={model.init[k]:.2f}", ha="right", va="center",
                  fontsize=0.8 * fontsize)
    for k in model.final_components:
        axes.add_patch(Circle(positions[k], 1.25 * radius, facecolor="none", edgecolor="black", linewidth=1.2,
                              zorder=3, gid=f"final {k}"))
        # above right of the ring: clear of the horizontal arrows in and out of the node
        axes.text(positions[k, 0] + 0.9 * radius, positions[k, 1] + 0.9 * radius, f"ε={model.exit[k]:.2f}",
                  ha="left", va="bottom", fontsize=0.8 * fontsize)
    # room for the initial stubs and the ε labels, which autoscaling does not see
    axes.update_datalim([positions.min(axis=0) - (2.0, 0.8), positions.max(axis=0) + (1.4, 0.8)])
    axes.set_aspect("equal", adjustable="datalim")
    axes.autoscale_view()
    axes.set_axis_off()
    axes.set_title(f"HSMM: {model.n_components} components, {model.n_edges} transitions, "
                   f"{len(model.initial_components)} initial, {len(model.final_components)} final", fontsize=11)
    colorbar = axes.figure.colorbar(ScalarMappable(normalize, TRANSITION_CMAP), ax=axes, shrink=0.6, pad=0.01,
                                    aspect=30)
    colorbar.set_label("transition probability $a_{hk}$")
    ring = {"marker": "o", "linestyle": "none", "markerfacecolor": "white", "markeredgecolor": "black"}
    axes.legend(handles=[Line2D([], [], marker=r"$\rightarrow$", linestyle="none", color="black", markersize=14),
                         (Line2D([], [], markersize=15, **ring), Line2D([], [], markersize=10, **ring))],
                labels=["initial component (π > 0)", "final component (ε > 0)"], loc="upper left",
                bbox_to_anchor=(0.0, 0.0), ncol=2, fontsize=9, frameon=False)


def _draw_durations(axes: Axes, skill: Skill, colors: np.ndarray) -> None:
    """One row per component (0 on top), its pmf drawn above the row's baseline scaled to its own peak: a
    ridgeline, readable and free of colliding labels however many components there are (the peak
    heights, 1/(σ√2π) for all but the shortest durations, would only repeat the widths)."""
    model = skill.model
    # a horizon past every μ + 4σ keeps each pmf's whole support (durations.max_duration)
    horizon = int(np.ceil(np.max(model.duration_mean + 4.0 * model.duration_std))) + 1
    pmf = np.exp(model.duration_log_pmf(horizon))
    durations = np.arange(1, pmf.shape[1] + 1)
    baselines = -np.arange(model.n_components, dtype=float)
    for k in range(model.n_components):
        curve = baselines[k] + 0.9 * pmf[k] / pmf[k].max()
        axes.fill_between(durations, baselines[k], curve, color=colors[k], alpha=0.4, linewidth=0)
        axes.plot(durations, curve, color=colors[k], linewidth=1.4)
    axes.set_yticks(baselines, [str(k) for k in range(model.n_components)],
                    fontsize=float(np.clip(220.0 / model.n_components, 6.0, 10.0)))
    for k, label in enumerate(axes.get_yticklabels()):
        label.set_color(colors[k])
        label.set_fontweight("bold")
    axes.set_xlim(0, durations[-1])
    axes.set_ylim(baselines[-1] - 0.15, 1.0)
    axes.set_xlabel("duration d [steps]")
    axes.set_ylabel("component k")
    seconds = axes.secondary_xaxis("top", functions=(lambda d: d * skill.dt, lambda s: s / skill.dt))
    seconds.set_xlabel("duration [s]")
    axes.grid(axis="x", alpha=0.3)
    axes.set_title("duration pmfs $p_k(d)$, each scaled to its peak", fontsize=11, loc="left")
