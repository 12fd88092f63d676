"""The shipped Baxter valve data set loads from the installed package, with the layout its README gives."""

from __future__ import annotations

from importlib import resources

import numpy as np

from skillseq.datasets import BAXTER_VALVE_DT, baxter_valve


def test_eight_demonstrations_with_two_static_frames():
    demos = baxter_valve()
    assert [d.label for d in demos] == [f"demo{i}" for i in range(8)]
    for demo in demos:
        assert demo.robot.shape == (200, 8) and demo.dt == BAXTER_VALVE_DT
        assert set(demo.objects) == {"valve", "target"}
        np.testing.assert_allclose(np.linalg.norm(demo.robot[:, 3:7], axis=1), 1.0, atol=2e-6)
        for poses in demo.objects.values():
            assert np.ptp(poses, axis=0).max() == 0.0                   # static frames
    targets = np.array([d.objects["target"][0] for d in demos])
    assert np.ptp(targets, axis=0).max() == 0.0                         # one target for all eight
    assert np.ptp(np.array([d.objects["valve"][0, :3] for d in demos]), axis=0).max() > 0.1


def test_the_trajectories_pass_the_handle():
    """Each demonstration comes within 12 mm of its handle frame (the README's 3–11 mm)."""
    for demo in baxter_valve():
        gap = np.linalg.norm(demo.robot[:, :3] - demo.objects["valve"][0, :3], axis=1).min()
        assert gap < 0.012


def test_the_licence_and_readme_ship_beside_the_data():
    folder = resources.files("skillseq.datasets") / "baxter_valve"
    assert "BSD" in (folder / "LICENSE.txt").read_text() or "Redistribution" in (folder / "LICENSE.txt").read_text()
    assert "demo{i}_robot" in (folder / "README.md").read_text()
