"""Perception: a persistent error per placement plus an independent per-observation error, each with the
documented RMS (checked from the readings with formulas written here), seeded; the cap inspection works
on an observed pose."""

from __future__ import annotations

import numpy as np
import pytest

from skillseq.errors import InvalidInput
from skillseq.geometry import quaternion
from skillseq.sim import scene
from skillseq.sim.cell import Cell
from skillseq.sim.perception import Perception, PerceptionNoise, classify_cap_state

N = 2000
"""Observations or placements per statistic: the RMS of a 3-D Gaussian error estimated from N draws has a
relative standard deviation of about 1/sqrt(6 N) = 0.9 %, so 5 % is more than five of them."""


@pytest.fixture
def cell() -> Cell:
    c = Cell()
    c.reset(scene.sample_initial_state(np.random.default_rng(0), cap_state="flat_left", defective=True))
    return c


def angle(q_true: np.ndarray, q_read: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) between unit quaternions ``(..., 4)``: 2 arccos |⟨q, q̂⟩|."""
    return 2.0 * np.arccos(np.clip(np.abs(np.sum(q_true * q_read, axis=-1)), 0.0, 1.0))


def rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(values**2)))


def move_cap(cell: Cell, step: np.ndarray) -> None:
    a = cell.object_qpos["cap"]
    cell.data.qpos[a:a + 3] += step


def test_per_observation_error_has_the_documented_rms_and_is_independent(cell):
    perception = Perception(cell, seed=1, noise=PerceptionNoise.per_observation(0.01, np.deg2rad(3.0)))
    true = cell.object_pose("cap")
    readings = np.array([perception.observe_pose("cap") for _ in range(N)])
    errors = readings[:, :3] - true[:3]
    assert rms(np.linalg.norm(errors, axis=1)) == pytest.approx(0.01, rel=0.05)
    assert rms(angle(true[3:], readings[:, 3:])) == pytest.approx(np.deg2rad(3.0), rel=0.05)
    np.testing.assert_allclose(np.linalg.norm(readings[:, 3:], axis=1), 1.0)
    # independent: consecutive errors uncorrelated (|r| below 4 standard errors 1/sqrt(N)), no common offset
    for axis in range(3):
        r = np.corrcoef(errors[:-1, axis], errors[1:, axis])[0, 1]
        assert abs(r) < 4 / np.sqrt(N)
    assert np.linalg.norm(errors.mean(axis=0)) < 4 * 0.01 / np.sqrt(N)


def test_persistent_error_is_the_same_for_every_observation_of_a_static_object(cell):
    perception = Perception(cell, seed=2, noise=PerceptionNoise(position=0.0, orientation=0.0))
    true = cell.object_pose("cap")
    readings = np.array([perception.observe_pose("cap") for _ in range(50)])
    np.testing.assert_array_equal(readings, np.broadcast_to(readings[0], readings.shape))
    assert 0 < np.linalg.norm(readings[0, :3] - true[:3]) < 0.02
    assert angle(true[3:], readings[0, 3:]) > 0


def test_persistent_error_has_the_documented_rms_over_placements(cell):
    perception = Perception(cell, seed=3, noise=PerceptionNoise(position=0.0, orientation=0.0))
    errors, angles = [], []
    for i in range(N):
        move_cap(cell, np.array([0.01 if i % 2 else -0.01, 0.0, 0.0]))      # 1 cm: a new placement each time
        true = cell.object_pose("cap")
        reading = perception.observe_pose("cap")
        errors.append(reading[:3] - true[:3])
        angles.append(angle(true[3:], reading[3:]))
    errors = np.array(errors)
    assert rms(np.linalg.norm(errors, axis=1)) == pytest.approx(0.003, rel=0.05)
    assert rms(np.array(angles)) == pytest.approx(np.deg2rad(1.0), rel=0.05)
    for axis in range(3):                                                  # drawn anew, not carried over
        assert abs(np.corrcoef(errors[:-1, axis], errors[1:, axis])[0, 1]) < 4 / np.sqrt(N)


def test_persistent_error_is_redrawn_when_the_object_has_moved_only(cell):
    noise = PerceptionNoise(position=0.0, orientation=0.0)
    perception = Perception(cell, seed=4, noise=noise)
    def error() -> np.ndarray:
        return perception.observe_pose("cap")[:3] - cell.object_pose("cap")[:3]

    first = error()
    move_cap(cell, np.array([0.002, 0.0, 0.0]))                          # nudged, below moved_distance
    np.testing.assert_allclose(error(), first, atol=1e-12)
    move_cap(cell, np.array([0.0, 0.0, 2 * noise.moved_distance]))       # moved: a new placement
    second = error()
    assert np.linalg.norm(second - first) > 1e-6
    a = cell.object_qpos["cap"]                                           # turned by 5° in place
    q = cell.object_pose("cap")[3:]
    cell.data.qpos[a + 3:a + 7] = quaternion.multiply(scene.rotation_about("z", np.deg2rad(5.0)), q)
    assert np.linalg.norm(error() - second) > 1e-6


def test_both_parts_together_over_placements(cell):
    perception = Perception(cell, seed=5)                                  # the default model
    errors = []
    for i in range(N):
        move_cap(cell, np.array([0.0, 0.01 if i % 2 else -0.01, 0.0]))
        errors.append(perception.observe_pose("cap")[:3] - cell.object_pose("cap")[:3])
    assert rms(np.linalg.norm(np.array(errors), axis=1)) == pytest.approx(np.hypot(0.01, 0.003), rel=0.05)


def test_a_static_object_is_seen_around_its_persistent_error(cell):
    perception = Perception(cell, seed=6)
    true = cell.object_pose("cap")
    readings = np.array([perception.observe_pose("cap") for _ in range(N)])
    mean = readings[:, :3].mean(axis=0)
    assert rms(np.linalg.norm(readings[:, :3] - mean, axis=1)) == pytest.approx(0.01, rel=0.05)
    # averaging many frames leaves the persistent error, which averaging cannot remove
    offset, _ = perception.persistent_error("cap", true)
    np.testing.assert_allclose(mean - true[:3], offset, atol=4 * 0.01 / np.sqrt(N))


def test_noise_is_seeded(cell):
    a = Perception(cell, seed=5).object_poses()
    b = Perception(cell, seed=5).object_poses()
    c = Perception(cell, seed=6).object_poses()
    np.testing.assert_array_equal(a["cap"], b["cap"])
    assert not np.allclose(a["cap"], c["cap"])


def test_inspection_reports_state_and_defect(cell):
    report = Perception(cell, seed=0).inspect_cap()
    assert report.cap_state == scene.CapState.FLAT_LEFT and report.defective


def test_inspection_classifies_the_observed_pose(cell):
    # with 90° RMS orientation error the observed axis often leaves the true state's cone
    perception = Perception(cell, seed=7, noise=PerceptionNoise(orientation=np.pi / 2))
    reports = [perception.inspect_cap() for _ in range(200)]
    assert all(r.cap_state == classify_cap_state(r.cap_pose) for r in reports)
    wrong = sum(r.cap_state != scene.CapState.FLAT_LEFT for r in reports)
    assert 20 < wrong < 180
    default = Perception(cell, seed=7)
    assert all(default.inspect_cap().cap_state == scene.CapState.FLAT_LEFT for _ in range(200))


def test_defect_flag_is_reported_wrong_with_the_given_probability(cell):
    perception = Perception(cell, seed=8, noise=PerceptionNoise(defect_error=0.3))
    wrong = sum(not perception.inspect_cap().defective for _ in range(N))
    assert wrong / N == pytest.approx(0.3, abs=4 * np.sqrt(0.3 * 0.7 / N))


@pytest.mark.parametrize("field, value", [("position", -0.01), ("persistent_orientation", float("nan")),
                                          ("defect_error", 1.5), ("moved_distance", "5 mm")])
def test_bad_noise_is_refused_naming_the_field(field, value):
    with pytest.raises(InvalidInput, match=f"PerceptionNoise.{field}"):
        PerceptionNoise(**{field: value})


def test_describe_names_both_parts():
    assert PerceptionNoise().describe() == "per observation 1 cm, 3°; persistent 3 mm, 1° per placement (RMS)"
    assert "persistent none" in PerceptionNoise.per_observation(0.005, np.deg2rad(1.5)).describe()


@pytest.mark.parametrize("state", list(scene.CapState))
def test_classifier_recognizes_every_state(state):
    q = scene.cap_orientation(state, yaw=0.4)
    assert classify_cap_state(np.concatenate([[0.5, 0, 0.1], q])) == state


def test_classifier_rejects_upside_down():
    q = quaternion.multiply(scene.rotation_about("x", np.pi), [1.0, 0, 0, 0])
    assert classify_cap_state(np.concatenate([[0.5, 0, 0.1], q])) is None
