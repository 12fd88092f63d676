"""The one planning path (skillseq.planning.plan): its score against eq. (3) written out term by term, and
Skill.plan / Skill.reproduce / Skill.decode / Task.plan all going through it."""

from __future__ import annotations

import numpy as np
import pytest

import skillseq as ss
from skillseq import synthetic
from skillseq.errors import InvalidInput
from skillseq.geometry import frames, manifold
from skillseq.planning import decode_components, lqt, plan_components


@pytest.fixture(scope="module")
def grasp():
    demos = synthetic.approach_demonstrations(10, (synthetic.TOP, synthetic.SIDE), seed=0)
    return ss.Skill.learn("grasp", demos, frames=["cap"], n_components=8, seed=0, branches=2), demos


def _log_normal(x, mean, covariance):
    """log N(x | μ, Σ) on R³ × S³ × R¹ with the residual Log_μ(x) (the paper's Gaussian on the manifold)."""
    residual = manifold.log(mean, x)
    _, log_det = np.linalg.slogdet(2 * np.pi * covariance)
    return -0.5 * residual @ np.linalg.solve(covariance, residual) - 0.5 * log_det


def _score(model, means, covariances, path, start, goal, restrict_final=True):
    """log P(s, ξ_1, ξ_T) of eq. (3) for the path ``path``: π, durations, transitions, the two emissions, ε."""
    with np.errstate(divide="ignore"):
        total = np.log(model.init[path[0]])
        cuts = np.flatnonzero(np.diff(path)) + 1
        starts, stops = np.r_[0, cuts], np.r_[cuts, len(path)]
        log_pmf = model.duration_log_pmf(len(path))
        for start_index, stop_index in zip(starts, stops):
            total += log_pmf[path[start_index], stop_index - start_index - 1]
        for before, after in zip(path[starts[1:] - 1], path[starts[1:]]):
            total += np.log(model.trans[before, after])
        total += _log_normal(start, means[path[0]], covariances[path[0]])
        if goal is not None:
            total += _log_normal(goal, means[path[-1]], covariances[path[-1]])
        if restrict_final:
            total += np.log(model.exit[path[-1]])
    return total


def test_plan_score_is_eq_3_of_its_path_and_no_other_path_scores_higher(grasp):
    skill, demos = grasp
    state = demos[3].state_at(0)
    world = state.frame_poses(skill.frames)
    means, covariances = skill.model.global_gaussians(world)
    goal = np.r_[frames.to_world(state.objects["cap"], synthetic.SIDE.grasp), synthetic.CLOSED_WIDTH]
    plan = plan_components(skill.model, world, state.robot, goal, condition_on_goal=False)   # the paper's plan
    assert plan.horizon == skill.model.mean_length
    np.testing.assert_array_equal(plan.means, means[plan.path])
    np.testing.assert_array_equal(plan.covariances, covariances[plan.path])
    assert plan.log_likelihood == pytest.approx(_score(skill.model, means, covariances, plan.path, state.robot, goal),
                                                rel=1e-10)
    # Other valid paths of the same length, scored with the same observations, are not more likely.
    for other_goal in (None, demos[0].robot[-1], demos[7].robot[-1]):
        other = plan_components(skill.model, world, state.robot, other_goal).path
        assert _score(skill.model, means, covariances, other, state.robot, goal) <= plan.log_likelihood + 1e-9


def test_skill_task_and_decode_plan_through_the_same_path(grasp):
    skill, demos = grasp
    state = demos[5].state_at(0)
    goal = demos[5].robot[-1]
    plan = skill.plan(state, goal, horizon=90)
    direct = plan_components(skill.model, state.frame_poses(skill.frames), state.robot, goal, 90)
    np.testing.assert_array_equal(plan.path, direct.path)
    assert plan.log_likelihood == direct.log_likelihood
    reproduction = skill.reproduce(state, goal, horizon=90)
    np.testing.assert_array_equal(reproduction.components, plan.path)
    tracked = lqt.track(plan.means, plan.covariances, state.robot, dt=skill.dt)
    np.testing.assert_array_equal(reproduction.states, tracked.states)
    task_plan = ss.Task.compose([skill]).plan(state, goal, horizon=90)
    np.testing.assert_array_equal(task_plan.path, plan.path)
    assert task_plan.log_likelihood == plan.log_likelihood
    decoded = decode_components(skill.model, state.frame_poses(skill.frames), demos[5].robot)
    np.testing.assert_array_equal(skill.decode(demos[5]), decoded.path)
    means, covariances = skill.model.global_gaussians(state.frame_poses(skill.frames))
    emissions = sum(_log_normal(x, means[k], covariances[k]) for x, k in zip(demos[5].robot, decoded.path))
    everything = _score(skill.model, means, covariances, decoded.path, demos[5].robot[0], None, restrict_final=False)
    everything -= _log_normal(demos[5].robot[0], means[decoded.path[0]], covariances[decoded.path[0]])
    assert decoded.log_likelihood == pytest.approx(everything + emissions, rel=1e-10)


def test_tracking_options_reach_the_lqt(grasp):
    skill, demos = grasp
    state = demos[2].state_at(0)
    stiff = skill.reproduce(state, tracking=ss.TrackingOptions(control_weight=1e-3))
    default = skill.reproduce(state)
    np.testing.assert_array_equal(stiff.components, default.components)
    expected = lqt.track(default.means, default.covariances, state.robot, dt=skill.dt,
                         options=ss.TrackingOptions(control_weight=1e-3))
    np.testing.assert_array_equal(stiff.states, expected.states)
    assert not np.array_equal(stiff.states, default.states)


@pytest.mark.parametrize("horizon", [0, -3, 2.5, True, float("nan"), float("inf"), "abc", 10**9, 20_001])
def test_bad_horizons_are_refused(grasp, horizon):
    skill, demos = grasp
    state = demos[0].state_at(0)
    with pytest.raises(InvalidInput, match="horizon: expected a positive integer number of time steps, at most "
                                           "MAX_HORIZON = 20000"):
        skill.plan(state, horizon=horizon)


def test_replanning_from_inside_a_segment(grasp):
    """``current=(k, e)``: s* starts in k with the remaining duration p_k(e + d) / P(d_k > e). With e = 0
    that is the plan of the model whose only initial component is k; with e > 0 the score is eq. (3) with
    that remaining duration for the first segment."""
    import dataclasses
    skill, demos = grasp
    state = demos[2].state_at(0)
    world = state.frame_poses(skill.frames)
    means, covariances = skill.model.global_gaussians(world)
    goal = demos[2].robot[-1]
    full = plan_components(skill.model, world, state.robot, goal)
    k, elapsed = full.segments[1].component, 3
    horizon = full.horizon - full.segments[1].start - elapsed
    init = np.zeros(skill.model.n_components)
    init[k] = 1.0
    entered_only = dataclasses.replace(skill.model, init=init)
    fresh = plan_components(skill.model, world, state.robot, goal, horizon, current=(k, 0))
    expected = plan_components(entered_only, world, state.robot, goal, horizon)
    np.testing.assert_array_equal(fresh.path, expected.path)
    assert fresh.log_likelihood == pytest.approx(expected.log_likelihood, rel=1e-12)
    inside = plan_components(skill.model, world, state.robot, goal, horizon, current=(k, elapsed))
    assert inside.path[0] == k and inside.horizon == horizon
    log_pmf = skill.model.duration_log_pmf(horizon + elapsed)[k]
    first = inside.segments[0].stop
    residual = log_pmf[elapsed + first - 1] - np.logaddexp.reduce(log_pmf[elapsed:])
    rest = _score(entered_only, means, covariances, inside.path, state.robot, goal)
    # _score charges the first segment its full pmf at its own length; swap in the remaining duration
    rest -= entered_only.duration_log_pmf(horizon)[k, first - 1]
    assert inside.log_likelihood == pytest.approx(rest + residual, rel=1e-10)
    with pytest.raises(InvalidInput, match="^current: "):
        plan_components(skill.model, world, state.robot, goal, horizon, current=(skill.model.n_components, 0))
    with pytest.raises(InvalidInput, match="^current: "):
        plan_components(skill.model, world, state.robot, goal, horizon, current=(k, -1))


@pytest.mark.parametrize("with_goal, restrict_final", [(True, True), (False, True), (True, False)])
def test_evaluating_only_the_observable_components_plans_as_the_full_table(with_goal, restrict_final):
    """plan_components evaluates the global Gaussians of the initial (ξ_1) and final (ξ_T) components only,
    then those on s*: the result must be the Viterbi of the full emission table of every component."""
    from skillseq.planning import hsmm_viterbi
    from skillseq.planning.plan import observation_log_emission
    from tests import pick_place as pp

    task = ss.Task.compose([pp.grasp_skill(), pp.place_skill()])
    state = pp.random_situation(np.random.default_rng(31))
    goal = pp.place_goal(state.objects["plate"], pp.INSTANCES["side"]) if with_goal else None
    model = task.model
    world = state.frame_poses(model.frames)
    plan = plan_components(model, world, state.robot, goal, restrict_final=restrict_final, condition_on_goal=False)
    means, covariances = model.global_gaussians(world)
    table = observation_log_emission(means, covariances, state.robot, goal, model.mean_length)
    expected = hsmm_viterbi(table, *model.log_parameters(), model.duration_log_pmf(model.mean_length),
                            restrict_final=restrict_final)
    np.testing.assert_array_equal(plan.path, expected.path)
    assert plan.log_likelihood == pytest.approx(expected.log_likelihood, rel=1e-12)
    np.testing.assert_allclose(plan.means, means[plan.path], atol=1e-12)
    np.testing.assert_allclose(plan.covariances, covariances[plan.path], atol=1e-12)
