"""The whole path on a simulated FR3 (franky-sim, started here on loopback): record guided demonstrations,
learn a skill, execute its reproduction through :class:`FrankyEnvironment`, check where the arm ends.

Marked ``franka``; skipped only when the ``franka`` extra (franky-control) or franky-sim is not installed.
The server runs for this module and is stopped by the fixture, also when a test fails. The simulated arm
has MuJoCo joint friction (≈ 1 Nm), so it behaves like a real one under a hand: demonstrations end a few
millimetres from where the scripted person aimed, and the skill is judged against what was demonstrated.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("franky", reason="the franka extra (franky-control) is not installed")
pytest.importorskip("franky_sim", reason="franky-sim is not installed (the franka-sim extra)")

from skillseq import cli  # noqa: E402
from skillseq.demonstration import load_demonstrations  # noqa: E402
from skillseq.errors import InvalidInput, MotionError  # noqa: E402
from skillseq.execution import Reference, ReplanOptions, execute  # noqa: E402
from skillseq.geometry import frames, manifold, quaternion  # noqa: E402
from skillseq.robots.franky import FrankyEnvironment, ControllerOptions  # noqa: E402
from skillseq.robots.recording import record_demonstration  # noqa: E402
from skillseq.skill import Skill  # noqa: E402
from skillseq.task import Task  # noqa: E402
from tests.robots.franky_sim_server import running_server, smoothstep  # noqa: E402

pytestmark = pytest.mark.franka

#: The demonstrated goal: the TCP 6 cm above the target's origin, pointing down (180° about the target's x).
GOAL_IN_TARGET = np.array([0.0, 0.0, 0.06, 0.0, 1.0, 0.0, 0.0])
GUIDE_DELAY, GUIDE_SECONDS, RECORD_SECONDS = 0.3, 2.0, 2.6     # the hand waits until the recording runs
POSITION_TOLERANCE, ORIENTATION_TOLERANCE = 0.005, np.deg2rad(3.0)


def target_pose(x: float, y: float, yaw: float) -> np.ndarray:
    """A target on a virtual table at z = 0.25 m, turned by ``yaw`` about the world z axis."""
    return np.array([x, y, 0.25, np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


class Targets:
    """The pose source: the current target pose, as a camera would report it."""

    def __init__(self, pose: np.ndarray | None = None) -> None:
        self.pose = target_pose(0.5, 0.0, 0.0) if pose is None else pose.copy()

    def __call__(self) -> dict[str, np.ndarray]:
        return {"target": self.pose.copy()}


@pytest.fixture(scope="module")
def server():
    with running_server() as running:
        yield running
        assert running.alive(), "the franky-sim server thread died during the tests"


def test_cli_record_writes_a_demos_file(server, tmp_path):
    """Runs first: the simulator serves one client at a time, and the CLI makes (and drops) its own connection."""
    pose = target_pose(0.5, 0.0, 0.0)
    objects = tmp_path / "objects.json"
    objects.write_text(json.dumps({"target": pose.tolist()}))
    start = server.tcp_pose()
    goal = start.copy()
    goal[:3] += [0.0, 0.05, -0.05]
    server.guide(start, goal, 0.8)
    try:
        status = cli.main(["record", "--robot", server.hostname, "--no-realtime", "--duration", "1.0",
                           "--objects", str(objects), "--label", "cli", "-o", str(tmp_path / "reach.demos")])
    finally:
        server.release()
    assert status == 0
    demos = load_demonstrations(tmp_path / "reach.demos")
    assert len(demos) == 1 and demos[0].n_samples == 51 and demos[0].label == "cli"
    np.testing.assert_allclose(demos[0].objects["target"][0], pose)
    # the hand started before the recording (connecting takes a moment) and finished its 0.8 s path within it:
    # every sample lies on the hand's 7 cm path and the last one at its end (friction leaves millimetres)
    positions = demos[0].robot[:, :3]
    direction = (goal[:3] - start[:3]) / np.linalg.norm(goal[:3] - start[:3])
    along = (positions - start[:3]) @ direction
    assert np.max(np.linalg.norm(positions - start[:3] - np.outer(along, direction), axis=1)) < 0.01
    assert np.linalg.norm(positions[-1] - goal[:3]) < 0.015


@pytest.fixture(scope="module")
def cell(server):
    targets = Targets()
    env = FrankyEnvironment.connect(server.hostname, targets, realtime=False)
    home = env.robot_state()
    return server, env, targets, home


@pytest.fixture(scope="module")
def recordings(cell):
    """Four guided demonstrations from home to 6 cm above targets at four poses."""
    server, env, targets, home = cell
    demos = []
    for x, y, yaw in [(0.48, -0.10, -0.35), (0.56, 0.10, 0.30), (0.46, 0.08, -0.15), (0.58, -0.08, 0.20)]:
        env.move_to(home)
        targets.pose = target_pose(x, y, yaw)
        goal = frames.compose(targets.pose, GOAL_IN_TARGET)
        server.guide(home[:7], goal, GUIDE_SECONDS, GUIDE_DELAY)
        try:
            demos.append(record_demonstration(env, RECORD_SECONDS, rate=50.0, label="reach"))
        finally:
            server.release()
    env.move_to(home)
    return demos


def test_recording_samples_the_guided_arm_at_the_rate(cell, recordings):
    server, env, targets, home = cell
    for demo in recordings:
        assert demo.dt == pytest.approx(0.02) and demo.n_samples == 131
        assert set(demo.objects) == {"target"}
        np.testing.assert_allclose(demo.robot[0, :3], home[:3], atol=0.003)
        # the person brought the TCP close to the goal (hand spring vs joint friction: within 2 cm, 5°)
        goal = frames.compose(demo.objects["target"][0], GOAL_IN_TARGET)
        assert np.linalg.norm(demo.robot[-1, :3] - goal[:3]) < 0.02
        assert manifold.orientation_angle(demo.robot[-1, :7], goal) < np.deg2rad(5)
        # it moved smoothly: no sample jumps more than the hand's speed allows (peak ≈ 0.2 m/s → 4 mm/sample)
        assert np.max(np.linalg.norm(np.diff(demo.robot[:, :3], axis=0), axis=1)) < 0.008


def test_learned_skill_reproduced_on_the_robot_ends_where_demonstrated(cell, recordings):
    server, env, targets, home = cell
    skill = Skill.learn("reach", recordings, frames=["target", "r"], n_components=4, seed=0)
    # where the demonstrations ended, in the target's frame (their mean on R³ × S³)
    ends = np.stack([frames.to_local(demo.objects["target"][-1], demo.robot[-1, :7]) for demo in recordings])
    mean_end = ends[0]
    for _ in range(20):
        mean_end = manifold.exp(mean_end, manifold.log(mean_end, ends).mean(axis=0))

    env.move_to(home)
    targets.pose = target_pose(0.52, 0.04, 0.1)      # a new situation, inside the demonstrated range
    state = env.observe()
    reproduction = skill.reproduce(state)
    reference = Reference(states=reproduction.states, velocities=reproduction.velocities, dt=skill.dt,
                          skill="reach", position=0)
    result = env.track(reference)
    reached = env.observe().robot
    expected = frames.compose(targets.pose, mean_end)

    assert np.linalg.norm(reached[:3] - expected[:3]) < POSITION_TOLERANCE
    assert manifold.orientation_angle(reached[:7], expected) < ORIENTATION_TOLERANCE
    # tracking: the motion generator lags the reference by a few ms mid-motion and reaches its end exactly
    assert result.states.shape == reference.states.shape
    assert result.info["max_error"] < 0.01
    assert result.info["final_error"] < 0.001
    np.testing.assert_allclose(result.info["errors"],
                               np.linalg.norm(result.states[:, :3] - reference.states[:, :3], axis=1))


def test_execute_runs_alg2_through_the_environment(cell, recordings):
    """The same skill as a one-skill task through skillseq.execute: observe, plan, re-observe, track."""
    server, env, targets, home = cell
    task = Task.compose([Skill.learn("reach", recordings, frames=["target", "r"], n_components=4, seed=0)])
    env.move_to(home)
    targets.pose = target_pose(0.50, -0.05, -0.25)
    result = execute(task, env)
    ends = np.stack([frames.to_local(demo.objects["target"][-1], demo.robot[-1, :7]) for demo in recordings])
    expected = frames.compose(targets.pose, ends.mean(axis=0))      # positions only: the mean of the ends
    assert np.linalg.norm(result.final_state.robot[:3] - expected[:3]) < POSITION_TOLERANCE
    assert result.max_position_error < 0.01
    env.move_to(home)


class MovingTargets(Targets):
    """A target someone moves by ``offset`` once it has been observed ``after`` times (during the skill)."""

    def __init__(self, pose: np.ndarray, after: int, offset) -> None:
        super().__init__()
        self.pose, self.after, self.offset, self.calls = pose.copy(), after, np.asarray(offset, float), 0

    def __call__(self) -> dict[str, np.ndarray]:
        self.calls += 1
        if self.calls == self.after:
            self.pose[:3] += self.offset
        return super().__call__()


def test_closed_loop_follows_a_target_moved_during_the_skill(cell, recordings):
    """execute(..., replan=ReplanOptions(10)) on the robot: the reference is handed over every 0.1 s while the
    robot keeps moving, and a target moved 4 cm during the approach is reached where it is now: the arm ends
    where Alg. 2 ends with the target there from the start (and not where it ends with the target unmoved)."""
    server, env, targets, home = cell
    task = Task.compose([Skill.learn("reach", recordings, frames=["target", "r"], n_components=4, seed=0)])
    moving = MovingTargets(target_pose(0.50, -0.05, -0.25), after=8, offset=[0.0, 0.04, 0.0])
    robot = FrankyEnvironment(env.robot, env.gripper, moving)
    robot.move_to(home)
    result = execute(task, robot, replan=ReplanOptions(hz=10))
    step = result.steps[0]
    assert len(step.cycles) >= 20 and [c.moved for c in step.cycles if c.moved] == [("target",)]
    assert result.max_position_error < 0.01
    # where Alg. 2 ends with the target there from the start, and where it ends with it left where it was
    robot.move_to(home)
    there = execute(task, FrankyEnvironment(env.robot, env.gripper, Targets(moving.pose))).final_state.robot
    robot.move_to(home)
    before = execute(task, FrankyEnvironment(env.robot, env.gripper, Targets(target_pose(0.50, -0.05, -0.25))))
    assert np.linalg.norm(result.final_state.robot[:3] - there[:3]) < POSITION_TOLERANCE
    assert np.linalg.norm(result.final_state.robot[:3] - before.final_state.robot[:3]) > 0.03
    robot.move_to(home)


def test_impedance_tracking_follows_a_reference_with_rotation(cell):
    server, env, targets, home = cell
    env.move_to(home)
    goal = home.copy()
    goal[:3] += [0.04, -0.08, -0.10]
    goal[3:7] = quaternion.multiply(np.array([np.cos(0.15), 0.0, 0.0, np.sin(0.15)]), home[3:7])   # 17° yaw
    n = 101
    u = np.array([smoothstep(k / (n - 1)) for k in range(n)])
    poses = manifold.exp(home, u[:, None] * manifold.log(home, goal))
    impedance = FrankyEnvironment(env.robot, env.gripper, targets,
                                  controller=ControllerOptions(mode="impedance", translational_stiffness=2000.0,
                                                           rotational_stiffness=100.0, settle=0.5))
    result = impedance.track(Reference(states=poses, velocities=np.zeros((n, 7)), dt=0.02, skill="line", position=0))
    # compliant: centimetre-level lag mid-motion, friction/stiffness at rest (≈ 1 Nm over the arm → mm)
    assert result.info["max_error"] < 0.02
    assert result.info["final_error"] < 0.003
    assert manifold.orientation_angle(result.info["final_robot"][:7], goal[:7]) < np.deg2rad(2)
    env.move_to(home)


def test_gripper_follows_the_reference_opening_and_refuses_impossible_widths(cell):
    server, env, targets, home = cell
    env.move_to(home)
    start = env.robot_state()
    n = 51
    poses = np.repeat(start[None], n, axis=0)
    poses[:, 7] = np.linspace(start[7], 0.02, n)
    result = env.track(Reference(states=poses, velocities=np.zeros((n, 7)), dt=0.02, skill="close", position=0))
    assert abs(env.gripper_width() - 0.02) < 0.003
    assert result.info["gripper"], "no gripper command was sent"
    poses[:, 7] = 0.2
    with pytest.raises(InvalidInput, match=r"gripper opening 0\.2000 m outside"):
        env.track(Reference(states=poses, velocities=np.zeros((n, 7)), dt=0.02, skill="bad", position=0))
    env.move_to(home)


@pytest.mark.parametrize("mode", ["waypoints", "impedance"])
def test_a_reference_too_fast_for_the_speed_limits_is_followed_slower_on_the_robot(cell, mode):
    """A 6 cm reach with a 60° turn about the vertical in 0.2 s (peaks 0.56 m/s, 9.8 rad/s: four times the Panda's
    2.5 rad/s) is followed within the default speed limits (0.5 m/s, 1.0 rad/s): it takes the time-scaled
    Δt·Σg_k of the robot's clock (≥ π/3 s at 1 rad/s), its states are measured at the scaled instants, and it
    ends where the reference ends."""
    server, env, targets, home = cell
    env.move_to(home)
    goal = home.copy()
    goal[:3] += [0.0, 0.06, 0.0]
    goal[3:7] = quaternion.multiply(np.array([np.cos(np.pi / 6), 0.0, 0.0, np.sin(np.pi / 6)]), home[3:7])
    n = 11
    u = np.array([smoothstep(k / (n - 1)) for k in range(n)])
    poses = manifold.exp(home, u[:, None] * manifold.log(home, goal))
    options = ControllerOptions(mode=mode, settle=0.5)
    robot = FrankyEnvironment(env.robot, env.gripper, targets, controller=options)
    result = robot.track(Reference(states=poses, velocities=np.zeros((n, 7)), dt=0.02, skill="turn", position=0))
    durations = result.info["durations"]
    lasted = result.info["duration"] - (options.settle if mode == "impedance" else 0.0)
    turned = manifold.orientation_angle(result.info["final_robot"][:7], goal[:7])
    measured = (f"{durations.sum():.3f} s planned, {lasted:.3f} s on the robot; errors "
                f"{np.round(result.info['errors'] * 1000, 1)} mm, final {result.info['final_error'] * 1000:.2f} mm, "
                f"{np.rad2deg(turned):.2f}°")
    assert durations.shape == (n - 1,) and durations.sum() >= np.pi / 3 - 1e-9, measured
    assert durations.sum() - 0.01 <= lasted <= durations.sum() + 0.3, measured
    assert result.states.shape == (n, 8)
    assert result.info["max_error"] < (0.005 if mode == "waypoints" else 0.02), measured
    assert turned < np.deg2rad(2), measured
    assert result.info["final_error"] < (0.001 if mode == "waypoints" else 0.005), measured
    env.move_to(home)
    unlimited = FrankyEnvironment(env.robot, env.gripper, targets, controller=ControllerOptions(
        mode=mode, settle=0.5, speed_limits=None, max_speed=5.0, max_angular_speed=20.0))
    reference = Reference(states=poses, velocities=np.zeros((n, 7)), dt=0.02, skill="turn", position=0)
    if mode == "waypoints":      # franky's motion planner refuses waypoint velocities above the robot's limits
        with pytest.raises(MotionError, match="Motion planner failed"):
            unlimited.track(reference)
        unlimited.recover()
    else:                        # torques chase the target: centimetres behind it
        assert unlimited.track(reference).info["max_error"] > 2 * result.info["max_error"]
    env.move_to(home)
