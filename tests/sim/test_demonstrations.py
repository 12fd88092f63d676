"""Scripted demonstrations: 50 Hz recordings of robot and objects, reproducible from their seed."""

from __future__ import annotations

import numpy as np

from skillseq.sim.demonstrator import ScriptedDemonstrator, demonstration_seeds, min_jerk_reference, Waypoint


def test_demonstration_is_reproducible_from_its_seed():
    a = ScriptedDemonstrator().demonstrate("grasp", "flat_left", seed=11)
    b = ScriptedDemonstrator().demonstrate("grasp", "flat_left", seed=11)
    c = ScriptedDemonstrator().demonstrate("grasp", "flat_left", seed=12)
    assert a.success and b.success
    np.testing.assert_array_equal(a.robot, b.robot)
    np.testing.assert_array_equal(a.objects["cap"], b.objects["cap"])
    assert a.robot.shape != c.robot.shape or not np.allclose(a.robot, c.robot)


def test_recording_layout():
    rec = ScriptedDemonstrator().demonstrate("pick", "peg", seed=2)
    assert rec.success, rec.reason
    assert rec.dt == 0.02
    T = len(rec.robot)
    assert rec.robot.shape == (T, 8) and rec.objects["cap"].shape == (T, 7) and rec.objects["peg"].shape == (T, 7)
    np.testing.assert_allclose(np.linalg.norm(rec.robot[:, 3:7], axis=1), 1.0, atol=1e-9)
    # the gripper column is the measured opening: open at the start, holding the 22 mm peg at the end
    assert rec.robot[0, 7] > 0.075 and 0.018 < rec.robot[-1, 7] < 0.026
    # the peg is lifted with the hand: it moved with the TCP over the last second
    assert rec.objects["peg"][-1, 2] - rec.objects["peg"][0, 2] > 0.08


def test_speed_variation_changes_duration():
    start = np.array([0.4, 0.0, 0.3, 0.0, 1.0, 0.0, 0.0, 0.08])
    wp = [Waypoint(np.array([0.5, 0.1, 0.2, 0.0, 1.0, 0.0, 0.0]), 0.08, 1.0, 0.2)]
    slow, fast = min_jerk_reference(start, wp, 0.8), min_jerk_reference(start, wp, 1.2)
    assert len(slow) > len(fast)
    np.testing.assert_allclose(slow[-1], fast[-1])


def test_demonstration_seeds_are_stable():
    assert demonstration_seeds(0, 5) == demonstration_seeds(0, 8)[:5]
