"""Figures of skills, reproductions and executions (layer 8: the only module that imports matplotlib).

    from skillseq.plot import plot_skill, plot_reproduction, plot_tracking
    plot_skill(grasp, demos, path="grasp.png")                  # the paper's Fig. 3, for 3-D data
    plot_reproduction(grasp, grasp.reproduce(state, goal), demos, state=state, path="reproduction.png")
    plot_tracking(planned, executed, dt=0.02, segments=[("grasp", 0, 90), ("place", 90, 180)])

Every function returns a :class:`matplotlib.figure.Figure` built without pyplot: nothing is registered
in pyplot's global figure list, so nothing needs closing. With ``path`` the figure is also saved (PNG
unless the suffix names another format matplotlib writes; parent directories are created). In a
notebook the returned figure displays itself.

Component k has the same colour in every figure (:func:`component_colors`). Axes carry labels
(``Axes.get_label()``) so that scripts and tests can find them, and the component artists carry gids:
see each function's docstring.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib import patheffects
from matplotlib.axes import Axes
from matplotlib.cm import ScalarMappable
from matplotlib.colors import LinearSegmentedColormap, Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Ellipse, FancyArrowPatch, Patch

from skillseq import validation
from skillseq.demonstration import Demonstration
from skillseq.errors import InvalidInput, UnknownFrame
from skillseq.geometry import frames as frame_ops
from skillseq.geometry import manifold
from skillseq.skill import Reproduction, Skill
from skillseq.state import RESERVED_FRAMES, State

#: 1600 × 900 pixels.
FIGURE_SIZE = (16.0, 9.0)
DPI = 100

#: The two planes of positions in :func:`plot_skill`: x–y (from above, for an upright object frame) and x–z.
PROJECTIONS = ((0, 1), (0, 2))
AXIS_NAMES = "xyz"

#: Width / height the graph layout aims at (the graph panel of a 16 × 9 figure).
GRAPH_ASPECT = 1.8
#: Column spacing of the graph, in rows: at least MIN (short arrows stay visible), at most MAX.
MIN_COLUMN_SPACING, MAX_COLUMN_SPACING = 1.6, 6.0
#: Transition arrows shade from light grey (a_hk → 0) to black (a_hk = 1), as in the paper's Fig. 3.
TRANSITION_CMAP = LinearSegmentedColormap.from_list("transition", ["#d0d0d0", "#000000"])

REFERENCE_COLOR = "black"
EXECUTED_COLOR = "tab:red"
DEMONSTRATION_COLOR = "0.45"
OTHER_BRANCH_COLOR = "0.85"

_OUTLINE = [patheffects.withStroke(linewidth=2.5, foreground="white")]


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


# ---------------------------------------------------------------------------------------------------- skill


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
    frame, frame_index = _checked_frame(skill, frame)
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
    _save(figure, path)
    return figure


def _checked_frame(skill: Skill, frame: str | None) -> tuple[str, int]:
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
                  path_effects=_OUTLINE, zorder=4)
    axes.plot(0.0, 0.0, marker="+", markersize=14, markeredgewidth=2, color="black", zorder=5)
    axes.annotate(f"'{frame}'", (0.0, 0.0), xytext=(6, -12), textcoords="offset points", fontsize=9)
    axes.set_xlabel(f"{AXIS_NAMES[i]} [m]")
    axes.set_ylabel(f"{AXIS_NAMES[j]} [m]")
    # equal scales: the ellipses keep their true shape and the two views read alike
    axes.set_aspect("equal", adjustable="datalim")
    axes.autoscale_view()
    axes.grid(alpha=0.3)


def _graph_layout(trans: np.ndarray, initial: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


def _graph_positions(column: np.ndarray, row: np.ndarray) -> tuple[np.ndarray, Callable[[int, int], bool]]:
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


def _draw_graph(axes: Axes, skill: Skill, colors: np.ndarray) -> None:
    model = skill.model
    column, row = _graph_layout(model.trans, model.initial_components)
    positions, adjacent = _graph_positions(column, row)
    radius = 0.35
    extent = np.ptp(positions, axis=0)
    fontsize = float(np.clip(100.0 / max(extent[1] + 1.0, extent[0] / GRAPH_ASPECT + 1.0), 6.0, 12.0))
    nodes = []
    for k, center in enumerate(positions):
        node = Circle(center, radius, facecolor=colors[k], edgecolor="black", linewidth=1.0, zorder=3, gid=f"node {k}")
        axes.add_patch(node)
        nodes.append(node)
        axes.text(*center, str(k), ha="center", va="center", fontsize=fontsize, fontweight="bold", zorder=4,
                  path_effects=_OUTLINE)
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


# ---------------------------------------------------------------------------------------------- reproduction


def plot_reproduction(skill: Skill, reproduction: Reproduction, demonstrations: Sequence[Demonstration] | None = None,
                      frame: str | None = None, path: str | Path | None = None, *,
                      state: State | None = None) -> Figure:
    """The reproduced reference and the Gaussians it tracks, over the demonstrations, in world coordinates.

    Panels over time t = step · dt: position x, y, z [m]; the orientation as the rotation vector that
    takes the reference's final orientation (≈ the goal) to the current one, per axis of that final
    orientation [deg], and its angle [deg]; the gripper opening [mm]. The reference ξ_t is a black
    line; the tracked Gaussian of every segment of s* is a band μ ± σ in its component's colour
    (orientations to first order: Σ transported to the final orientation); the segments are shaded
    and numbered by component. Demonstrations are grey lines, dark for those whose decoded component
    sequence ends where the reproduction ends (its branch), light for the others: as recorded, or — with
    ``state`` — moved into the reproduced situation through ``frame`` (each demonstration seen from the
    frame at its start, then placed at the frame's pose in ``state``), where they should overlay the
    reference.

    Args:
        skill: the skill that made ``reproduction`` (for dt and colours).
        reproduction: from :meth:`Skill.reproduce`.
        demonstrations: optional, drawn in grey.
        frame: one of ``skill.frames`` to move the demonstrations through (default: the first object
            frame); used with ``state`` only.
        path: where to save the figure.
        state: the state the reproduction started from.
    Returns:
        The figure. Axes labels: ``"x"``, ``"y"``, ``"z"``, ``"rx"``, ``"ry"``, ``"rz"``, ``"angle"``,
        ``"gripper"``.
    Raises:
        UnknownFrame: ``frame`` is not a frame of the skill, or ``state`` / a demonstration lacks it.
        InvalidInput: ``frame`` without ``state``; a reproduction whose components are not the skill's.
    """
    if frame is not None and state is None:
        raise InvalidInput(f"frame='{frame}': moving the demonstrations through a frame needs the state the "
                           "reproduction started from (state=...)")
    frame, _ = _checked_frame(skill, frame)
    components = np.asarray(reproduction.components)
    if components.max() >= skill.model.n_components:
        raise InvalidInput(f"reproduction: uses component {components.max()}, but skill '{skill.name}' has only "
                           f"{skill.model.n_components}")
    colors = component_colors(skill.model.n_components)
    final = reproduction.poses[-1]
    demonstrations = list(demonstrations or [])
    if state is not None:
        frame_pose = state.frame_poses([frame])[frame]
        demo_states = [frame_ops.to_world(frame_pose, frame_ops.to_local(demo.frame_pose(frame, 0), demo.robot))
                       for demo in demonstrations]
    else:
        demo_states = [demo.robot for demo in demonstrations]

    figure = Figure(figsize=FIGURE_SIZE, dpi=DPI, layout="constrained")
    grid = figure.add_gridspec(3, 6)
    panels = {}
    for column, name in enumerate(("x", "y", "z")):
        panels[name] = figure.add_subplot(grid[0, 2 * column:2 * column + 2], label=name)
        panels["r" + name] = figure.add_subplot(grid[1, 2 * column:2 * column + 2], label="r" + name)
    panels["angle"] = figure.add_subplot(grid[2, :3], label="angle")
    panels["gripper"] = figure.add_subplot(grid[2, 3:], label="gripper")

    reference = _panel_values(reproduction.poses, final)
    means = _panel_values(reproduction.means, final)
    sigmas = _panel_sigmas(reproduction.means, reproduction.covariances, final)
    time = np.arange(len(reproduction.poses)) * skill.dt
    demo_values = [_panel_values(robot, final) for robot in demo_states]
    # demonstrations of the branch the reproduction took (same final component) stand out from the others
    same_branch = [skill.decode(demo)[-1] == components[-1] for demo in demonstrations]
    for name, axes in panels.items():
        for demo, values, emphasized in zip(demonstrations, demo_values, same_branch):
            axes.plot(np.arange(len(values[name])) * demo.dt, values[name], linewidth=0.8, zorder=1,
                      color=DEMONSTRATION_COLOR if emphasized else OTHER_BRANCH_COLOR)
        for component, start, stop in reproduction.segments:
            axes.axvspan(start * skill.dt, stop * skill.dt, color=colors[component], alpha=0.08, linewidth=0, zorder=0)
            if name in sigmas:
                axes.fill_between(time[start:stop], means[name][start:stop] - sigmas[name][start:stop],
                                  means[name][start:stop] + sigmas[name][start:stop], color=colors[component],
                                  alpha=0.35, linewidth=0, zorder=2)
            axes.plot(time[start:stop], means[name][start:stop], color=colors[component], linewidth=1.2,
                      linestyle="--", zorder=3)
        axes.plot(time, reference[name], color=REFERENCE_COLOR, linewidth=2.0, zorder=4)
        axes.set_ylabel(_PANEL_LABELS[name])
        axes.grid(alpha=0.3)
    for name in ("x", "y", "z"):
        _number_segments(panels[name], reproduction.segments, skill.dt)
    for name in ("angle", "gripper"):
        panels[name].set_xlabel("time [s]")

    handles = [Line2D([], [], color=REFERENCE_COLOR, linewidth=2.0, label="reference (LQT)"),
               Patch(facecolor="0.5", alpha=0.5, label="tracked Gaussian μ ± σ (component colour)")]
    if demonstrations:
        where = f"moved to this situation through '{frame}'" if state is not None else "as recorded"
        handles.append(Line2D([], [], color=DEMONSTRATION_COLOR,
                              label=f"{sum(same_branch)} demonstrations ending in component {components[-1]}, {where}"))
        if not all(same_branch):
            handles.append(Line2D([], [], color=OTHER_BRANCH_COLOR,
                                  label=f"{len(same_branch) - sum(same_branch)} ending elsewhere"))
    figure.legend(handles=handles, loc="outside lower center", ncol=len(handles), frameon=False, fontsize=10)
    route = [str(component) for component, _, _ in reproduction.segments]
    if len(route) > 14:                      # keep the title on one line
        route = route[:6] + ["…"] + route[-6:]
    route = " → ".join(route)
    figure.suptitle(f"reproduction of '{skill.name}':  T = {len(time)} steps ({len(time) * skill.dt:.2f} s),  "
                    f"components {route},  log-likelihood {reproduction.log_likelihood:.1f}", fontsize=14)
    _save(figure, path)
    return figure


_PANEL_LABELS = {"x": "x [m]", "y": "y [m]", "z": "z [m]", "rx": "rotation x [deg]", "ry": "rotation y [deg]",
                 "rz": "rotation z [deg]", "angle": "angle to final orientation [deg]", "gripper": "gripper [mm]"}


def _panel_values(states: np.ndarray, final: np.ndarray) -> dict[str, np.ndarray]:
    """Per-panel curves of robot states ``(T, 8)``; rotations are taken from the orientation of ``final``."""
    # 2 Log(q_final* ⊗ q): the rotation vector from the final orientation, in its axes (S³ tangents are half
    # angles, hence the 2); its norm is the angle, ≤ 180°
    rotation = 2.0 * manifold.log(final[:7], states[:, :7])[:, 3:6]
    angle = np.degrees(np.linalg.norm(rotation, axis=1))
    rotation = np.degrees(_continuous(rotation))
    return {"x": states[:, 0], "y": states[:, 1], "z": states[:, 2], "rx": rotation[:, 0], "ry": rotation[:, 1],
            "rz": rotation[:, 2], "angle": angle, "gripper": 1e3 * states[:, 7]}


def _continuous(rotation_vectors: np.ndarray) -> np.ndarray:
    """Rotation vectors ``(T, 3)`` (radians, angle ≤ π) made continuous over time.

    Near an angle of π the axis of the shortest rotation flips, and the curve would jump between ±π·axis.
    ``r`` and ``r − 2π r/‖r‖`` are the same rotation; each step keeps whichever is nearest its predecessor.
    """
    result = rotation_vectors.copy()
    for t in range(1, len(result)):
        angle = np.linalg.norm(result[t])
        if angle > 1e-9:
            candidates = result[t] + np.outer((-2.0 * np.pi, 0.0, 2.0 * np.pi), result[t] / angle)
            result[t] = candidates[np.argmin(np.linalg.norm(candidates - result[t - 1], axis=1))]
    return result


def _panel_sigmas(means: np.ndarray, covariances: np.ndarray, final: np.ndarray) -> dict[str, np.ndarray]:
    """Standard deviations of the per-axis panels (no band for the angle, a norm)."""
    # Σ lives in the tangent space at μ; transported to the final state it is, to first order, the
    # covariance of the rotation vector from the final orientation
    transport = manifold.transport(means, np.broadcast_to(final, means.shape))
    moved = transport @ covariances @ np.swapaxes(transport, -1, -2)
    std = np.sqrt(np.diagonal(moved, axis1=-2, axis2=-1))
    rotation = np.degrees(2.0 * std[:, 3:6])
    return {"x": std[:, 0], "y": std[:, 1], "z": std[:, 2], "rx": rotation[:, 0], "ry": rotation[:, 1],
            "rz": rotation[:, 2], "gripper": 1e3 * std[:, 6]}


def _number_segments(axes: Axes, segments: Sequence, dt: float) -> None:
    for component, start, stop in segments:
        axes.text(0.5 * (start + stop) * dt, 1.0, str(component), transform=axes.get_xaxis_transform(), ha="center",
                  va="bottom", fontsize=9, fontweight="bold")


# -------------------------------------------------------------------------------------------------- tracking


def plot_tracking(planned_poses: np.ndarray, executed_poses: np.ndarray, dt: float, path: str | Path | None = None,
                  segments: Sequence | None = None, title: str = "") -> Figure:
    """Planned versus executed trajectory over time, per axis, with the skill boundaries.

    Panels: position x, y, z [m] (planned: black, executed: red dashed); position error
    ‖p_exec − p_plan‖ [mm]; orientation error, the rotation angle between the two orientations [deg];
    gripper opening [mm]. Errors compare the first min(T, T') samples. Segments are shaded in
    alternating grey and named at the top.

    Args:
        planned_poses: ``(T, 8)`` reference robot states (e.g. the skills' references, concatenated).
        executed_poses: ``(T', 8)`` measured robot states at the same instants (usually T' = T).
        dt: sampling period in seconds.
        path: where to save the figure.
        segments: optional ``(name, start, stop)`` per skill (steps, ``stop`` exclusive), or objects with
            ``skill``, ``start`` and ``stop`` attributes such as :class:`skillseq.task.SkillSegment`.
        title: figure title.
    Returns:
        The figure. Axes labels: ``"x"``, ``"y"``, ``"z"``, ``"position error"``, ``"orientation error"``,
        ``"gripper"``.
    Raises:
        InvalidInput: poses that are not robot states, a non-positive dt, a segment outside 0..T.
    """
    planned = validation.robot_states(planned_poses, "planned_poses", ndim=2)
    executed = validation.robot_states(executed_poses, "executed_poses", ndim=2)
    if not (np.isfinite(dt) and dt > 0):
        raise InvalidInput(f"dt: must be a positive number of seconds, got {dt}")
    boundaries = _checked_segments(segments, max(len(planned), len(executed)))
    common = min(len(planned), len(executed))

    figure = Figure(figsize=FIGURE_SIZE, dpi=DPI, layout="constrained")
    grid = figure.add_gridspec(2, 3)
    names = ("x", "y", "z", "position error", "orientation error", "gripper")
    panels = {name: figure.add_subplot(grid[index // 3, index % 3], label=name) for index, name in enumerate(names)}
    planned_time, executed_time = np.arange(len(planned)) * dt, np.arange(len(executed)) * dt
    for axis, name in enumerate(("x", "y", "z")):
        panels[name].plot(planned_time, planned[:, axis], color=REFERENCE_COLOR, linewidth=1.8, label="planned")
        panels[name].plot(executed_time, executed[:, axis], color=EXECUTED_COLOR, linewidth=1.4, linestyle="--",
                          label="executed")
        panels[name].set_ylabel(f"{name} [m]")
    panels["gripper"].plot(planned_time, 1e3 * planned[:, 7], color=REFERENCE_COLOR, linewidth=1.8)
    panels["gripper"].plot(executed_time, 1e3 * executed[:, 7], color=EXECUTED_COLOR, linewidth=1.4, linestyle="--")
    panels["gripper"].set_ylabel("gripper [mm]")
    position_error = 1e3 * np.linalg.norm(executed[:common, :3] - planned[:common, :3], axis=1)
    orientation_error = np.degrees(manifold.orientation_angle(executed[:common, :7], planned[:common, :7]))
    errors = (("position error", position_error, "mm"), ("orientation error", orientation_error, "deg"))
    for name, error, unit in errors:
        panels[name].plot(planned_time[:common], error, color=EXECUTED_COLOR, linewidth=1.4)
        panels[name].set_ylabel(f"{name} [{unit}]")
        panels[name].set_title(f"max {error.max():.2f} {unit}, mean {error.mean():.2f} {unit}", fontsize=10)
        panels[name].set_ylim(bottom=0)
    for index, (name, axes) in enumerate(panels.items()):
        for number, (skill, start, stop) in enumerate(boundaries):
            axes.axvspan(start * dt, stop * dt, color="0.5", alpha=0.12 if number % 2 else 0.04, linewidth=0)
            if start > 0:
                axes.axvline(start * dt, color="0.3", linewidth=0.8, linestyle=":")
            if index < 3:
                axes.text(0.5 * (start + stop) * dt, 1.0, skill, transform=axes.get_xaxis_transform(), ha="center",
                          va="bottom", fontsize=10)
        axes.grid(alpha=0.3)
        if index >= 3:
            axes.set_xlabel("time [s]")
    panels["x"].legend(loc="best", fontsize=9)
    if title:
        figure.suptitle(title, fontsize=14)
    _save(figure, path)
    return figure


def _checked_segments(segments: Sequence | None, horizon: int) -> list[tuple[str, int, int]]:
    checked = []
    for index, segment in enumerate(segments or []):
        if hasattr(segment, "skill"):
            segment = (segment.skill, segment.start, segment.stop)
        try:
            name, start, stop = segment
            start, stop = int(start), int(stop)
        except (TypeError, ValueError):
            raise InvalidInput(f"segments[{index}]: expected (name, start, stop), got {segment!r}") from None
        if not 0 <= start < stop <= horizon:
            raise InvalidInput(f"segments[{index}]: steps {start}..{stop} are not within 0..{horizon}")
        checked.append((str(name), start, stop))
    return checked


def _save(figure: Figure, path: str | Path | None) -> None:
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
