"""Alg. 2 end to end in the kinematic world: grasp a cap from the top or the side, then place it on a plate."""

import numpy as np
import pytest

import skillseq as ss
from skillseq.errors import InfeasibleHorizon, InvalidInput
from skillseq.geometry import frames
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
