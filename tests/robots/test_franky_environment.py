"""FrankyEnvironment against a small fake of franky's API (tests/robots/fake_franky.py): no robot, no extra.

What is checked: world/base frames and quaternion order of observe(); track() sends one waypoint per
reference sample with the reference's timing and measures at the reference instants; the gripper follows the
opening column; bad references are refused before the robot moves; franky's exceptions become MotionError /
GripperError carrying franky's message; the guiding context starts and always stops its controller; the
missing extra is reported in one line.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

from skillseq.errors import GripperError, InvalidInput, MotionError, RobotError
from skillseq.execution import Environment, Reference
from skillseq.geometry import frames, manifold, quaternion
from skillseq.robots import franky as robots_franky
from skillseq.robots.franky import FrankyEnvironment, GripperOptions, ControllerOptions
from skillseq.robots.recording import Recordable, record_demonstration
from tests.robots import fake_franky


@pytest.fixture
def fake():
    with fake_franky.installed() as module:
        yield module


def straight_reference(start: np.ndarray, offset, n: int = 11, dt: float = 0.02, gripper=None) -> Reference:
    goal = start.copy()
    goal[:3] += offset
    u = np.linspace(0.0, 1.0, n)
    poses = manifold.exp(start, u[:, None] * manifold.log(start, goal))
    if gripper is not None:
        poses[:, 7] = gripper
    return Reference(states=poses, velocities=np.zeros((n, 7)), dt=dt, skill="line", position=0)


def test_missing_extra_is_one_line_naming_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "franky", None)        # makes `import franky` fail
    with pytest.raises(ModuleNotFoundError, match=r"pip install 'skillseq\[franka\]'") as caught:
        FrankyEnvironment.connect("172.16.0.2")
    assert "\n" not in str(caught.value)


def test_observe_converts_frames_and_quaternion_order(fake):
    base = np.array([1.0, 2.0, 0.5, np.cos(0.3), 0.0, 0.0, np.sin(0.3)])     # base turned 34° about z
    cap = np.array([0.3, 0.1, 0.0, 0.5, 0.5, 0.5, 0.5])
    env = FrankyEnvironment.connect("robot", lambda: {"cap": cap}, base_pose=base)
    assert isinstance(env, Environment) and isinstance(env, Recordable)
    assert env.robot.realtime_config == fake.RealtimeConfig.Enforce
    state = env.observe()
    # the fake robot's EE in its base frame: (0.4, 0, 0.5), quaternion (x, y, z, w) = (1, 0, 0, 0)
    in_base = np.array([0.4, 0.0, 0.5, 0.0, 1.0, 0.0, 0.0])
    expected = frames.compose(base, in_base)
    np.testing.assert_allclose(state.robot[:3], expected[:3], atol=1e-12)
    assert manifold.orientation_angle(state.robot[:7], expected) < 1e-9
    assert state.robot[7] == pytest.approx(0.08)
    np.testing.assert_allclose(state.objects["cap"], cap)


def test_pose_source_errors_name_the_object(fake):
    env = FrankyEnvironment.connect("robot", lambda: {"cap": [0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0]})
    with pytest.raises(InvalidInput, match=r"pose_source\(\)\['cap'\]: quaternion .* norm 2"):
        env.observe()
    env = FrankyEnvironment.connect("robot", lambda: [1, 2, 3])
    with pytest.raises(InvalidInput, match="pose_source: must return a mapping"):
        env.observe()


def test_track_sends_waypoints_with_the_references_timing_and_measures_at_the_instants(fake):
    env = FrankyEnvironment.connect("robot", controller=ControllerOptions(waypoint_period=0.02))
    start = env.robot_state()
    reference = straight_reference(start, [0.05, -0.02, -0.03], n=11)
    result = env.track(reference)
    motion = env.robot.motions[-1]
    assert isinstance(motion, fake.CartesianWaypointMotion) and len(motion.waypoints) == 10
    assert {w.minimum_time.to_sec() for w in motion.waypoints} == {0.02}
    sent = np.stack([np.r_[w.target.pose.end_effector_pose.translation,
                           quaternion.from_xyzw(w.target.pose.end_effector_pose.quaternion)] for w in motion.waypoints])
    np.testing.assert_allclose(sent[:, :3], reference.states[1:, :3], atol=1e-12)
    assert np.all(manifold.orientation_angle(sent, reference.states[1:, :7]) < 1e-9)
    # velocity of the middle waypoints: the straight line's constant speed (0.0616 m over 0.2 s)
    speed = np.linalg.norm(np.stack([w.target.velocity.end_effector_twist.linear for w in motion.waypoints]), axis=1)
    np.testing.assert_allclose(speed[:-1], np.linalg.norm([0.05, -0.02, -0.03]) / 0.2, rtol=1e-9)
    assert speed[-1] == 0.0
    # the fake follows exactly, so each measured state is the reference at the moment it was read: on the line and
    # in order (how far along depends on when the motion started and on scheduling, not on the robot)
    assert result.states.shape == (11, 8)
    direction = np.array([0.05, -0.02, -0.03]) / np.linalg.norm([0.05, -0.02, -0.03])
    offsets = result.states[:, :3] - start[:3]
    along = offsets @ direction
    np.testing.assert_allclose(offsets, np.outer(along, direction), atol=1e-12)
    assert np.all(np.diff(along) >= -1e-12)
    assert result.info["final_error"] < 1e-9
    np.testing.assert_allclose(result.info["errors"], np.linalg.norm(result.states[:, :3] - reference.states[:, :3],
                                                                     axis=1))


def test_waypoint_period_thins_the_waypoints_and_keeps_the_last(fake):
    env = FrankyEnvironment.connect("robot")                   # default: a waypoint every 0.1 s
    reference = straight_reference(env.robot_state(), [0.0, 0.03, 0.0], n=13)
    env.track(reference)
    waypoints = env.robot.motions[-1].waypoints
    assert [w.minimum_time.to_sec() for w in waypoints] == [0.1, 0.1, 0.04]        # samples 5, 10 and 12
    np.testing.assert_allclose(waypoints[-1].target.pose.end_effector_pose.translation, reference.states[-1, :3])


def test_waypoint_quaternions_keep_the_robots_hemisphere(fake):
    """The fake robot reports (x, y, z, w) = (1, 0, 0, 0); skillseq's own form of it is w-first with either sign.
    Every waypoint must be sent in the robot's hemisphere, or a motion generator may turn a full circle."""
    env = FrankyEnvironment.connect("robot")
    start = env.robot_state()
    start[3:7] = [0.0, -1.0, 0.0, 0.0]            # the same orientation, opposite sign
    env.track(straight_reference(start, [0.0, 0.0, -0.02], n=5))
    sent = np.stack([w.target.pose.end_effector_pose.quaternion for w in env.robot.motions[-1].waypoints])
    assert np.all(sent @ np.array([1.0, 0.0, 0.0, 0.0]) > 0.99)


def test_bad_references_are_refused_before_the_robot_moves(fake):
    env = FrankyEnvironment.connect("robot", controller=ControllerOptions(workspace=((0.2, -0.3, 0.1), (0.7, 0.3, 0.8))))
    start = env.robot_state()
    far = start.copy()
    far[0] += 0.2
    with pytest.raises(InvalidInput, match=r"starts 20\.0 cm from the TCP"):
        env.track(straight_reference(far, [0.0, 0.0, 0.0]))
    with pytest.raises(InvalidInput, match=r"reference.states\[\d+\]: position .* outside the workspace"):
        env.track(straight_reference(start, [0.0, 0.0, -0.45], n=200))
    # 1.5 m/s: slowed to the default speed limits (0.5 m/s), but refused without them or with limits above max_speed
    for limits, said in ((None, ""), (robots_franky.PANDA_CARTESIAN_LIMITS, " after time scaling to speed_limits")):
        unlimited = FrankyEnvironment(env.robot, env.gripper, controller=ControllerOptions(speed_limits=limits))
        with pytest.raises(InvalidInput, match=rf"moves at 1\.500 m/s{said}, faster than ControllerOptions.max_speed"):
            unlimited.track(straight_reference(start, [0.0, 0.0, -0.3], n=11))
    with pytest.raises(InvalidInput, match=r"reference.states\[0, 7\]: gripper opening 0\.1000 m outside \[0, 0\.0800\]"):
        env.track(straight_reference(start, [0.0, 0.0, 0.0], gripper=0.1))
    assert env.robot.motions == []


def test_options_refuse_bad_values():
    with pytest.raises(InvalidInput, match="mode"):
        ControllerOptions(mode="fast")
    with pytest.raises(InvalidInput, match="dynamics_factor"):
        ControllerOptions(dynamics_factor=1.5)
    with pytest.raises(InvalidInput, match="workspace"):
        ControllerOptions(workspace=((0, 0, 0), (1, 1, -1)))
    with pytest.raises(InvalidInput, match="GripperOptions.force"):
        GripperOptions(force=0.0)


def test_gripper_follows_the_opening_column(fake):
    env = FrankyEnvironment.connect("robot", gripper_options=GripperOptions(tolerance=0.01))
    start = env.robot_state()
    opening = np.r_[np.linspace(0.08, 0.03, 6), np.full(5, 0.03)]
    result = env.track(straight_reference(start, [0.0, 0.0, 0.0], gripper=opening))
    commands = env.gripper.commands
    assert all(name == "grasp" for name, _ in commands)              # closing
    assert commands[-1][1] == pytest.approx(0.03)                     # the last opening is always commanded
    widths = [width for _, width in commands]
    assert all(abs(b - a) > 0.01 - 1e-12 for a, b in zip([0.08] + widths[:-1], widths[:-1]))
    assert [event[1] for event in result.info["gripper"]] == [name for name, _ in commands]
    # opening again uses move
    result = env.track(straight_reference(env.robot_state(), [0.0, 0.0, 0.0], gripper=0.07))
    assert env.gripper.commands[-1] == ("move", pytest.approx(0.07))


def test_robot_errors_carry_the_robots_message(fake):
    env = FrankyEnvironment.connect("robot")
    message = 'libfranka: Move command aborted: motion aborted by reflex! ["cartesian_reflex"]'
    env.robot.fail_motion_after = (0.05, fake.ControlException(message))
    with pytest.raises(MotionError) as caught:
        env.track(straight_reference(env.robot_state(), [0.03, 0.0, 0.0], n=21))
    assert "ControlException" in str(caught.value) and message in str(caught.value)
    assert isinstance(caught.value.__cause__, fake.ControlException)
    assert env.recover()

    env.gripper.gripper_error = fake.CommandException("libfranka gripper: command failed!")
    with pytest.raises(GripperError, match="CommandException: libfranka gripper: command failed!"):
        env.track(straight_reference(env.robot_state(), [0.0, 0.0, 0.0], gripper=0.02))
    env.track(straight_reference(env.robot_state(), [0.0, 0.0, 0.0], gripper=0.02))       # closes fine now
    env.gripper.move_result = False
    with pytest.raises(GripperError, match="gripper move to 0.0800 m failed"):
        env.track(straight_reference(env.robot_state(), [0.0, 0.0, 0.0], gripper=0.08))
    assert issubclass(MotionError, RobotError) and issubclass(GripperError, RobotError)


def test_impedance_controller_streams_interpolated_references(fake):
    env = FrankyEnvironment.connect("robot", controller=ControllerOptions(mode="impedance", settle=0.05))
    reference = straight_reference(env.robot_state(), [0.0, 0.03, 0.0], n=11)
    result = env.track(reference)
    motion = env.robot.motions[-1]
    assert isinstance(motion, fake.CartesianImpedanceTrackingMotion)
    np.testing.assert_allclose(motion.reference.target.translation, reference.states[-1, :3], atol=1e-12)
    assert result.info["final_error"] < 1e-9
    # the fake sits on the streamed target, so every measured state is the reference interpolated somewhere on
    # its line (how far along depends on the scheduling of the loop, not on the controller)
    offsets = result.states[:, :3] - reference.states[0, :3]
    np.testing.assert_allclose(offsets[:, [0, 2]], 0.0, atol=1e-12)
    assert np.all((offsets[:, 1] >= -1e-12) & (offsets[:, 1] <= 0.03 + 1e-12)) and np.all(np.diff(offsets[:, 1]) >= 0)
    assert env.robot.stopped >= 1 and not env.robot.is_in_control


def test_guiding_modes_start_and_always_stop(fake):
    env = FrankyEnvironment.connect("robot")
    with env.guiding("zero_torque"):
        motion = env.robot.motions[-1]
        assert isinstance(motion, fake.SimpleTorqueMotion) and motion.signal_timeout is None
        assert env.robot.is_in_control
    assert not env.robot.is_in_control
    with pytest.raises(KeyError), env.guiding("zero_torque"):
        raise KeyError("the person let go")
    assert not env.robot.is_in_control
    with env.guiding("robot"):
        assert env.robot.guiding_mode == ([True] * 6, True)
    with pytest.raises(InvalidInput, match="guiding: mode must be one of"), env.guiding("free"):
        pass


def test_record_demonstration_on_the_fake_robot(fake):
    cap = np.array([0.3, 0.1, 0.0, 1.0, 0.0, 0.0, 0.0])
    env = FrankyEnvironment.connect("robot", lambda: {"cap": cap})
    demo = record_demonstration(env, 0.2, rate=50.0, label="still")
    assert demo.n_samples == 11 and demo.dt == pytest.approx(0.02) and demo.label == "still"
    np.testing.assert_allclose(demo.objects["cap"], np.repeat(cap[None], 11, axis=0))
    assert not env.robot.is_in_control


def test_robots_module_imports_without_franky(monkeypatch):
    monkeypatch.setitem(sys.modules, "franky", None)
    assert robots_franky.twist_from_tangent(np.r_[0, 0, 0, 1.0, 0, 0, 0], np.zeros(6))[0].shape == (3,)


def test_cli_record_on_the_fake_robot(fake, tmp_path, capsys):
    from skillseq import cli
    from skillseq.demonstration import load_demonstrations
    objects = tmp_path / "objects.json"
    objects.write_text('{"objects": {"cap": [0.5, 0.0, 0.1, 1, 0, 0, 0]}}')
    out = tmp_path / "grasp.demos"
    arguments = ["record", "--robot", "robot", "--duration", "0.1", "--objects", str(objects), "-o", str(out)]
    assert cli.main(arguments + ["--count", "2", "--label", "top"]) == 0
    assert cli.main(arguments + ["--append"]) == 0
    demos = load_demonstrations(out)
    assert [demo.n_samples for demo in demos] == [6, 6, 6] and [demo.label for demo in demos] == ["top", "top", None]
    np.testing.assert_allclose(demos[0].objects["cap"][0], [0.5, 0.0, 0.1, 1, 0, 0, 0])
    assert "3 demonstrations in" in capsys.readouterr().out


def test_cli_record_with_a_pose_source_callable(fake, tmp_path):
    from skillseq import cli
    from skillseq.demonstration import load_demonstrations
    out = tmp_path / "grasp.demos"
    assert cli.main(["record", "--robot", "robot", "--duration", "0.06", "--rate", "100", "--pose-source",
                     "tests.robots.fake_franky:camera", "--guiding", "none", "-o", str(out)]) == 0
    demo, = load_demonstrations(out)
    assert demo.n_samples == 7 and demo.dt == pytest.approx(0.01)
    np.testing.assert_allclose(demo.objects["cap"], np.repeat([fake_franky.camera()["cap"]], 7, axis=0))


@pytest.mark.parametrize("extra, message", [
    (["--count", "0"], "--count: must be at least 1"),
    (["--objects", "missing.json"], "missing.json"),
    (["--pose-source", "nomodule"], "--pose-source: expected MODULE:FUNCTION"),
    (["--pose-source", "json:nofunction"], "--pose-source: cannot load 'json:nofunction'"),
])
def test_cli_record_bad_input(fake, tmp_path, capsys, extra, message):
    from skillseq import cli
    status = cli.main(["record", "--robot", "robot", "--duration", "0.1", "-o", str(tmp_path / "x.demos"), *extra])
    assert status == 2
    error = capsys.readouterr().err
    assert error.startswith("skillseq: error:") and message in error and error.count("\n") == 1


def test_cli_record_reports_robot_errors_with_status_1(fake, tmp_path, capsys, monkeypatch):
    from skillseq import cli

    def refuse(*args, **kwargs):
        raise fake.CommandException("libfranka: Connection refused")
    monkeypatch.setattr(fake, "Robot", refuse)
    status = cli.main(["record", "--robot", "10.0.0.9", "--duration", "0.1", "-o", str(tmp_path / "x.demos")])
    assert status == 1
    assert "connecting to the robot at 10.0.0.9: CommandException: libfranka: Connection refused" in capsys.readouterr().err


def test_cli_record_without_the_extra(monkeypatch, tmp_path, capsys):
    from skillseq import cli
    monkeypatch.setitem(sys.modules, "franky", None)
    assert cli.main(["record", "--robot", "r", "--duration", "1", "-o", str(tmp_path / "x.demos")]) == 2
    assert "pip install 'skillseq[franka]'" in capsys.readouterr().err


def test_move_to_sets_pose_and_opening_and_checks_first(fake):
    env = FrankyEnvironment.connect("robot", controller=ControllerOptions(move_dynamics_factor=0.05))
    target = np.array([0.45, 0.05, 0.40, 0.0, 1.0, 0.0, 0.0, 0.03])
    reached = env.move_to(target)
    np.testing.assert_allclose(reached[:3], target[:3], atol=1e-12)
    assert reached[7] == pytest.approx(0.03) and env.gripper.commands[-1] == ("grasp", pytest.approx(0.03))
    assert env.robot.motions[-1].relative_dynamics_factor == 0.05
    n_motions = len(env.robot.motions)
    with pytest.raises(InvalidInput, match=r"gripper opening 0\.0900 m outside"):
        env.move_to(np.r_[target[:7], 0.09])
    assert len(env.robot.motions) == n_motions


def test_arm_without_gripper_reports_the_configured_opening(fake):
    env = FrankyEnvironment.connect("robot", gripper=False)
    assert env.gripper is None and env.observe().robot[7] == 0.0
    result = env.track(straight_reference(env.robot_state(), [0.0, 0.0, 0.01], gripper=0.05))   # opening ignored
    assert result.info["gripper"] == []


# -- closed loop: track(reference, until=n) --------------------------------------------------------------------

def _on_the_line(states: np.ndarray, start: np.ndarray, offset) -> np.ndarray:
    """Fractions along the straight line start → start + offset of the measured positions (checked on it)."""
    direction = np.asarray(offset, dtype=float) / np.linalg.norm(offset)
    offsets = states[:, :3] - start[:3]
    along = offsets @ direction
    np.testing.assert_allclose(offsets, np.outer(along, direction), atol=1e-12)
    return along / np.linalg.norm(offset)


@pytest.mark.parametrize("mode", ["waypoints", "impedance"])
def test_track_until_returns_on_the_way_and_the_next_reference_takes_over(fake, mode):
    env = FrankyEnvironment.connect("robot", controller=ControllerOptions(mode=mode, waypoint_period=0.02, settle=0.05))
    start = env.robot_state()
    offset = [0.04, 0.02, -0.03]
    reference = straight_reference(start, offset, n=21)
    first = env.track(reference, until=8)
    assert first.states.shape == (8, 8) and first.info["errors"].shape == (8,)
    np.testing.assert_allclose(first.states[0], start, atol=1e-12)
    along = _on_the_line(first.states, start, offset)
    assert np.all(np.diff(along) >= -1e-12) and along[-1] < 8 / 20 + 1e-9
    # the motion was left running towards the rest of the reference: nothing stopped it
    assert env.robot.is_in_control and env.robot.stopped == 0
    motion = env.robot.motions[-1]
    if mode == "impedance":            # its target: sample 8, where the next reference starts
        np.testing.assert_allclose(motion.reference.target.translation, reference.states[8, :3], atol=1e-12)
    else:                              # the waypoints run to the reference's end
        np.testing.assert_allclose(motion.waypoints[-1].target.pose.end_effector_pose.translation,
                                   reference.states[-1, :3], atol=1e-12)
    rest = Reference(states=reference.states[8:], velocities=reference.velocities[8:], dt=reference.dt, skill="line",
                     position=0)
    second = env.track(rest)
    assert second.states.shape == (13, 8) and len(env.robot.motions) == 2
    assert np.all(_on_the_line(second.states, start, offset) >= along[-1] - 1e-12)
    assert second.info["final_error"] < 1e-9
    assert not env.robot.is_in_control
    assert env.robot.stopped == (1 if mode == "impedance" else 0)      # the impedance motion ends by a stop


def test_track_until_is_checked_before_the_robot_moves(fake):
    env = FrankyEnvironment.connect("robot")
    reference = straight_reference(env.robot_state(), [0.02, 0.0, 0.0], n=11)
    for bad in (0, 12, -1, 2.5, True, "3"):
        with pytest.raises(InvalidInput, match=r"^until: expected an integer in 1\.\.11"):
            env.track(reference, until=bad)
    assert env.robot.motions == []
    result = env.track(reference, until=11)                  # the whole reference, as until=None
    assert result.states.shape == (11, 8) and not env.robot.is_in_control


def test_a_gripper_command_running_at_until_is_carried_to_the_next_reference(fake):
    env = FrankyEnvironment.connect("robot", controller=ControllerOptions(waypoint_period=0.02))
    opening = np.r_[np.full(7, 0.08), np.full(14, 0.03)]           # closes at sample 7, the last one measured
    reference = straight_reference(env.robot_state(), [0.0, 0.0, -0.02], n=21, gripper=opening)
    first = env.track(reference, until=8)
    assert first.info["gripper"] == [(7, "grasp", 0.03, None)]       # sent, not waited for
    rest = Reference(states=reference.states[8:], velocities=reference.velocities[8:], dt=reference.dt, skill="line",
                     position=0)
    second = env.track(rest)
    # the same command, its sample counted from the new reference's start, now with its result; no second grasp
    assert second.info["gripper"] == [(-1, "grasp", 0.03, True)]
    assert env.gripper.commands == [("grasp", 0.03)]


def test_move_to_and_guiding_stop_an_impedance_motion_left_running(fake):
    env = FrankyEnvironment.connect("robot", controller=ControllerOptions(mode="impedance"))
    start = env.robot_state()
    env.track(straight_reference(start, [0.0, 0.02, 0.0], n=11), until=4)
    assert env.robot.is_in_control and env.robot.stopped == 0
    env.move_to(start[:7])                                         # a pose motion cannot take over from torques
    assert env.robot.stopped == 1 and isinstance(env.robot.motions[-1], fake.CartesianMotion)
    np.testing.assert_allclose(env.robot_state()[:3], start[:3], atol=1e-12)
    env.track(straight_reference(env.robot_state(), [0.0, 0.02, 0.0], n=11), until=4)
    with env.guiding("none"):
        assert not env.robot.is_in_control
    assert env.robot.stopped == 2


def test_closed_loop_execute_runs_on_the_robot(fake):
    """``execute(..., replan=ReplanOptions(hz))`` through FrankyEnvironment: one motion per re-observation, each
    taking over from the last without a stop, and the grasp ends where Alg. 2's does."""
    import skillseq as ss
    from tests import pick_place as pp

    task = ss.Task.compose([pp.grasp_skill()])
    state = pp.random_situation(np.random.default_rng(27))
    env = FrankyEnvironment.connect("robot", lambda: {"cap": state.objects["cap"]}, gripper=False,
                                    controller=ControllerOptions(max_speed=2.0, max_angular_speed=5.0))
    env.move_to(state.robot)
    moves = len(env.robot.motions)
    result = ss.execute(task, env, replan=ss.ReplanOptions(hz=10))
    grasp = result.steps[0]
    assert grasp.cycles and len(env.robot.motions) - moves == len(grasp.cycles) + 1
    assert env.robot.stopped == 0 and all(cycle.jump < 1e-12 for cycle in grasp.cycles)
    assert grasp.result.states.shape == grasp.reference.states.shape
    env.move_to(state.robot)
    calm = ss.execute(task, env, replan=None)                    # Alg. 2 from the same start
    assert np.linalg.norm(result.final_state.robot[:3] - calm.final_state.robot[:3]) < 0.005


def test_a_late_state_read_is_not_reported_as_tracking_error(fake):
    """The client is descheduled for 100 ms mid-motion (a busy machine): the robot's own motion generator moves
    on meanwhile, and the states at the instants the client missed are interpolated between the reads around
    them, not taken from the late read (which would add speed × delay = 15 mm of 'error'). (In impedance mode
    the client streams the target, so a stalled client does make the robot lag: that error is real.)"""
    env = FrankyEnvironment.connect("robot", controller=ControllerOptions(waypoint_period=0.02))
    offset = [0.06, 0.0, 0.0]
    reference = straight_reference(env.robot_state(), offset, n=21)           # 0.15 m/s for 0.4 s
    calm = env.track(reference)
    back = Reference(states=reference.states[::-1].copy(), velocities=reference.velocities, dt=reference.dt,
                     skill="line", position=0)
    env.track(back)
    env.robot.stall = (12, 100)
    stalled = env.track(reference)
    assert stalled.states.shape == calm.states.shape
    # the fake follows the line exactly: only the reads' millisecond ticks separate measurement from reference
    assert calm.info["max_error"] < 0.001 and stalled.info["max_error"] < 0.001
