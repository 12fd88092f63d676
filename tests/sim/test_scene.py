"""The cell loads offline from vendored files, is deterministic given a seed, and renders."""

from __future__ import annotations

import numpy as np
import pytest

from skillseq.geometry import quaternion
from skillseq.sim import scene
from skillseq.sim.cell import Cell


def test_model_loads_from_vendored_assets():
    model = scene.build_model()
    assert scene.PANDA_XML.exists()
    assert model.nu == 8  # seven joint motors and the gripper
    for name in ("tcp",):
        assert model.site(name).id >= 0
    for name in ("cap", "peg"):
        assert model.body(name).id >= 0
    assert model.opt.timestep == pytest.approx(0.001)


def test_no_welds_or_gravcomp():
    model = scene.build_model()
    # the only equality constraint couples the two fingers: nothing welds objects to the hand
    assert model.neq == 1 and model.eq_type[0] == 2  # mjEQ_JOINT
    assert np.all(model.body_gravcomp == 0)
    assert model.nmocap == 0


def test_initial_state_is_deterministic_and_in_range():
    a = scene.sample_initial_state(np.random.default_rng(7))
    b = scene.sample_initial_state(np.random.default_rng(7))
    assert a.cap_state == b.cap_state and a.defective == b.defective
    np.testing.assert_array_equal(a.cap_pose, b.cap_pose)
    layout = scene.DEFAULT_LAYOUT
    for seed in range(30):
        s = scene.sample_initial_state(np.random.default_rng(seed))
        assert layout.cap_x_range[0] <= s.cap_pose[0] <= layout.cap_x_range[1]
        assert layout.cap_y_range[0] <= s.cap_pose[1] <= layout.cap_y_range[1]
        assert np.isclose(np.linalg.norm(s.cap_pose[3:]), 1.0)


@pytest.mark.parametrize("state", list(scene.CapState))
def test_cap_rests_in_its_state(state):
    """Dropped in its state, the cap stays put (the octagon lies stably on a face)."""
    cell = Cell()
    initial = scene.sample_initial_state(np.random.default_rng(1), cap_state=state)
    cell.reset(initial)
    import mujoco
    for _ in range(300):
        # hold the arm up against gravity so that it stays clear of the platform
        cell.data.qfrc_applied[cell.arm_dof] = cell.data.qfrc_bias[cell.arm_dof]
        mujoco.mj_step(cell.model, cell.data)
    pose = cell.object_pose("cap")
    assert np.linalg.norm(pose[:3] - initial.cap_pose[:3]) < 0.003
    axis = quaternion.rotate(pose[3:], [0.0, 0.0, 1.0])
    expected = {"standing": [0, 0, 1], "flat_left": [0, 1, 0], "flat_right": [0, -1, 0]}[state.value]
    assert np.dot(axis[:2], np.asarray(expected[:2])) + axis[2] * expected[2] > 0.8


def test_png_of_the_cell(tmp_path):
    from skillseq.sim.render import save_png
    import imageio.v3 as iio

    cell = Cell()
    cell.reset(scene.sample_initial_state(np.random.default_rng(0)))
    path = save_png(cell, tmp_path / "cell.png", 320, 240)
    image = iio.imread(path)
    assert image.shape == (240, 320, 3)
    assert image.std() > 10  # not a blank frame


def test_cap_centre_of_mass_matches_grasp_geometry():
    from skillseq.sim.skills import cap_com_offset

    model = scene.build_model()
    com = model.body_ipos[model.body("cap").id]
    assert abs(com[0]) < 1e-9 and abs(com[1]) < 1e-9
    assert com[2] == pytest.approx(cap_com_offset(), abs=5e-4)
