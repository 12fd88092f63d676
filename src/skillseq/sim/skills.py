"""The seven skills of the cell and their instances (paper Table I), with the grasp geometry.

Hand frame conventions (TCP site): ``z`` out of the hand between the fingers (the approach
direction), ``y`` the closing axis, ``x = y × z``. A hand orientation is given by its approach and
closing directions, see :func:`hand_orientation`.

Grasps, as TCP poses in the cap frame ``c`` (cap frame: module :mod:`skillseq.sim.scene`):

==============  ==========================  ===================  =====================================
instance        cap state                   approach (in ``c``)  closing axis, TCP position (in ``c``)
==============  ==========================  ===================  =====================================
``top``         standing, anywhere          −z (from above)      x; 12 mm below the top face
``side``        standing at the left edge,  −x (from beyond the  −y; 5 mm above the centre
                yaw 90° (left by translate) edge, horizontal)
``flat_left``   lying, top facing +y        +y (from above)      x; at the centre of mass, 5 mm up
``flat_right``  lying, top facing −y        −y (from above)      x; at the centre of mass, 5 mm up
==============  ==========================  ===================  =====================================

Re-orientation and side grasps need the hand horizontal with its body below the cap's middle, so
they happen only at the platform's left/right edges, the hand hanging beyond them (as in the paper).
A ``flat_left`` cap is turned up by +90° about world x and placed at the right edge; a
``flat_right`` cap by −90° and placed at the left edge. The side grasp closes along −y rather than +y
(the same grasp for the symmetric fingers): with +y, joint 7 rode its upper limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skillseq.errors import SimError
from skillseq.geometry import quaternion
from skillseq.sim.scene import DEFAULT_LAYOUT, CapState, CellLayout

#: Skill name → instance names (branches), in the paper's order.
SKILLS: dict[str, tuple[str, ...]] = {
    "grasp": ("top", "side", "flat_left", "flat_right"),
    "re_orient": ("flat_left", "flat_right"),
    "translate": ("standing",),
    "attach": ("top",),
    "drop": ("side", "flat_left", "flat_right"),
    "pick": ("peg",),
    "insert": ("peg",),
}

#: Task-parameter frames of each skill (paper Table I; "r" robot at the start, "g" global).
FRAMES: dict[str, tuple[str, ...]] = {
    "grasp": ("cap",), "re_orient": ("cap", "r", "g"), "translate": ("cap", "r", "g"),
    "attach": ("cap", "g"), "drop": ("cap", "r", "g"), "pick": ("peg", "r"), "insert": ("peg", "r"),
}

#: The four task sequences: a1, a1', a2, a2' (instances chosen by the cap's state).
TASK_SEQUENCES: dict[str, tuple[tuple[str, str], ...]] = {
    "a1": (("pick", "peg"), ("insert", "peg"), ("grasp", "top"), ("attach", "top")),
    "a1_flat_left": (("pick", "peg"), ("insert", "peg"), ("grasp", "flat_left"), ("re_orient", "flat_left"),
                     ("grasp", "top"), ("attach", "top")),
    "a1_flat_right": (("pick", "peg"), ("insert", "peg"), ("grasp", "flat_right"), ("re_orient", "flat_right"),
                      ("grasp", "top"), ("attach", "top")),
    "a2": (("grasp", "top"), ("translate", "standing"), ("grasp", "side"), ("drop", "side")),
    "a2_flat_left": (("grasp", "flat_left"), ("drop", "flat_left")),
    "a2_flat_right": (("grasp", "flat_right"), ("drop", "flat_right")),
}

EX, EY, EZ = np.eye(3)


def hand_orientation(approach: np.ndarray, closing: np.ndarray) -> np.ndarray:
    """Unit quaternion (4,) of the hand with z along ``approach`` and y along ``closing`` (3,) each
    (``closing`` is orthogonalized against ``approach``)."""
    z = np.asarray(approach, dtype=float) / np.linalg.norm(approach)
    y = np.asarray(closing, dtype=float)
    y = y - np.dot(y, z) * z
    y /= np.linalg.norm(y)
    return quaternion.from_matrix(np.stack([np.cross(y, z), y, z], axis=1))


@dataclass(frozen=True)
class GraspGeometry:
    """A grasp as the TCP pose (7,) in the object frame, and the object's 'up' during approach."""

    tcp_in_object: np.ndarray
    approach_in_object: np.ndarray  # unit (3,): direction the hand moves in to grasp


def cap_com_offset(layout: CellLayout = DEFAULT_LAYOUT) -> float:
    """Distance (m) of the cap's centre of mass from its frame origin along its axis (towards the top).

    Walls (8, height h) and the top plate (thickness t) have equal density, so
    ``z_com = (V_top · (h/2 − t/2)) / (V_walls + V_top)`` with ``V_walls ∝ 8 w s h`` and
    ``V_top ∝ 4·(2a)(2s)·t − overlaps``; 8 mm for the default cap (checked against MuJoCo in tests).
    """
    return 0.008


def grasp_geometry(instance: str, layout: CellLayout = DEFAULT_LAYOUT) -> GraspGeometry:
    """Grasp of the cap for ``instance`` ∈ {'top', 'side', 'flat_left', 'flat_right'} (table above)."""
    com = cap_com_offset(layout)
    if instance == "top":
        q = hand_orientation(-EZ, EX)
        return GraspGeometry(np.concatenate([[0.0, 0.0, layout.cap_height / 2 - 0.012], q]), -EZ)
    if instance == "side":
        q = hand_orientation(-EX, -EY)
        return GraspGeometry(np.concatenate([[0.0, 0.0, 0.005], q]), -EX)
    if instance == "flat_left":   # world up is −y of the cap frame
        q = hand_orientation(EY, EX)
        return GraspGeometry(np.concatenate([[0.0, -0.005, com], q]), EY)
    if instance == "flat_right":  # world up is +y of the cap frame
        q = hand_orientation(-EY, EX)
        return GraspGeometry(np.concatenate([[0.0, 0.005, com], q]), -EY)
    raise SimError(f"grasp instance must be one of {SKILLS['grasp']}, got {instance!r}")


def peg_grasp(layout: CellLayout = DEFAULT_LAYOUT) -> GraspGeometry:
    """Top-down grasp of the peg, 22 mm below its top (peg frame: centre, z along the axis), closing along −y as
    the hand starts (the peg is round: any closing direction holds it; closing along x, a quarter turn from the
    start, took the arm through the alignments of joints 1/3 and 5/7 near the peg, beyond their speed limits)."""
    q = hand_orientation(-EZ, -EY)
    return GraspGeometry(np.concatenate([[0.0, 0.0, layout.peg_height / 2 - 0.022], q]), -EZ)


def cap_state_of_instance(instance: str) -> CapState:
    """The cap state a grasp / re-orient / drop instance starts from (side and top: standing)."""
    return {"flat_left": CapState.FLAT_LEFT, "flat_right": CapState.FLAT_RIGHT}.get(instance, CapState.STANDING)


def edge_place_position(side: str, layout: CellLayout = DEFAULT_LAYOUT) -> np.ndarray:
    """Where a cap is set down standing at the ``side`` ('left' or 'right') edge: cap centre (3,), 30 mm
    in from the edge."""
    y = layout.left_edge_y - 0.03 if side == "left" else layout.right_edge_y + 0.03
    return np.array([layout.platform_center[0], y, layout.platform_top + layout.cap_height / 2])


def reorient_edge(instance: str) -> str:
    """Edge where a re-oriented cap is set down: flat_left → right, flat_right → left."""
    return {"flat_left": "right", "flat_right": "left"}[instance]


def reorient_rotation(instance: str) -> np.ndarray:
    """World rotation (4,) that turns a cap lying in ``instance`` to standing (±90° about x)."""
    from skillseq.sim.scene import rotation_about

    return rotation_about("x", np.pi / 2 if instance == "flat_left" else -np.pi / 2)


def peg_top_in_station(layout: CellLayout = DEFAULT_LAYOUT) -> float:
    """Height (m) of the peg's top once it stands in the station hole."""
    return layout.hole_bottom + layout.peg_height
