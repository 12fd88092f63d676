"""The user's objects and frames in the cell (primitives, MJCF bodies, bare frames), a state set up in it, and
the gripper clamp reported."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import skillseq as ss
from skillseq.errors import SimError, SkillseqWarning
from skillseq.sim.environment import SimEnvironment
from skillseq.sim.perception import PerceptionNoise
from skillseq.sim.scene import CellObject

IDENTITY = (1.0, 0.0, 0.0, 0.0)
TURNED = (np.cos(np.pi / 8), 0.0, 0.0, np.sin(np.pi / 8))  # 45° about z


def test_fixed_objects_and_frames_are_observed_where_placed_and_free_ones_fall_and_rest():
    objects = [CellObject("valve", (0.55, 0.25, 0.15) + TURNED, shape="cylinder", size=(0.04, 0.01)),
               CellObject("target", (0.6, 0.0, 0.3) + IDENTITY, shape="frame"),
               # a free box 5 cm above the platform (top at z = 0.04): it falls onto it
               CellObject("block", (0.5, -0.1, 0.11) + IDENTITY, size=(0.02, 0.02, 0.02), free=True, mass=0.05),
               CellObject("tool", (0.42, 0.1, 0.12) + IDENTITY, shape="mjcf", free=True,
                          mjcf='<geom type="box" size="0.03 0.01 0.01" density="600"/>'
                               '<site name="tip" pos="0.03 0 0"/>')]
    env = SimEnvironment(seed=0, objects=objects, noise=PerceptionNoise.none())
    assert env.cell.object_names == ("cap", "peg", "valve", "target", "block", "tool")
    state = env.observe()
    np.testing.assert_allclose(state.objects["valve"], (0.55, 0.25, 0.15) + TURNED, atol=1e-12)
    np.testing.assert_allclose(state.objects["target"], (0.6, 0.0, 0.3) + IDENTITY, atol=1e-12)
    np.testing.assert_allclose(state.objects["block"], (0.5, -0.1, 0.11) + IDENTITY, atol=1e-12)
    assert env.cell.model.body("tool").mass[0] == pytest.approx(600 * 0.06 * 0.02 * 0.02)
    assert env.cell.model.site("tool/tip").id >= 0  # MJCF names get the object's prefix
    hold = np.repeat(env.cell.robot_state()[None], 40, axis=0)  # 0.8 s holding still
    result = env.track(hold)
    assert set(result.info["objects"]) == set(env.cell.object_names)
    assert set(result.info["contacts"]) == {"cap", "peg", "valve", "block", "tool"}  # every body, no frame
    block, tool = env.cell.object_pose("block"), env.cell.object_pose("tool")
    assert block[2] == pytest.approx(0.04 + 0.02, abs=2e-3)  # resting on the platform
    assert tool[2] == pytest.approx(0.04 + 0.01, abs=2e-3)
    np.testing.assert_allclose(env.cell.object_pose("valve"), (0.55, 0.25, 0.15) + TURNED, atol=1e-12)
    noisy = SimEnvironment(seed=1, objects=objects).observe()
    assert 0 < np.linalg.norm(noisy.objects["valve"][:3] - np.array([0.55, 0.25, 0.15])) < 0.05


@pytest.mark.parametrize("kwargs, message", [
    (dict(name="cap", pose=(0, 0, 0) + IDENTITY), "other than cap, peg, r, g"),
    (dict(name="box", pose=(0, 0, 0, 1, 0, 0)), "pose must be 7 finite numbers"),
    (dict(name="box", pose=(0, 0, 0, 2, 0, 0, 0)), "has norm 2, not 1"),
    (dict(name="box", pose=(0, 0, 0) + IDENTITY, shape="cone"), "unknown shape 'cone'"),
    (dict(name="box", pose=(0, 0, 0) + IDENTITY, shape="cylinder", size=(0.1,)), "a cylinder takes 2 positive"),
    (dict(name="box", pose=(0, 0, 0) + IDENTITY, shape="mjcf"), "give mjcf exactly when shape is 'mjcf'"),
    (dict(name="box", pose=(0, 0, 0) + IDENTITY, shape="frame", free=True), "cannot be free"),
    (dict(name="box", pose=(0, 0, 0) + IDENTITY, mass=0.0), "mass must be positive"),
    (dict(name="box", pose=(0, 0, 0) + IDENTITY, mass="heavy"), "must be numbers"),
    (dict(name="box", pose=(0, 0, 0) + IDENTITY, free="no"), "free must be true or false"),
    (dict(name="box", pose=(0, 0, 0) + IDENTITY, rgba=(1, 0, 0)), "rgba takes 4 numbers"),
])
def test_bad_objects_are_named(kwargs, message):
    with pytest.raises(SimError, match=message):
        CellObject(**kwargs)


def test_bad_mjcf_and_duplicate_names_are_refused():
    with pytest.raises(SimError, match="'thing': invalid MJCF"):
        SimEnvironment(objects=[CellObject("thing", (0.5, 0, 0.2) + IDENTITY, shape="mjcf", mjcf="<geom type=")])
    with pytest.raises(SimError, match="appears twice"):
        SimEnvironment(objects=[CellObject("a", (0.5, 0, 0.2) + IDENTITY)] * 2)


def test_from_state_places_objects_and_brings_the_robot_to_the_state():
    robot = [0.45, 0.1, 0.3, 0.0, 1.0, 0.0, 0.0, 0.08]
    state = ss.State(robot=robot, objects={"cap": [0.5, 0.05, 0.065, 1, 0, 0, 0],
                                           "valve": [0.55, 0.25, 0.15, 1, 0, 0, 0], "goal": [0.6, 0, 0.3, 1, 0, 0, 0]})
    valve = CellObject("valve", (0, 0, 0) + IDENTITY, shape="cylinder", size=(0.04, 0.01))
    env = SimEnvironment.from_state(state, objects=[valve], noise=PerceptionNoise.none())
    seen = env.observe()
    assert np.linalg.norm(seen.robot[:3] - robot[:3]) < 0.005
    assert abs(seen.robot[7] - 0.08) < 0.002
    np.testing.assert_allclose(seen.objects["valve"], state.objects["valve"], atol=1e-12)
    np.testing.assert_allclose(seen.objects["goal"], state.objects["goal"], atol=1e-12)  # undescribed: a frame
    assert env.cell.user_objects["goal"].shape == "frame"
    assert np.linalg.norm(seen.objects["cap"][:3] - state.objects["cap"][:3]) < 0.005
    with pytest.raises(SimError, match=r"objects \['lever'\] are described but not in the state"):
        SimEnvironment.from_state(state, objects=[CellObject("lever", (0, 0, 0) + IDENTITY)])
    with pytest.raises(SimError, match="cannot reach"):
        SimEnvironment.from_state(ss.State(robot=[1.5, 0, 0.3, 0, 1, 0, 0, 0.08]), move_duration=0.5)


def test_a_gripper_reference_beyond_the_hand_is_reported_as_clamped():
    env = SimEnvironment(seed=0, noise=PerceptionNoise.none())
    reference = np.repeat(env.cell.robot_state()[None], 5, axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", SkillseqWarning)
        env.track(reference)  # 0.08 m: within the hand's range
    reference[:, 7] = 0.1
    with pytest.warns(SkillseqWarning, match=r"gripper column spans 0.1 … 0.1 m; the Panda hand opens 0 … 0.08 m"):
        env.track(reference)
