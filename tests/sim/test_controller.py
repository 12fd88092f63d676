"""The impedance controller: accurate at rest and along demonstration-speed trajectories."""

from __future__ import annotations

import numpy as np

from skillseq.geometry import quaternion
from skillseq.sim import scene
from skillseq.sim.cell import Cell
from skillseq.sim.controller import ImpedanceController, gripper_target, rotation_vector, slerp, track


def _cell() -> Cell:
    cell = Cell()
    cell.reset(scene.sample_initial_state(np.random.default_rng(3), cap_state="standing"))
    return cell


def _min_jerk(start: np.ndarray, goal: np.ndarray, n: int) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)[:, None]
    s = 10 * s**3 - 15 * s**4 + 6 * s**5
    out = start + s * (goal - start)
    out[:, 3:7] = np.array([slerp(start[3:7], goal[3:7], float(v)) for v in s[:, 0]])
    return out


def test_holds_pose_at_rest_within_5mm():
    cell = _cell()
    controller = ImpedanceController(cell)
    target = cell.robot_state()
    target[:3] += [0.02, -0.03, -0.05]  # a nearby target: converge, then hold
    log = track(cell, controller, np.repeat(target[None], 75, axis=0))
    assert log.errors[-25:].max() < 0.005


def test_tracks_demonstration_speed_trajectory_within_2cm():
    """A 30 cm move in 1.4 s (peak ≈ 0.4 m/s, faster than the demonstrations) with a 90° turn."""
    cell = _cell()
    controller = ImpedanceController(cell)
    start = cell.robot_state()
    goal = start.copy()
    goal[:3] += [0.05, 0.2, -0.2]
    goal[3:7] = quaternion.multiply(scene.rotation_about("z", np.pi / 2), start[3:7])
    reference = np.vstack([_min_jerk(start, goal, 70), np.repeat(goal[None], 20, axis=0)])
    log = track(cell, controller, reference)
    assert log.errors.max() < 0.02
    assert log.errors[-1] < 0.005
    angle = np.linalg.norm(rotation_vector(log.robot[-1, 3:7], goal[3:7]))
    assert angle < np.deg2rad(2.0)


def test_gripper_target_squeezes_only_when_grasping():
    assert gripper_target(0.08) == 0.08
    assert gripper_target(0.048) < 0.048
    assert gripper_target(0.0) == 0.0


def test_rotation_vector_matches_geometry():
    q0 = quaternion.normalize(np.array([0.9, 0.1, -0.2, 0.3]))
    r = np.array([0.1, -0.4, 0.2])
    half = np.linalg.norm(r) / 2
    q1 = quaternion.multiply(np.concatenate([[np.cos(half)], np.sin(half) * r / np.linalg.norm(r)]), q0)
    np.testing.assert_allclose(rotation_vector(q0, q1), r, atol=1e-9)
