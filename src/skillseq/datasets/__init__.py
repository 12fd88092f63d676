"""Small real data sets shipped with skillseq, for tests, tutorials and benchmarks.

* :func:`baxter_valve` — eight kinesthetic demonstrations of a Baxter arm turning a valve wheel, seen
  from two task frames (the handle where it is grasped, the wheel's target angle). Layout, provenance
  and conventions: ``datasets/baxter_valve/README.md``; licence (BSD-3-Clause): its ``LICENSE.txt``.
"""

from __future__ import annotations

import warnings
from importlib import resources

import numpy as np

from skillseq.demonstration import Demonstration
from skillseq.errors import SkillseqWarning

__all__ = ["BAXTER_VALVE_DT", "baxter_valve"]

BAXTER_VALVE_DT = 0.1
"""Nominal sampling period of the Baxter valve demonstrations in seconds (200 samples labelled 0.1 … 20 s)."""


def baxter_valve() -> list[Demonstration]:
    """The eight Baxter valve-turning demonstrations as :class:`~skillseq.Demonstration` objects.

    Each has ``robot (200, 8)`` = ``[x, y, z, qw, qx, qy, qz, gripper]`` in the robot's base frame (metres,
    scalar-first quaternions) and two static frames: ``"valve"`` (the handle's pose where the hand takes
    it, different in every demonstration) and ``"target"`` (the wheel's desired end configuration, the
    same in all eight). ``dt`` is :data:`BAXTER_VALVE_DT`; labels are ``"demo0"`` … ``"demo7"``.

    The recordings hold no gripper signal: the gripper column is the constant 100.0 of the source
    (Baxter's "fully open" reading), kept unchanged; the loader silences the
    :class:`~skillseq.errors.SkillseqWarning` that a 100 "m" opening raises for demonstrations one builds
    oneself (docs/tutorial.md converts it).
    """
    path = resources.files(__package__) / "baxter_valve" / "demos.npz"
    with (resources.as_file(path) as file, np.load(file, allow_pickle=False) as data, warnings.catch_warnings()):
        warnings.filterwarnings("ignore", message=r".*gripper opening", category=SkillseqWarning)
        return [Demonstration(robot=data[f"demo{i}_robot"],
                              objects={"valve": data[f"demo{i}_frame0_pose"], "target": data[f"demo{i}_frame1_pose"]},
                              dt=BAXTER_VALVE_DT, label=f"demo{i}") for i in range(8)]
