"""The wrist force/torque sensor: what a held peg pressed on the station feels, by the peg's equilibrium."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from skillseq.errors import SimError
from skillseq.sim.demonstrator import ScriptedDemonstrator, Waypoint, min_jerk_reference
from skillseq.sim.controller import track
from skillseq.sim.wrist import WristSensor, contact_wrench

GRAVITY = 9.81


def _held_peg():
    """A cell whose hand holds the peg above the station (the scripted pick)."""
    demonstrator = ScriptedDemonstrator()
    assert demonstrator.prepare("insert", "peg", np.random.default_rng(3))
    return demonstrator


def _world_on(cell, body: str) -> np.ndarray:
    """Wrench (6,) on ``body`` from static (world) geoms, torque about the TCP: the contacts summed in the test."""
    m, d = cell.model, cell.data
    target, world = m.body(body).id, 0
    tcp = d.site_xpos[cell.tcp_site]
    total, local = np.zeros(6), np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
        if {b1, b2} != {target, world}:
            continue
        mujoco.mj_contactForce(m, d, i, local)
        f = c.frame.reshape(3, 3).T @ local[:3]      # on geom2
        f = f if b2 == target else -f
        total += np.concatenate([f, np.cross(c.pos - tcp, f)])
    return total


def test_free_hand_feels_nothing_and_a_pressed_peg_its_reaction():
    demonstrator = _held_peg()
    cell = demonstrator.cell
    # in free space the sensor reads the payload's weight only (the hand's own weight is not modelled)
    peg_mass = float(cell.model.body_subtreemass[cell.model.body("peg").id])
    np.testing.assert_allclose(contact_wrench(cell)[:3], [0.0, 0.0, -peg_mass * GRAVITY], atol=0.15)
    # press the peg onto the station's top, 25 mm beside the hole: the reference goes 1 cm below contact
    sx, sy = cell.layout.station_center
    tcp, peg = cell.tcp_pose(), cell.object_pose("peg")
    below = cell.layout.station_top + cell.layout.peg_height / 2 - (peg[2] - tcp[2]) - 0.01
    target = np.concatenate([[sx + 0.025, sy, below], tcp[3:]])
    above = np.concatenate([[sx + 0.025, sy, below + 0.04], tcp[3:]])
    width = cell.gripper_width()
    reference = min_jerk_reference(cell.robot_state(), [Waypoint(above, width, 1.5, 0.2),
                                                        Waypoint(target, width, 1.0, 1.0)])
    track(cell, demonstrator.controller, reference)
    station = _world_on(cell, "peg")
    assert station[2] > 2.0                                   # it does press on the station
    # the peg's equilibrium: fingers on peg + station on peg + weight = 0, so the hand feels station + weight
    weight = np.array([0.0, 0.0, -peg_mass * GRAVITY])
    centre = cell.data.xipos[cell.model.body("peg").id] - cell.data.site_xpos[cell.tcp_site]
    expected = station + np.concatenate([weight, np.cross(centre, weight)])
    sensed = contact_wrench(cell)
    np.testing.assert_allclose(sensed[:3], expected[:3], atol=0.3)
    np.testing.assert_allclose(sensed[3:], expected[3:], atol=0.02)


def test_readings_are_noisy_around_the_wrench_and_tared():
    demonstrator = _held_peg()
    cell = demonstrator.cell
    sensor, rng = WristSensor(force_noise=0.5, torque_noise=0.02), np.random.default_rng(0)
    truth = contact_wrench(cell)
    readings = np.array([sensor.read(cell, rng) for _ in range(2000)])
    np.testing.assert_allclose(readings.mean(axis=0), truth, atol=0.05)
    np.testing.assert_allclose(readings.std(axis=0), [0.5] * 3 + [0.02] * 3, rtol=0.1)
    tared = sensor.read(cell, rng, tare=truth)
    assert np.all(np.abs(tared[:3]) < 2.5)
    with pytest.raises(SimError, match="force_noise"):
        WristSensor(force_noise=-1.0)
