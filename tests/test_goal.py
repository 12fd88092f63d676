"""A given goal is reached: the planned Gaussians' last segment is conditioned on it (planning.plan.GoalConditioning)
in Skill.plan / reproduce, Task.plan and execute; ``condition_on_goal=False`` keeps the paper's plan."""

import numpy as np
import pytest

import skillseq as ss
from skillseq import synthetic
from skillseq.errors import InvalidInput
from skillseq.geometry import frames, manifold
from skillseq.planning.plan import GoalConditioning
from skillseq.stats.product import gaussian_product
from tests import pick_place as pp
from tests.conftest import baxter_demonstrations
from tests.kinematic_env import KinematicEnvironment

MM, RAD = 1e-3, 0.01   # the goal must be reached within these


@pytest.fixture(scope="module")
def two_way():
    demos = synthetic.approach_demonstrations(10, (synthetic.TOP, synthetic.SIDE), seed=0)
    return ss.Skill.learn("grasp", demos, frames=["cap"], n_components=8, seed=0, branches=2)


def _offset_goals(n, seed):
    """Strongly rotated caps (any yaw) and goals 3 cm (rms) away from the demonstrated grasp, both branches."""
    rng = np.random.default_rng(seed)
    for i in range(n):
        cap, start = synthetic.random_object_pose(rng, max_yaw=np.pi), synthetic.random_start_state(rng)
        instance = (synthetic.TOP, synthetic.SIDE)[i % 2]
        goal = np.r_[frames.to_world(cap, instance.grasp), synthetic.CLOSED_WIDTH]
        goal[:3] += 0.03 * rng.normal(size=3) / np.sqrt(3)
        yield ss.State(start, {"cap": cap}), goal


def _end_error(states, goal):
    return np.linalg.norm(states[-1, :3] - goal[:3]), manifold.orientation_angle(states[-1, :7], goal[:7])


def _no_jump(reproduction):
    """The velocity changes no faster while turning to the goal (last segment) than at the transitions
    between components before it."""
    change = np.linalg.norm(np.diff(reproduction.velocities, axis=0), axis=1)
    last = reproduction.segments[-1].start
    return change[last:].max() <= change[:last].max()


def test_reproduction_ends_at_the_goal_and_the_paper_plan_does_not(two_way):
    misses = []
    for state, goal in _offset_goals(8, seed=5):
        rep = two_way.reproduce(state, goal=goal)
        position, rotation = _end_error(rep.states, goal)
        assert position < MM and rotation < RAD
        assert _no_jump(rep)
        np.testing.assert_allclose(rep.states[0], state.robot, atol=1e-12)
        paper = two_way.reproduce(state, goal=goal, condition_on_goal=False)
        misses.append(_end_error(paper.states, goal)[0])
        np.testing.assert_array_equal(paper.components, rep.components)     # the goal still chooses s*
    assert np.mean(misses) > 0.01      # the paper's reference ends at the final component, centimetres off


def test_baxter_held_out_goals_are_reached_without_a_jump():
    demos = baxter_demonstrations()
    for held in (2, 7):
        skill = ss.Skill.learn("valve", [d for i, d in enumerate(demos) if i != held], ["valve", "target"], 12, seed=0)
        test = demos[held]
        state = ss.State(test.robot[0], {"valve": test.objects["valve"][0], "target": test.objects["target"][0]})
        rep = skill.reproduce(state, goal=test.robot[-1], horizon=test.n_samples)
        position, rotation = _end_error(rep.states, test.robot[-1])
        assert position < MM and rotation < RAD
        assert _no_jump(rep)
        paper = skill.reproduce(state, goal=test.robot[-1], horizon=test.n_samples, condition_on_goal=False)
        assert _end_error(paper.states, test.robot[-1])[0] > 0.05


def test_plan_conditions_only_the_last_segment(two_way):
    state, goal = next(_offset_goals(1, seed=1))
    conditioned = two_way.plan(state, goal)
    paper = two_way.plan(state, goal, condition_on_goal=False)
    last = conditioned.segments[-1]
    np.testing.assert_array_equal(conditioned.means[:last.start], paper.means[:last.start])
    np.testing.assert_array_equal(conditioned.covariances[:last.stop - 1], paper.covariances[:last.stop - 1])
    # The product (eq. (1), tested against an independent optimizer in tests/stats/test_product.py) of the
    # final component's Gaussian and N(goal, Σ_g) with the default standard deviations.
    expected, _ = gaussian_product(np.stack([paper.means[-1], goal]),
                                   np.stack([paper.covariances[-1], np.diag([5e-5**2] * 3 + [2e-4**2] * 3 + [5e-5**2])]))
    np.testing.assert_allclose(conditioned.means[last.start:], np.tile(expected, (last.stop - last.start, 1)), atol=1e-12)
    assert np.linalg.norm(conditioned.means[-1, :3] - goal[:3]) < MM
    assert np.all(np.linalg.eigvalsh(conditioned.covariances[-1]) < np.linalg.eigvalsh(paper.covariances[-1]))
    loose = two_way.plan(state, goal, condition_on_goal=GoalConditioning(position_std=1.0, orientation_std=1.0,
                                                                          gripper_std=1.0))
    assert np.linalg.norm(loose.means[-1, :3] - paper.means[-1, :3]) < 1e-3   # a broad goal barely moves it


@pytest.fixture(scope="module")
def task():
    return ss.Task.compose([pp.grasp_skill(), pp.place_skill()])


def test_task_plan_and_execute_end_at_the_goal(task):
    state = pp.random_situation(np.random.default_rng(3))
    goal = pp.place_goal(state.objects["plate"], pp.INSTANCES["top"])
    goal[:3] += np.array([0.01, -0.01, 0.005])
    plan = task.plan(state, goal)
    assert np.linalg.norm(plan.means[-1, :3] - goal[:3]) < MM
    paper = task.plan(state, goal, condition_on_goal=False)
    assert np.linalg.norm(paper.means[-1, :3] - goal[:3]) > 0.005
    env = KinematicEnvironment(state)
    result = ss.execute(task, env, goal)
    position, rotation = _end_error(result.steps[-1].reference.states, goal)
    assert position < MM and rotation < RAD
    blind = ss.execute(task, KinematicEnvironment(state), goal, reobserve=False)
    assert _end_error(blind.steps[-1].reference.states, goal)[0] < MM
    unconditioned = ss.execute(task, KinematicEnvironment(state), goal, condition_on_goal=False)
    assert _end_error(unconditioned.steps[-1].reference.states, goal)[0] > 0.005


@pytest.mark.parametrize("bad, message", [({"position_std": 0.0}, "position_std"),
                                          ({"orientation_std": -1.0}, "orientation_std"),
                                          ({"enabled": "yes"}, "enabled")])
def test_bad_goal_conditioning_is_refused(bad, message):
    with pytest.raises(InvalidInput, match=message):
        GoalConditioning(**bad)


def test_bad_condition_on_goal_is_refused(two_way):
    state, goal = next(_offset_goals(1, seed=2))
    with pytest.raises(InvalidInput, match="condition_on_goal"):
        two_way.plan(state, goal, condition_on_goal="always")
