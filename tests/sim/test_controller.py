"""The impedance controller: accurate at rest and along demonstration-speed trajectories."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from skillseq.geometry import quaternion
from skillseq.sim import scene
from skillseq.sim.cell import Cell
from skillseq.sim.controller import ImpedanceController, ImpedanceGains, gripper_target, rotation_vector, slerp, track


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


def test_a_time_scaled_reference_takes_its_durations_and_records_every_sample():
    cell = _cell()
    controller = ImpedanceController(cell)
    start = cell.robot_state()
    goal = start.copy()
    goal[:3] += [0.05, 0.0, 0.0]
    reference = _min_jerk(start, goal, 26)
    durations = np.linspace(0.02, 0.06, 25)
    began = cell.time
    log = track(cell, controller, reference, durations=durations)
    assert cell.time - began == pytest.approx(durations.sum(), abs=1e-9)
    assert log.robot.shape == (26, 8) and log.errors[-1] < 0.01


def test_torque_commands_change_at_most_1000_nm_per_second():
    """A 5 cm step of the target: the commanded torque beyond gravity and Coriolis (τ − c) ramps."""
    cell = _cell()
    controller = ImpedanceController(cell)
    target = cell.robot_state()
    target[:3] += [0.05, 0.05, -0.05]
    commanded = []

    def record(c: Cell) -> None:
        commanded.append(c.data.ctrl[:7] - c.data.qfrc_bias[:7])

    track(cell, controller, np.repeat(target[None], 10, axis=0), hook=record)
    steps = np.abs(np.diff(np.array(commanded), axis=0))
    # per 1 ms step at most 1 N·m, up to the bias forces' own change over a step (the hook sees c after it)
    assert steps.max() < 1.0 + 0.05
    assert steps.max() > 0.9                          # the step is large enough for the limit to act


def test_a_joint_faster_than_its_margin_is_braked_by_its_own_inertia():
    cell = _cell()
    m, d = cell.model, cell.data
    pose = cell.tcp_pose()
    free = ImpedanceController(cell, ImpedanceGains(speed_damping=0.0))
    braked = ImpedanceController(cell, ImpedanceGains(speed_margin=0.7, speed_damping=50.0))
    d.qvel[6] = 2.5                                   # joint 7 (limit 2.61 rad/s): 0.673 rad/s over 0.7 × 2.61
    d.qvel[0] = 1.0                                   # joint 1 below its margin: not braked
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    expected = 50.0 * full[6, 6] * (2.5 - 0.7 * 2.61)
    jacobian = np.zeros((6, m.nv))
    mujoco.mj_jacSite(m, d, jacobian[:3], jacobian[3:], cell.tcp_site)
    twist = jacobian @ d.qvel                         # moving as desired: no impedance torque to clip
    difference = free.torques(pose, twist) - braked.torques(pose, twist)
    unclipped = np.abs(free.torques(pose, twist)) < 12.0 - expected
    assert unclipped[6]
    assert difference[6] == pytest.approx(expected, rel=1e-9)
    np.testing.assert_allclose(difference[:6], 0.0, atol=1e-12)
