"""Perception: seeded noise with the documented RMS errors; the cap inspection."""

from __future__ import annotations

import numpy as np
import pytest

from skillseq.geometry import quaternion
from skillseq.sim import scene
from skillseq.sim.cell import Cell
from skillseq.sim.controller import rotation_vector
from skillseq.sim.perception import Perception, classify_cap_state


@pytest.fixture(scope="module")
def cell() -> Cell:
    c = Cell()
    c.reset(scene.sample_initial_state(np.random.default_rng(0), cap_state="flat_left", defective=True))
    return c


def test_noise_has_documented_rms(cell):
    perception = Perception(cell, seed=1)
    true = cell.object_pose("cap")
    readings = np.array([perception.perturb(true) for _ in range(2000)])
    position_rms = np.sqrt(np.mean(np.sum((readings[:, :3] - true[:3]) ** 2, axis=1)))
    angles = np.linalg.norm(rotation_vector(np.broadcast_to(true[3:], (2000, 4)), readings[:, 3:]), axis=1)
    assert position_rms == pytest.approx(0.01, rel=0.08)
    assert np.sqrt(np.mean(angles**2)) == pytest.approx(np.deg2rad(3.0), rel=0.08)
    np.testing.assert_allclose(np.linalg.norm(readings[:, 3:], axis=1), 1.0)


def test_noise_is_seeded(cell):
    a = Perception(cell, seed=5).object_poses()
    b = Perception(cell, seed=5).object_poses()
    c = Perception(cell, seed=6).object_poses()
    np.testing.assert_array_equal(a["cap"], b["cap"])
    assert not np.allclose(a["cap"], c["cap"])


def test_inspection_reports_state_and_defect(cell):
    report = Perception(cell, seed=0).inspect_cap()
    assert report.cap_state == scene.CapState.FLAT_LEFT and report.defective


@pytest.mark.parametrize("state", list(scene.CapState))
def test_classifier_recognizes_every_state(state):
    q = scene.cap_orientation(state, yaw=0.4)
    assert classify_cap_state(np.concatenate([[0.5, 0, 0.1], q])) == state


def test_classifier_rejects_upside_down():
    q = quaternion.multiply(scene.rotation_about("x", np.pi), [1.0, 0, 0, 0])
    assert classify_cap_state(np.concatenate([[0.5, 0, 0.1], q])) is None
