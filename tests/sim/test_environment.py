"""The Environment (observe/track) drives the cell; replaying a recording through it reproduces it."""

from __future__ import annotations

import numpy as np
import pytest

from skillseq.execution import Environment, Reference, TrackResult
from skillseq.sim.demonstrator import ScriptedDemonstrator, generate_demonstrations
from skillseq.sim.environment import SimEnvironment
from skillseq.sim.perception import PerceptionNoise
from skillseq.sim.predicates import grasped_and_lifted


def test_sim_environment_implements_the_execution_protocol():
    env = SimEnvironment(seed=0, noise=PerceptionNoise.none())
    assert isinstance(env, Environment)
    start = env.cell.robot_state()
    poses = np.repeat(start[None], 10, axis=0)
    poses[:, 2] += np.linspace(0.0, 0.03, 10)          # 3 cm up in 0.2 s
    result = env.track(Reference(states=poses, velocities=np.zeros((10, 7)), dt=0.02, skill="lift", position=0))
    assert isinstance(result, TrackResult) and result.states.shape == (10, 8)
    np.testing.assert_allclose(result.states[0], start, atol=1e-9)   # the first record is the state before moving
    info = result.info
    assert info["objects"]["cap"].shape == (10, 7) and info["contacts"]["peg"].shape == (10, 2)
    assert info["errors"].shape == (10,) and info["max_error"] < 0.01
    assert not info["contacts"]["cap"].any()
    # a bare array is tracked the same way
    assert env.track(np.repeat(env.cell.robot_state()[None], 3, axis=0)).states.shape == (3, 8)


def test_observe_returns_state_with_noisy_objects():
    env = SimEnvironment(seed=4, cap_state="standing")
    state = env.observe()
    assert state.robot.shape == (8,) and set(state.objects) == {"cap", "peg"}
    np.testing.assert_allclose(state.robot, env.cell.robot_state())
    error = np.linalg.norm(state.objects["cap"][:3] - env.cell.object_pose("cap")[:3])
    assert 0 < error < 0.05
    exact = SimEnvironment(seed=4, cap_state="standing", noise=PerceptionNoise.none())
    np.testing.assert_allclose(exact.observe().objects["cap"], exact.cell.object_pose("cap"), atol=1e-12)


def test_track_rejects_bad_references():
    env = SimEnvironment(seed=0)
    with pytest.raises(ValueError):
        env.track(np.zeros((5, 7)))
    far = np.repeat(env.cell.robot_state()[None], 3, axis=0)
    far[:, 0] += 0.2
    with pytest.raises(ValueError):
        env.track(far)


def test_replaying_a_recorded_grasp_through_track_grasps():
    """The recorded robot states of a scripted grasp, used as the reference from the same start,
    grasp and lift the cap again: the measured gripper width maps to a real squeeze."""
    demonstrator = ScriptedDemonstrator()
    recording = demonstrator.demonstrate("grasp", "top", seed=5)
    assert recording.success
    # same precondition again, then replay through the Environment's track()
    replay = ScriptedDemonstrator()
    rng = np.random.default_rng(5)
    replay.prepare("grasp", "top", rng)
    env = SimEnvironment.wrap(replay.cell, replay.controller)
    result = env.track(recording.robot)
    assert result.info["max_error"] < 0.02
    assert grasped_and_lifted(env.cell, "cap", recording.objects["cap"][0, 2])


def test_generate_demonstrations_writes_a_loadable_file(tmp_path):
    ss = pytest.importorskip("skillseq")
    demos = generate_demonstrations("pick", count=2, seed=0, out_dir=tmp_path, progress=False)
    assert len(demos) == 2 and all(isinstance(d, ss.Demonstration) for d in demos)
    loaded = ss.load_demonstrations(tmp_path)
    assert len(loaded) == 2
    np.testing.assert_array_equal(loaded[0].robot, demos[0].robot)


def test_bad_requests_to_the_cell_raise_sim_errors():
    """Unknown skills, instances, tasks and sequences raise SimError (a SkillseqError), naming what is known."""
    from skillseq.errors import SimError, SkillseqError
    from skillseq.sim import predicates, skills, tasks
    from skillseq.sim.demonstrator import generate_demonstrations
    assert issubclass(SimError, SkillseqError)
    with pytest.raises(SimError, match="skill must be one of"):
        generate_demonstrations("fly", 1, 0)
    with pytest.raises(SimError, match="task must be 'task1' or 'task2'"):
        tasks.task_goal("task3")
    with pytest.raises(SimError, match="task must be 'task1' or 'task2'"):
        predicates.task_succeeded(None, "task3")
    with pytest.raises(SimError, match="sequence must be one of"):
        tasks.run_scripted_task("z9", 0)
    with pytest.raises(SimError, match="grasp instance must be one of"):
        skills.grasp_geometry("sideways")
    with pytest.raises(SimError, match="unknown skill"):
        predicates.skill_succeeded(None, "fly", "x", {}, 0.0)


def test_tracking_until_a_sample_and_then_the_rest_is_tracking_the_whole():
    """Closed-loop execution hands over at a sample: tracking samples 0..n and then a reference starting at
    sample n reaches the same states as one call (same interpolation, same feed-forward)."""
    whole = SimEnvironment(seed=0, noise=PerceptionNoise.none())
    split = SimEnvironment(seed=0, noise=PerceptionNoise.none())
    poses = np.repeat(whole.cell.robot_state()[None], 20, axis=0)
    poses[:, 0] += 0.04 * np.sin(np.linspace(0.0, np.pi / 2, 20))
    poses[:, 2] += np.linspace(0.0, 0.03, 20)
    one = whole.track(poses)
    first = split.track(poses, until=7)
    assert first.states.shape == (7, 8) and first.info["errors"].shape == (7,)
    rest = split.track(poses[7:])
    np.testing.assert_allclose(np.concatenate([first.states, rest.states]), one.states, atol=1e-6)
    here = np.repeat(split.cell.robot_state()[None], 20, axis=0)
    for bad in (0, 21, 2.5, True):
        with pytest.raises(ValueError, match="until: expected an integer in 1..20"):
            split.track(here, until=bad)
