"""Alg. 2 end to end in the kinematic world: grasp a cap from the top or the side, then place it on a plate."""

import numpy as np
import pytest

import skillseq as ss
from skillseq.errors import InfeasibleHorizon, InvalidInput
from skillseq.geometry import frames, manifold
from tests import pick_place as pp
from tests.kinematic_env import KinematicEnvironment

DISPLACEMENT = np.array([0.08, -0.05, 0.0])   # someone moves the plate while the robot holds the cap
PLACED = 0.01                                 # metres: the cap counts as placed this close to its rest pose


@pytest.fixture(scope="module")
def task():
    return ss.Task.compose([pp.grasp_skill(), pp.place_skill()])


def _placement_error(env: KinematicEnvironment) -> float:
    rest = frames.compose(env.objects["plate"], pp.REST)
    return float(np.linalg.norm(env.objects["cap"][:3] - rest[:3]))


def _grip(state: ss.State) -> np.ndarray:
    return frames.to_local(state.objects["cap"], state.robot[:7])


def _move_plate(env: KinematicEnvironment) -> None:
    env.move("plate", DISPLACEMENT)


@pytest.mark.parametrize("label, seed", [("top", 21), ("side", 22)])
def test_the_task_succeeds_with_the_grasp_the_goal_asks_for(task, label, seed):
    state = pp.random_situation(np.random.default_rng(seed))
    instance = pp.INSTANCES[label]
    env = KinematicEnvironment(state)
    assert isinstance(env, ss.Environment)
    result = ss.execute(task, env, goal=pp.place_goal(state.objects["plate"], instance))
    assert _placement_error(env) < PLACED
    assert not env.held                                            # released
    # the cap was held with the instance's grip when place started
    grip = _grip(result.steps[1].state)
    assert np.linalg.norm(grip[:3] - instance.grasp[:3]) < 0.005
    assert [step.skill for step in result.steps] == ["grasp", "place"]
    for step, segment in zip(result.steps, result.plan.segments):
        assert step.reference.states.shape == (segment.n_steps, 8) and step.reference.dt == 0.02
        np.testing.assert_allclose(step.reference.states[0], step.state.robot, atol=1e-12)   # LQT from the observation
        np.testing.assert_array_equal(step.segment.original, segment.original)
        assert step.position_error.max() < 1e-12 and step.orientation_error.max() < 1e-6   # the world follows exactly
        assert set(step.timings) == {"observe", "gaussians", "lqt", "track"}
    assert result.steps[0].deviation < 1e-9                        # skill 1 is evaluated at the planning state
    assert result.steps[1].deviation < 0.005                       # the grasp went as Γ_1T predicted
    assert env.n_observed == 3 and env.n_tracked == 2              # x_1, before place, after the task
    assert result.replans == () and result.max_position_error < 1e-12
    np.testing.assert_array_equal(result.final_state.objects["cap"], env.objects["cap"])


def test_re_observation_places_the_cap_on_a_displaced_plate_and_blind_execution_does_not(task):
    """The paper's claim (§V-B.2): tracking s* without observing the state before each skill fails."""
    state = pp.random_situation(np.random.default_rng(23))
    goal = pp.place_goal(state.objects["plate"], pp.INSTANCES["top"])
    observing = KinematicEnvironment(state, disturbances={1: _move_plate})
    result = ss.execute(task, observing, goal)
    assert _placement_error(observing) < PLACED
    assert result.steps[1].deviation == pytest.approx(np.linalg.norm(DISPLACEMENT), abs=0.005)
    blind = KinematicEnvironment(state, disturbances={1: _move_plate})
    blind_result = ss.execute(task, blind, goal, reobserve=False)
    assert _placement_error(blind) > 0.8 * np.linalg.norm(DISPLACEMENT)     # put down where the plate was
    assert blind.n_observed == 2 and blind_result.steps[1].deviation is None
    # without a disturbance both agree: the plan's prediction is right
    undisturbed = KinematicEnvironment(state)
    ss.execute(task, undisturbed, goal, reobserve=False)
    assert _placement_error(undisturbed) < PLACED


def test_replanning_runs_only_when_the_observation_deviates(task):
    state = pp.random_situation(np.random.default_rng(24))
    goal = pp.place_goal(state.objects["plate"], pp.INSTANCES["side"])
    env = KinematicEnvironment(state, disturbances={1: _move_plate})
    result = ss.execute(task, env, goal, replan_threshold=0.03)
    assert [step.replanned for step in result.steps] == [False, True] and len(result.replans) == 1
    suffix_plan = result.replans[0]
    assert [segment.skill for segment in suffix_plan.segments] == ["place"]
    assert suffix_plan.horizon == result.plan.segments[1].n_steps
    assert result.steps[1].segment.position == 1
    np.testing.assert_array_equal(result.steps[1].segment.original, suffix_plan.segments[0].original)
    assert _placement_error(env) < PLACED
    calm = ss.execute(task, KinematicEnvironment(state), goal, replan_threshold=0.03)
    assert not any(step.replanned for step in calm.steps) and calm.replans == ()
    with pytest.raises(InvalidInput, match="replan_threshold: needs reobserve=True"):
        ss.execute(task, KinematicEnvironment(state), goal, reobserve=False, replan_threshold=0.03)


def test_execution_is_deterministic_and_passes_lqt_options(task):
    state = pp.random_situation(np.random.default_rng(25))
    goal = pp.place_goal(state.objects["plate"], pp.INSTANCES["top"])
    first = ss.execute(task, KinematicEnvironment(state), goal)
    second = ss.execute(task, KinematicEnvironment(state), goal)
    for a, b in zip(first.steps, second.steps):
        np.testing.assert_array_equal(a.reference.states, b.reference.states)
    stiff = ss.execute(task, KinematicEnvironment(state), goal, tracking=ss.TrackingOptions(control_weight=1e-2))
    assert not np.array_equal(stiff.steps[0].reference.states, first.steps[0].reference.states)


def test_a_plan_that_stops_before_the_last_skill_is_not_executed(task):
    state = pp.random_situation(np.random.default_rng(3))
    env = KinematicEnvironment(state)
    with pytest.raises(InfeasibleHorizon, match="the plan ends inside skill 'grasp'"):
        ss.execute(task, env, pp.held_state(state.objects["cap"], pp.INSTANCES["top"]),
                   horizon=task.skills[0].model.mean_length, restrict_final=False)
    assert env.n_tracked == 0


def test_an_environment_reporting_the_wrong_number_of_states_is_named(task):
    class Short(KinematicEnvironment):
        def track(self, reference):
            result = super().track(reference)
            return ss.TrackResult(states=result.states[:-1])

    state = pp.random_situation(np.random.default_rng(26))
    with pytest.raises(InvalidInput, match="Short.track: reported .* robot states for a reference of"):
        ss.execute(task, Short(state), pp.place_goal(state.objects["plate"], pp.INSTANCES["top"]))


# ---------------------------------------------------------------------------------------------------
# closed loop: re-observe and re-plan while a skill runs

PUSH = np.array([0.0, 0.07, 0.0])      # beyond GRASP_RADIUS: a grasp at the old place misses the cap


def _pushed_cap(task, state, fraction):
    """Pushes of the cap after ``fraction`` of the planned grasp (the robot still approaching)."""
    plan = task.plan(state, pp.place_goal(state.objects["plate"], pp.INSTANCES["top"]))
    sample = int(fraction * plan.segments[0].n_steps)
    return {sample: lambda env: env.move("cap", PUSH)}


def _max_step(states):
    return float(np.max(np.linalg.norm(np.diff(states[:, :3], axis=0), axis=1)))


def test_closed_loop_grasps_a_cap_pushed_during_the_approach_and_between_skill_observation_does_not(task):
    state = pp.random_situation(np.random.default_rng(27))
    goal = pp.place_goal(state.objects["plate"], pp.INSTANCES["top"])
    closed = KinematicEnvironment(state, pushes=_pushed_cap(task, state, 0.3))
    result = ss.execute(task, closed, goal, replan=ss.ReplanOptions(hz=10))
    assert _placement_error(closed) < PLACED
    grasp = result.steps[0]
    assert grasp.cycles and all(cycle.latency < 1.0 for cycle in grasp.cycles)
    assert [c.moved for c in grasp.cycles if c.moved] == [("cap",)]       # followed once, then frozen
    # the reference continues without a jump at every hand-over, and the extra 7 cm are travelled smoothly
    undisturbed = ss.execute(task, KinematicEnvironment(state), goal)
    for step, calm in zip(result.steps, undisturbed.steps):
        assert all(cycle.jump < 1e-12 for cycle in step.cycles)
        assert _max_step(step.reference.states) < 3 * _max_step(calm.reference.states) + 1e-3
    assert closed.n_samples == sum(len(step.reference.states) for step in result.steps)
    assert len(result.steps[0].result.states) == len(grasp.reference.states) == len(grasp.means)
    # the paper's Alg. 2 (re-observation between skills only) closes the gripper where the cap was
    between = KinematicEnvironment(state, pushes=_pushed_cap(task, state, 0.3))
    ss.execute(task, between, goal)
    assert _placement_error(between) > 0.05 and between.n_tracked == 2


def test_closed_loop_in_a_calm_world_does_what_alg_2_does(task):
    state = pp.random_situation(np.random.default_rng(28))
    goal = pp.place_goal(state.objects["plate"], pp.INSTANCES["side"])
    env = KinematicEnvironment(state)
    result = ss.execute(task, env, goal, replan=ss.ReplanOptions(hz=5))
    assert _placement_error(env) < PLACED
    period = ss.ReplanOptions(hz=5).period(task.dt)
    assert period == 10
    for step in result.steps:
        assert len(step.cycles) == (len(step.reference.states) - 1) // period
        assert all(cycle.moved == () for cycle in step.cycles)
        assert [cycle.sample for cycle in step.cycles] == [period * (i + 1) for i in range(len(step.cycles))]
    assert env.n_tracked == sum(len(step.cycles) + 1 for step in result.steps)
    # the default is the paper's Alg. 2: one track call per skill; replanning from the reference's own
    # state over the same Gaussians continues the same motion (Bellman), so both place the cap alike
    default = KinematicEnvironment(state)
    alg2 = ss.execute(task, default, goal)
    assert default.n_tracked == 2
    assert np.linalg.norm(env.objects["cap"][:3] - default.objects["cap"][:3]) < 1e-4
    for step, reference in zip(result.steps, alg2.steps):
        np.testing.assert_allclose(step.reference.states[:, :3], reference.reference.states[:, :3], atol=1e-3)


def test_closed_loop_follows_a_cap_pushed_beside_the_open_hand(task):
    # the tool is within `near` (5 cm) of the cap but the gripper is still open: the cap is not in the hand yet,
    # so its frame keeps following observations (freezing it on nearness alone closed the gripper beside it)
    state = pp.random_situation(np.random.default_rng(27))
    goal = pp.place_goal(state.objects["plate"], pp.INSTANCES["top"])
    calm = ss.execute(task, KinematicEnvironment(state), goal).steps[0].reference.states
    sample = 50
    assert np.linalg.norm(calm[sample, :3] - state.objects["cap"][:3]) < ss.ReplanOptions(hz=10).near
    assert np.all(calm[:sample, 7] > calm[0, 7] - ss.ReplanOptions(hz=10).closing)     # open until the push
    env = KinematicEnvironment(state, pushes={sample: lambda env: env.move("cap", np.array([0.0, 0.03, 0.0]))})
    result = ss.execute(task, env, goal, replan=ss.ReplanOptions(hz=10))
    assert [c.moved for c in result.steps[0].cycles if c.moved] == [("cap",)]
    assert _placement_error(env) < PLACED


def test_closed_loop_carries_the_goal_with_a_plate_moved_or_turned_during_place(task):
    # the goal was stated for the planned scene: when the plate moves while place runs, the goal keeps its pose
    # relative to the plate (as between skills), so the cap lands on the plate where it is now
    state = pp.random_situation(np.random.default_rng(27))
    goal = pp.place_goal(state.objects["plate"], pp.INSTANCES["top"])
    grasp_steps = task.plan(state, goal).segments[0].n_steps
    turn = np.array([0.0, 0.0, 0.0, np.cos(0.35), 0.0, 0.0, np.sin(0.35)])          # 40° about the plate's z

    def turned(env):
        env.objects["plate"] = frames.compose(env.objects["plate"], turn)

    for push, replan, moved in ((_move_plate, ss.ReplanOptions(hz=10), True), (_move_plate, None, False),
                                (turned, ss.ReplanOptions(hz=10), True), (turned, None, False)):
        env = KinematicEnvironment(state, pushes={grasp_steps + 30: push})
        result = ss.execute(task, env, goal, replan=replan)
        rest = frames.compose(env.objects["plate"], pp.REST)
        position = float(np.linalg.norm(env.objects["cap"][:3] - rest[:3]))
        angle = float(np.degrees(manifold.orientation_angle(env.objects["cap"], rest)))
        if replan is None:             # Alg. 2 looked before place only: the cap goes where the plate was
            assert position > 0.05 if push is _move_plate else angle > 35
        else:
            assert position < PLACED and angle < 2
            assert [c.moved for c in result.steps[1].cycles if c.moved] == [("plate",)]


def test_replan_options_are_checked(task):
    state = pp.random_situation(np.random.default_rng(29))
    goal = pp.place_goal(state.objects["plate"], pp.INSTANCES["top"])
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(InvalidInput, match="^hz: "):
            ss.ReplanOptions(hz=bad)
    with pytest.raises(InvalidInput, match="replan: expected a skillseq.execution.ReplanOptions"):
        ss.execute(task, KinematicEnvironment(state), goal, replan=10)
    with pytest.raises(InvalidInput, match="replan: .*reobserve=True"):
        ss.execute(task, KinematicEnvironment(state), goal, reobserve=False, replan=ss.ReplanOptions(hz=10))
    assert ss.ReplanOptions(hz=1000).period(0.02) == 1
    for name in ("threshold", "near", "closing", "turn"):
        with pytest.raises(InvalidInput, match=f"^{name}: "):
            ss.ReplanOptions(hz=10, **{name: -0.01})
