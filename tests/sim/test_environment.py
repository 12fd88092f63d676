"""The Environment (observe/track) drives the cell; replaying a recording through it reproduces it."""

from __future__ import annotations

import numpy as np
import pytest

from skillseq.errors import SimError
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
    from skillseq.errors import SkillseqError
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


def _quat_angle(a: np.ndarray, b: np.ndarray) -> float:
    """Rotation angle (rad) between unit quaternions, from their dot product (independent of the library)."""
    return 2.0 * float(np.arccos(min(1.0, abs(float(np.dot(a, b))))))


def test_fused_observations_average_frames_while_the_robot_holds_still():
    from skillseq.sim.environment import Fusion

    from skillseq.sim.perception import PerceptionNoise

    frames, period = 9, 0.05
    noise = PerceptionNoise.per_observation(0.01, np.deg2rad(3.0))   # the part fusion averages away
    env = SimEnvironment(seed=5, cap_state="standing", noise=noise, fusion=Fusion(frames=frames, period=period))
    single = SimEnvironment(seed=5, cap_state="standing", noise=noise)
    start, t0 = env.cell.robot_state(), env.cell.time
    position_errors, angle_errors, single_errors = [], [], []
    for _ in range(12):
        state = env.observe()
        truth = env.cell.object_pose("peg")
        position_errors.append(np.linalg.norm(state.objects["peg"][:3] - truth[:3]))
        angle_errors.append(_quat_angle(state.objects["peg"][3:], truth[3:]))
        single_errors.append(np.linalg.norm(single.observe().objects["peg"][:3] - truth[:3]))
    # the cell's time advanced (frames − 1) periods per observation; the robot held its pose
    assert env.cell.time - t0 == pytest.approx(12 * (frames - 1) * period, abs=1e-6)
    assert np.linalg.norm(env.cell.robot_state()[:3] - start[:3]) < 0.002
    # RMS of the mean of 9 frames: 1 cm / 3 = 3.3 mm (3°/3 = 1°); the single frames' 1 cm
    rms = float(np.sqrt(np.mean(np.square(position_errors))))
    assert 0.0015 < rms < 0.006
    assert float(np.sqrt(np.mean(np.square(angle_errors)))) < np.deg2rad(2.0)
    assert float(np.sqrt(np.mean(np.square(single_errors)))) > 0.006
    # in the middle of a reference (closed loop) the robot is moving: one frame, no waiting
    poses = np.repeat(env.cell.robot_state()[None], 10, axis=0)
    poses[:, 2] += np.linspace(0.0, 0.02, 10)
    env.track(poses, until=4)
    t1 = env.cell.time
    env.observe()
    assert env.cell.time == t1
    with pytest.raises(SimError, match="frames"):
        Fusion(frames=0)
    with pytest.raises(SimError, match="period"):
        Fusion(period=-1.0)


def test_fused_pose_is_the_mean_position_and_rotation():
    from skillseq.geometry import quaternion
    from skillseq.sim.perception import fuse_poses

    rng = np.random.default_rng(3)
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    base = np.concatenate([np.cos(0.4) * np.ones(1), np.sin(0.4) * axis])
    # readings rotated by ±a about one axis around the base, symmetrically: their mean is the base exactly
    offsets = rng.normal(0.0, 0.05, 3)
    turns = [np.concatenate([[np.cos(a / 2)], np.sin(a / 2) * np.array([0.0, 0.0, 1.0])]) for a in (0.1, -0.1)]
    poses = np.array([np.concatenate([[1.0, 2.0, 3.0] + sign * offsets, quaternion.multiply(base, turn)])
                      for sign, turn in zip((1, -1), turns)])
    poses[1, 3:] *= -1                                  # the double cover: the same rotation
    fused = fuse_poses(poses)
    np.testing.assert_allclose(fused[:3], [1.0, 2.0, 3.0], atol=1e-12)
    assert _quat_angle(fused[3:], base) < 1e-9
    with pytest.raises(SimError, match=r"\(n, 7\)"):
        fuse_poses(np.zeros((0, 7)))


def _quarter_turn(env: SimEnvironment, n: int = 11) -> np.ndarray:
    """The hand turned 90° about the vertical in (n − 1) · 20 ms, 7.9 rad/s at n = 11 (three times the Panda's
    Cartesian limit)."""
    start = env.cell.robot_state()
    angles = np.linspace(0.0, np.pi / 2, n)
    turn = np.stack([np.cos(angles / 2), 0 * angles, 0 * angles, np.sin(angles / 2)], axis=1)
    states = np.repeat(start[None], n, axis=0)
    for k, q in enumerate(turn):                      # world-frame rotation about z: q ⊗ q_start
        w, x, y, z = q
        a = start[3:7]
        states[k, 3:7] = [w * a[0] - z * a[3], w * a[1] - z * a[2], w * a[2] + z * a[1], w * a[3] + z * a[0]]
    return states


def test_a_reference_too_fast_for_the_robot_is_followed_slower_along_the_same_path():
    env = SimEnvironment(seed=0, noise=PerceptionNoise.none())
    states = _quarter_turn(env)
    began = env.cell.time
    result = env.track(states, settle=0.3)
    assert result.states.shape == (11, 8)
    durations = result.info["durations"]
    # 90° at no more than 1 rad/s (the cell's REFERENCE_SPEED_LIMITS) takes at least π/2 s instead of 0.2 s
    assert durations.sum() >= np.pi / 2 - 1e-9
    assert env.cell.time - began == pytest.approx(durations.sum() + 0.3, abs=1e-6)
    assert env.cell.safety.peak_speed_ratio < 1.0 and not env.cell.safety.since(0.0)
    turned = 2 * np.arccos(min(1.0, abs(float(np.dot(result.info["final_robot"][3:7], states[-1, 3:7])))))
    assert turned < 0.02
    fast = SimEnvironment(seed=0, noise=PerceptionNoise.none(), speed_limits=None)
    fast_result = fast.track(_quarter_turn(fast), settle=0.3)
    np.testing.assert_allclose(fast_result.info["durations"], 0.02)
    assert fast.cell.safety.peak_speed_ratio > env.cell.safety.peak_speed_ratio
    with pytest.raises(SimError, match="speed_limits"):
        SimEnvironment(seed=0, speed_limits=(0.5, 1.0))
