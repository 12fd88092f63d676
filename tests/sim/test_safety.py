"""The cell watches what a real Panda would stop on: an arm link touching anything, a joint on its limit or over
its speed limit."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from skillseq.sim import predicates, scene
from skillseq.sim.cell import Cell
from skillseq.sim.controller import ImpedanceController, track
from skillseq.sim.safety import ARM_LINKS, LIMIT_MARGIN

# found by sampling joint configurations: link 5 (the forearm) lies on the floor, hand and fingers clear
FOREARM_ON_FLOOR = np.array([-1.104, 1.642, -0.397, -2.862, 1.456, 1.159, -0.577])


@pytest.fixture
def cell() -> Cell:
    cell = Cell()
    cell.reset(scene.sample_initial_state(np.random.default_rng(0)))
    return cell


def pose_arm(cell: Cell, q: np.ndarray) -> None:
    cell.data.qpos[cell.arm_qpos] = q
    mujoco.mj_forward(cell.model, cell.data)


def test_every_arm_link_has_collision_geometry_that_ignores_the_other_links():
    m = Cell().model
    for link in ARM_LINKS:
        geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == m.body(link).id and m.geom_contype[g]]
        assert geoms, f"{link} has no colliding geom"
        for g in geoms:
            assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH
            assert (m.geom_contype[g] & m.geom_conaffinity[g]) == 0      # links never collide with links
            assert (m.geom_conaffinity[g] & m.geom_contype[m.geom("floor").id]) != 0   # but with the cell


def test_holding_still_in_the_start_pose_is_safe(cell):
    controller = ImpedanceController(cell)
    track(cell, controller, np.repeat(cell.robot_state()[None], 10, axis=0))
    assert cell.safety.events == {}
    assert predicates.safe_since(cell, 0.0)


def test_a_link_on_the_floor_is_named(cell):
    pose_arm(cell, FOREARM_ON_FLOOR)
    m, d = cell.model, cell.data
    floor = m.geom("floor").id
    link5 = [g for g in range(m.ngeom) if m.geom_bodyid[g] == m.body("link5").id and m.geom_contype[g]]
    # independent of the contact list: MuJoCo's signed distance between the hulls and the floor
    assert min(mujoco.mj_geomDistance(m, d, g, floor, 0.05, None) for g in link5) <= 0.0
    cell.safety.step()
    assert list(cell.safety.events) == ["link5 touches floor"]
    verdict = predicates.safe_since(cell, 0.0)
    assert not verdict and verdict.reason.startswith("link5 touches floor at t=")


def test_a_joint_on_its_limit_is_named(cell):
    m = cell.model
    q = cell.data.qpos[cell.arm_qpos].copy()
    high = m.jnt_range[m.joint("joint7").id, 1]
    q[6] = high - LIMIT_MARGIN / 2
    pose_arm(cell, q)
    cell.safety.step()
    assert "joint7 on its limit" in cell.safety.events
    q[6] = high - 2 * LIMIT_MARGIN
    pose_arm(cell, q)
    cell.safety.clear()
    cell.safety.step()
    assert cell.safety.events == {}


# the Panda's joint velocity limits, rad/s, joints 1-7 (Franka Emika's datasheet), written here independently
PANDA_JOINT_SPEED = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])


def test_joint_speeds_are_measured_against_the_pandas_limits(cell):
    m, d = cell.model, cell.data
    dof = [m.jnt_dofadr[m.joint(f"joint{i}").id] for i in range(1, 8)]
    d.qvel[dof] = 0.9 * PANDA_JOINT_SPEED                  # fast, but within every limit
    cell.safety.step()
    assert cell.safety.over_speed_seconds == 0.0
    np.testing.assert_allclose(cell.safety.peak_joint_speed, 0.9 * PANDA_JOINT_SPEED)
    d.qvel[dof] = 0.0
    d.qvel[dof[6]] = -3.0                                  # joint 7 backwards past its 2.61 rad/s
    cell.safety.step()
    cell.safety.step()
    assert cell.safety.over_speed_seconds == pytest.approx(2 * m.opt.timestep)
    assert cell.safety.peak_speed_ratio == pytest.approx(3.0 / 2.61)
    assert list(cell.safety.events) == ["joint7 over its speed limit"]   # an event that fails the skill
    assert cell.safety.events["joint7 over its speed limit"].duration == pytest.approx(2 * m.opt.timestep)
    verdict = predicates.safe_since(cell, 0.0)
    assert not verdict and "joint7 over its speed limit" in verdict.reason
    cell.safety.clear()
    assert cell.safety.over_speed_seconds == 0.0 and cell.safety.peak_speed_ratio == 0.0


def test_holding_still_stays_far_below_the_joint_speed_limits(cell):
    controller = ImpedanceController(cell)
    track(cell, controller, np.repeat(cell.robot_state()[None], 10, axis=0))
    assert cell.safety.over_speed_seconds == 0.0
    assert cell.safety.peak_speed_ratio < 0.05


def test_predicates_fail_a_skill_and_the_task_with_the_cause(cell):
    start = {name: cell.object_pose(name) for name in ("cap", "peg")}
    pose_arm(cell, FOREARM_ON_FLOOR)
    cell.safety.step()
    verdict = predicates.skill_succeeded(cell, "insert", "peg", start, started_at=0.0)
    assert not verdict and "link5 touches floor" in verdict.reason
    assert "link5 touches floor" in predicates.task_succeeded(cell, "task1").reason
    # an event that ended before a skill started does not fail that skill
    cell.data.time = 5.0
    later = predicates.skill_succeeded(cell, "insert", "peg", start, started_at=1.0)
    assert "link5" not in later.reason
