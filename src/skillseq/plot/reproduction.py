"""The reproduction figure: the LQT reference and the Gaussians it tracks, over the demonstrations, in time.

    plot_reproduction(grasp, grasp.reproduce(state, goal), demos, state=state, path="reproduction.png")
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from skillseq.demonstration import Demonstration
from skillseq.errors import InvalidInput
from skillseq.geometry import frames as frame_ops
from skillseq.geometry import manifold
from skillseq.plot.skill_figure import checked_frame
from skillseq.plot.style import (DEMONSTRATION_COLOR, DPI, FIGURE_SIZE, OTHER_BRANCH_COLOR, REFERENCE_COLOR,
                                 component_colors, save_figure)
from skillseq.skill import Reproduction, Skill
from skillseq.state import State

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
    frame, _ = checked_frame(skill, frame)
    components = np.asarray(reproduction.components)
    if components.max() >= skill.model.n_components:
        raise InvalidInput(f"reproduction: uses component {components.max()}, but skill '{skill.name}' has only "
                           f"{skill.model.n_components}")
    colors = component_colors(skill.model.n_components)
    final = reproduction.states[-1]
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

    reference = _panel_values(reproduction.states, final)
    means = _panel_values(reproduction.means, final)
    sigmas = _panel_sigmas(reproduction.means, reproduction.covariances, final)
    time = np.arange(len(reproduction.states)) * skill.dt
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
    save_figure(figure, path)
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
