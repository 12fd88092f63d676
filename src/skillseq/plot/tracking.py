"""The tracking figure: planned against executed robot states over time, with the skill boundaries.

    plot_tracking(planned, executed, dt=0.02, segments=[("grasp", 0, 90), ("place", 90, 180)])
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from skillseq import validation
from skillseq.errors import InvalidInput
from skillseq.geometry import manifold
from skillseq.plot.style import DPI, EXECUTED_COLOR, FIGURE_SIZE, REFERENCE_COLOR, save_figure

def plot_tracking(planned_states: np.ndarray, executed_states: np.ndarray, dt: float, path: str | Path | None = None,
                  segments: Sequence | None = None, title: str = "") -> Figure:
    """Planned versus executed trajectory over time, per axis, with the skill boundaries.

    Panels: position x, y, z [m] (planned: black, executed: red dashed); position error
    ‖p_exec − p_plan‖ [mm]; orientation error, the rotation angle between the two orientations [deg];
    gripper opening [mm]. Errors compare the first min(T, T') samples. Segments are shaded in
    alternating grey and named at the top.

    Args:
        planned_states: ``(T, 8)`` reference robot states (e.g. the skills' references, concatenated).
        executed_states: ``(T', 8)`` measured robot states at the same instants (usually T' = T).
        dt: sampling period in seconds.
        path: where to save the figure.
        segments: optional ``(name, start, stop)`` per skill (steps, ``stop`` exclusive), or objects with
            ``skill``, ``start`` and ``stop`` attributes such as :class:`skillseq.task.SkillSegment`.
        title: figure title.
    Returns:
        The figure. Axes labels: ``"x"``, ``"y"``, ``"z"``, ``"position error"``, ``"orientation error"``,
        ``"gripper"``.
    Raises:
        InvalidInput: states that are not robot states, a non-positive dt, a segment outside 0..T.
    """
    planned = validation.robot_states(planned_states, "planned_states", ndim=2)
    executed = validation.robot_states(executed_states, "executed_states", ndim=2)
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
    save_figure(figure, path)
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
