"""Success predicates of the skills and tasks, checked on the physical (ground-truth) state.

Each predicate takes the :class:`Cell` after the skill and returns a :class:`Verdict` (truthy on
success) with the reason. Tolerances (m, rad) are module constants.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skillseq.errors import SimError
from skillseq.geometry import quaternion
from skillseq.sim.cell import Cell
from skillseq.sim.perception import classify_cap_state
from skillseq.sim.scene import CapState
from skillseq.sim.skills import SKILLS, peg_top_in_station

LIFT_HEIGHT = 0.04        # m above the surface an object started on, to count as lifted
REST_TOLERANCE = 0.006    # m between the cap's height and its resting height on a surface
EDGE_BAND = 0.06          # m: "at the edge" = centre within this of the edge line
ATTACH_XY = 0.006         # m between cap and peg axes
ATTACH_Z = 0.006          # m between the cap's height and its seated height on the peg
UPRIGHT_COS = 0.95        # cosine of the tilt of an upright cap or peg


@dataclass(frozen=True)
class Verdict:
    """Outcome of a predicate: ``ok`` and a human-readable ``reason``."""

    ok: bool
    reason: str

    def __bool__(self) -> bool:
        return self.ok


def _axis(pose: np.ndarray) -> np.ndarray:
    return quaternion.rotate(pose[3:7], np.array([0.0, 0.0, 1.0]))


def held(cell: Cell, name: str) -> Verdict:
    """Object ``name`` touches both fingers and the gripper is not closed on nothing."""
    left, right = cell.finger_contacts(name)
    width = cell.gripper_width()
    if not (left and right):
        return Verdict(False, f"{name} not between the fingers (contacts left={left}, right={right})")
    if width < 0.005:
        return Verdict(False, f"gripper closed to {width * 1e3:.1f} mm")
    return Verdict(True, f"{name} held at width {width * 1e3:.1f} mm")


def _released(cell: Cell, name: str) -> Verdict | None:
    left, right = cell.finger_contacts(name)
    if left or right:
        return Verdict(False, f"{name} still touches the fingers")
    return None


def grasped_and_lifted(cell: Cell, name: str, start_height: float) -> Verdict:
    """``name`` is held and lifted by ≥ LIFT_HEIGHT above ``start_height`` (its height at the start)."""
    h = held(cell, name)
    if not h:
        return h
    z = cell.object_pose(name)[2]
    if z < start_height + LIFT_HEIGHT:
        return Verdict(False, f"{name} lifted only {100 * (z - start_height):.1f} cm")
    return Verdict(True, f"{name} held and lifted {100 * (z - start_height):.1f} cm")


def cap_standing_on_platform(cell: Cell) -> Verdict:
    """The cap stands (upright, hole down) on the platform, at rest, released."""
    layout = cell.layout
    pose = cell.object_pose("cap")
    if classify_cap_state(pose, threshold=UPRIGHT_COS) != CapState.STANDING:
        return Verdict(False, f"cap not standing (axis {np.round(_axis(pose), 2)})")
    rest = layout.platform_top + layout.cap_height / 2
    if abs(pose[2] - rest) > REST_TOLERANCE:
        return Verdict(False, f"cap at z={pose[2]:.3f}, not resting on the platform (z={rest:.3f})")
    px, py = layout.platform_center
    hx, hy = layout.platform_half
    if abs(pose[0] - px) > hx or abs(pose[1] - py) > hy:
        return Verdict(False, "cap off the platform")
    return _released(cell, "cap") or Verdict(True, "cap standing on the platform")


def cap_standing_at_edge(cell: Cell, side: str) -> Verdict:
    """The cap stands on the platform within EDGE_BAND of its ``side`` ('left'/'right') edge."""
    v = cap_standing_on_platform(cell)
    if not v:
        return v
    y = cell.object_pose("cap")[1]
    edge = cell.layout.left_edge_y if side == "left" else cell.layout.right_edge_y
    if abs(edge - y) > EDGE_BAND:
        return Verdict(False, f"cap {100 * abs(edge - y):.1f} cm from the {side} edge")
    return Verdict(True, f"cap standing at the {side} edge")


def peg_in_station(cell: Cell) -> Verdict:
    """The peg stands upright in the station's hole, resting on its bottom, released."""
    layout = cell.layout
    pose = cell.object_pose("peg")
    sx, sy = layout.station_center
    if max(abs(pose[0] - sx), abs(pose[1] - sy)) > layout.hole_half:
        return Verdict(False, f"peg not in the hole (at {np.round(pose[:2], 3)})")
    if _axis(pose)[2] < UPRIGHT_COS:
        return Verdict(False, "peg tilted")
    seated = layout.hole_bottom + layout.peg_height / 2
    if abs(pose[2] - seated) > 0.005:
        return Verdict(False, f"peg at z={pose[2]:.3f}, not seated (z={seated:.3f})")
    return _released(cell, "peg") or Verdict(True, "peg in the station")


def cap_on_peg(cell: Cell) -> Verdict:
    """The cap sits upright on top of the peg (axes within ATTACH_XY, seated within ATTACH_Z),
    released; the peg is in the station. This is Task-1's goal."""
    v = peg_in_station(cell)
    if not v:
        return v
    cap, peg = cell.object_pose("cap"), cell.object_pose("peg")
    if _axis(cap)[2] < UPRIGHT_COS:
        return Verdict(False, "cap tilted on the peg")
    offset = np.linalg.norm(cap[:2] - peg[:2])
    if offset > ATTACH_XY:
        return Verdict(False, f"cap {1e3 * offset:.1f} mm off the peg axis")
    seated = peg_top_in_station(cell.layout) + cell.layout.cap_top - cell.layout.cap_height / 2
    if abs(cap[2] - seated) > ATTACH_Z:
        return Verdict(False, f"cap at z={cap[2]:.3f}, not seated on the peg (z={seated:.3f})")
    return _released(cell, "cap") or Verdict(True, f"cap on the peg ({1e3 * offset:.1f} mm off axis)")


def cap_in_container(cell: Cell) -> Verdict:
    """The cap lies inside the container (within its inner walls, below their top), released.
    This is Task-2's goal."""
    layout = cell.layout
    pose = cell.object_pose("cap")
    cx, cy = layout.container_center
    inner = layout.container_inner_half
    if max(abs(pose[0] - cx), abs(pose[1] - cy)) > inner:
        return Verdict(False, f"cap not above the container floor (at {np.round(pose[:2], 3)})")
    if pose[2] > layout.container_height:
        return Verdict(False, f"cap at z={pose[2]:.3f}, above the container walls")
    return _released(cell, "cap") or Verdict(True, "cap in the container")


def safe_since(cell: Cell, time: float) -> Verdict:
    """No arm link touched anything, no joint rode its limit and none exceeded its speed limit since simulated
    ``time`` (s) (:mod:`skillseq.sim.safety`); otherwise the first such event, with its time and duration."""
    events = cell.safety.since(time)
    if not events:
        return Verdict(True, "no arm contact, no joint limit, no joint over its speed limit")
    first = events[0]
    more = f" (+{len(events) - 1} more)" if len(events) > 1 else ""
    return Verdict(False, f"{first.what} at t={first.start:.2f} s for {first.duration:.2f} s{more}")


def skill_succeeded(cell: Cell, skill: str, instance: str, start: dict[str, np.ndarray],
                    started_at: float) -> Verdict:
    """Success of ``skill``/``instance`` on the cell's state after it; ``start`` holds the object
    poses {'cap', 'peg'} (7,) at the skill's start, ``started_at`` its simulated start time (s). A skill
    during which the arm touched anything, a joint rode its limit or exceeded its speed limit failed
    (:func:`safe_since`)."""
    if skill not in SKILLS:
        raise SimError(f"unknown skill {skill!r}")
    safe = safe_since(cell, started_at)
    if not safe:
        return safe
    return _skill_outcome(cell, skill, instance, start)


def _skill_outcome(cell: Cell, skill: str, instance: str, start: dict[str, np.ndarray]) -> Verdict:
    if skill == "grasp":
        return grasped_and_lifted(cell, "cap", start["cap"][2])
    if skill == "pick":
        return grasped_and_lifted(cell, "peg", start["peg"][2])
    if skill == "re_orient":
        from skillseq.sim.skills import reorient_edge

        return cap_standing_at_edge(cell, reorient_edge(instance))
    if skill == "translate":
        return cap_standing_at_edge(cell, "left")
    if skill == "attach":
        return cap_on_peg(cell)
    if skill == "drop":
        return cap_in_container(cell)
    if skill == "insert":
        return peg_in_station(cell)
    raise SimError(f"unknown skill {skill!r}")


def task_succeeded(cell: Cell, task: str) -> Verdict:
    """Task-1 ('task1': cap on the peg in the station) or Task-2 ('task2': cap in the container), with no
    arm contact and no joint limit since the cell's reset."""
    if task not in ("task1", "task2"):
        raise SimError(f"task must be 'task1' or 'task2', got {task!r}")
    safe = safe_since(cell, 0.0)
    if not safe:
        return safe
    if task == "task1":
        return cap_on_peg(cell)
    if task == "task2":
        return cap_in_container(cell)
    raise SimError(f"task must be 'task1' or 'task2', got {task!r}")
