"""Sequence selection (skillseq.selection) on the synthetic grasp → place library of tests/pick_place.py.

The known answer is written from the task, not from the library: the cap ends on the plate only if it is
grasped and then placed, so for the goal "cap at plate ∘ REST" the best sequence is grasp·place; place
cannot start with an empty hand away from the cap, grasp alone leaves the cap where it is.

place is learned here from 40 demonstrations (tests/pick_place.py's 14 leave 3–4 per initial component: the
χ² test of a held start then rejects valid starts in the plate and world frames, where the demonstrations
started anywhere on the table and a few samples fit that spread far too tightly; docs/selection.md).
"""

from __future__ import annotations

import json
from dataclasses import replace
from functools import cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import skillseq as ss
from skillseq.cli import main
from skillseq.errors import InvalidInput, UnknownFrame
from skillseq import synthetic
from skillseq.geometry import frames
from tests import pick_place


@cache
def place_skill() -> ss.Skill:
    demonstrations = pick_place.place_demonstrations(40, (synthetic.TOP, synthetic.SIDE), seed=2)
    return ss.Skill.learn("place", demonstrations, frames=["cap", "plate"], n_components=10, seed=0, branches=2)


@pytest.fixture(scope="module")
def library() -> ss.SkillLibrary:
    return ss.SkillLibrary([pick_place.grasp_skill(), place_skill()])


def plate_goal(state: ss.State, tolerance: float = 0.01) -> ss.Goal:
    """The cap resting on the plate: plate pose ∘ REST (orientation free)."""
    return ss.Goal(objects={"cap": ss.ObjectGoal(frames.compose(state.objects["plate"], pick_place.REST), tolerance)})


@pytest.mark.parametrize("seed", range(8))
def test_the_cap_on_the_plate_needs_grasp_then_place(library: ss.SkillLibrary, seed: int) -> None:
    state = pick_place.random_situation(np.random.default_rng(100 + seed))
    selection = library.select(state, plate_goal(state), max_length=3)
    assert len(selection) >= 1
    assert selection[0].names == ("grasp", "place")
    scores = [candidate.log_likelihood for candidate in selection]
    assert scores == sorted(scores, reverse=True)
    best = selection[0]
    assert best.task.names == ("grasp", "place")
    # the plan ends in a final component of place and the robot goal is a state (8,)
    assert best.task.model.provenance[best.final_component].skill == "place"
    assert best.final_component in best.task.model.final_components
    assert best.robot_goal.shape == (8,)
    # place alone is pruned by its precondition (the hand is empty and away from the cap)
    assert selection.counts.precondition > 0
    # the composed task is ready to plan from the same state
    plan = best.task.plan(state, goal=best.robot_goal)
    assert [segment.skill for segment in plan.segments] == ["grasp", "place"]


def test_a_goal_no_sequence_reaches_within_the_length_gives_no_candidate(library: ss.SkillLibrary) -> None:
    state = pick_place.random_situation(np.random.default_rng(7))
    assert len(library.select(state, plate_goal(state), max_length=1)) == 0
    # a goal far from the plate: nothing moves the cap there
    far = ss.Goal(objects={"cap": ss.ObjectGoal(np.array([2.0, 2.0, 1.0, 1, 0, 0, 0]), 0.01)})
    assert len(library.select(state, far, max_length=3)) == 0


def test_prefixes_are_composed_once_and_reused(library: ss.SkillLibrary) -> None:
    rng = np.random.default_rng(3)
    first_state, second_state = pick_place.random_situation(rng), pick_place.random_situation(rng)
    library.select(first_state, plate_goal(first_state), max_length=3)
    second = library.select(second_state, plate_goal(second_state), max_length=3)
    assert second.counts.composed == 0 and second.counts.cached > 0
    # the cached task is the one Task.compose builds (same model size and junction costs)
    direct = ss.Task.compose([pick_place.grasp_skill(), place_skill()])
    cached = library.task(("grasp", "place"))
    assert cached.model.n_components == direct.model.n_components
    np.testing.assert_allclose(cached.junctions[0].costs, direct.junctions[0].costs)


def test_identical_skills_cannot_be_told_apart(library: ss.SkillLibrary) -> None:
    grasp = pick_place.grasp_skill()
    twins = ss.SkillLibrary([grasp, replace(grasp, name="grasp_twin"), place_skill()])
    state = pick_place.random_situation(np.random.default_rng(11))
    selection = twins.select(state, plate_goal(state), max_length=2)
    scores = {candidate.names: candidate.log_likelihood for candidate in selection}
    assert ("grasp", "place") in scores and ("grasp_twin", "place") in scores
    assert scores["grasp", "place"] == pytest.approx(scores["grasp_twin", "place"], abs=1e-9)


def test_a_robot_goal_scores_no_better_than_the_unpruned_plan(library: ss.SkillLibrary) -> None:
    rng = np.random.default_rng(5)
    state = pick_place.random_situation(rng)
    goal = pick_place.place_goal(state.objects["plate"], pick_place.INSTANCES["top"])
    selection = library.select(state, goal, max_length=2)
    best = selection[0]
    assert best.names == ("grasp", "place")
    np.testing.assert_allclose(best.robot_goal, goal)
    # pruning removes paths, it never adds any: the score is at most the whole composed model's plan
    plan = best.task.plan(state, goal=goal)
    assert best.log_likelihood <= plan.log_likelihood + 1e-6 * abs(plan.log_likelihood)   # the product iterates to 1e-9
    assert best.goal_log_likelihood == 0.0


def test_goal_records_round_trip() -> None:
    goal = ss.Goal(robot=np.r_[0.4, 0, 0.3, 1, 0, 0, 0, 0.08],
                   objects={"cap": ss.ObjectGoal(np.array([0.1, 0.2, 0.3, 1, 0, 0, 0]), 0.02, 0.1)})
    again = ss.Goal.from_record(json.loads(json.dumps(goal.to_record())))
    np.testing.assert_array_equal(again.robot, goal.robot)
    assert again.objects["cap"].position_tolerance == 0.02 and again.objects["cap"].orientation_tolerance == 0.1
    assert again.objects["cap"].tolerance_covariance.shape == (6, 6)
    assert ss.ObjectGoal(np.array([0, 0, 0, 1, 0, 0, 0])).tolerance_covariance.shape == (3, 3)


@pytest.mark.parametrize("record, message", [
    ({}, "give the final robot state"),
    ({"robot": [0, 0, 0]}, "goal.robot"),
    ({"objects": {"cap": {"pose": [0, 0, 0, 2, 0, 0, 0]}}}, "quaternion"),
    ({"objects": {"cap": {"pose": [0, 0, 0, 1, 0, 0, 0], "position_tolerance": -1}}}, "position_tolerance"),
    ({"objects": {"cap": {"pose": [0, 0, 0, 1, 0, 0, 0], "colour": "red"}}}, "unknown field"),
    ({"objects": {"r": {"pose": [0, 0, 0, 1, 0, 0, 0]}}}, "robot/global frame"),
    ({"target": [1]}, "unknown field"),
    ("cap", "expected an object"),
])
def test_bad_goals_name_the_field(record, message: str) -> None:
    with pytest.raises(InvalidInput, match=message):
        ss.Goal.from_record(record)


def test_bad_libraries_and_arguments(library: ss.SkillLibrary) -> None:
    grasp = pick_place.grasp_skill()
    state = pick_place.random_situation(np.random.default_rng(1))
    with pytest.raises(InvalidInput, match="empty"):
        ss.select_sequence([], state, plate_goal(state))
    with pytest.raises(InvalidInput, match="unique"):
        ss.select_sequence([grasp, grasp], state, plate_goal(state))
    with pytest.raises(InvalidInput, match="no condition models"):
        ss.select_sequence([replace(grasp, conditions=None)], state, plate_goal(state))
    with pytest.raises(InvalidInput, match="not a skillseq.Skill"):
        ss.select_sequence([grasp, "place"], state, plate_goal(state))
    with pytest.raises(InvalidInput, match="max_length"):
        library.select(state, plate_goal(state), max_length=0)
    with pytest.raises(InvalidInput, match="State"):
        library.select({"robot": state.robot}, plate_goal(state))
    with pytest.raises(UnknownFrame, match="valve"):
        library.select(state, ss.Goal(objects={"valve": ss.ObjectGoal(np.array([0, 0, 0, 1, 0, 0, 0]))}))
    with pytest.raises(InvalidInput, match="significance"):
        ss.SelectionOptions(significance=0.0)
    with pytest.raises(InvalidInput, match="own options"):
        ss.select_sequence(library, state, plate_goal(state), options=ss.SelectionOptions(significance=0.01))


def _write(path, record) -> str:
    path.write_text(json.dumps(record))
    return str(path)


def test_cli_select_prints_the_ranked_candidates(tmp_path, capsys) -> None:
    grasp, place = pick_place.grasp_skill().save(tmp_path / "grasp.skill"), place_skill().save(
        tmp_path / "place.skill")
    state = pick_place.random_situation(np.random.default_rng(100))
    state_file = _write(tmp_path / "state.json", {"robot": state.robot.tolist(),
                                                  "objects": {k: v.tolist() for k, v in state.objects.items()}})
    goal_file = _write(tmp_path / "goal.json", plate_goal(state).to_record())
    assert main(["select", str(grasp), str(place), "--state", state_file, "--goal", goal_file,
                 "--max-length", "3"]) == 0
    out = capsys.readouterr().out
    assert "| 1 | grasp place |" in out
    # no candidate within one skill: one error line, status 2
    assert main(["select", str(grasp), str(place), "--state", state_file, "--goal", goal_file,
                 "--max-length", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("skillseq: error:") and "reaches this goal" in err[0]
    bad_goal = _write(tmp_path / "bad.json", {"objects": {"cap": {"pose": [1, 2]}}})
    assert main(["select", str(grasp), "--state", state_file, "--goal", bad_goal]) == 2
    assert "objects['cap']" in capsys.readouterr().err


unit = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1)


@settings(max_examples=50, deadline=None)
@given(position=st.lists(st.floats(-2, 2), min_size=3, max_size=3), quaternion=unit,
       sigma_p=st.floats(1e-4, 1.0), sigma_q=st.one_of(st.none(), st.floats(1e-3, 3.0)))
def test_object_goals_round_trip_and_their_tolerance_is_the_stated_covariance(position, quaternion, sigma_p,
                                                                              sigma_q) -> None:
    pose = np.r_[position, np.asarray(quaternion) / np.linalg.norm(quaternion)]
    goal = ss.Goal(objects={"cap": ss.ObjectGoal(pose, sigma_p, sigma_q)})
    again = ss.Goal.from_record(json.loads(json.dumps(goal.to_record())))
    np.testing.assert_allclose(again.objects["cap"].pose, pose, atol=1e-12)
    expected = np.diag([sigma_p ** 2] * 3 + ([] if sigma_q is None else [sigma_q ** 2] * 3))
    np.testing.assert_allclose(again.objects["cap"].tolerance_covariance, expected)


def test_the_start_is_scored_without_the_robot_frame():
    """Frame r is ξ_1 itself for the first skill: its factors are dropped from the start term's Gaussians
    (selection.library.start_model), except where a component has no other factor."""
    from skillseq.selection.library import start_model

    skill = ss.Skill.learn("grasp_r", pick_place.grasp_demonstrations(), frames=["cap", "r"], n_components=6, seed=0,
                           branches=2)
    model = skill.model
    r = model.frames.index("r")
    state = pick_place.random_situation(np.random.default_rng(7))
    start = start_model(model)
    assert not np.any(start.factor_frames == r)
    # the same Gaussians as a model built with the cap factors only
    cap = model.frames.index("cap")
    column = [int(np.flatnonzero(row == cap)[0]) for row in model.factor_frames]
    rows = np.arange(model.n_components)
    only_cap = replace(model, factor_frames=model.factor_frames[rows, column][:, None],
                       factor_means=model.factor_means[rows, column][:, None],
                       factor_covariances=model.factor_covariances[rows, column][:, None])
    poses = state.frame_poses(model.frames)
    for got, expected in zip(start.global_gaussians(poses), only_cap.global_gaussians(poses)):
        np.testing.assert_allclose(got, expected, atol=1e-12)
    # with the r factors the start term is the tautology the selection must not count: ξ_1 sits at r's origin
    initial = model.initial_components
    with_r = ss.stats.gaussian.log_density_table(state.robot[None], *[a[initial] for a in model.global_gaussians(poses)])
    without = ss.stats.gaussian.log_density_table(state.robot[None], *[a[initial] for a in start.global_gaussians(poses)])
    assert with_r.max() > without.max()
    # a component whose only factor is r keeps it
    lone = replace(model, factor_frames=np.where(np.arange(model.factor_frames.shape[1])[None] == 0, r, -1)
                   * np.ones_like(model.factor_frames))
    np.testing.assert_array_equal(start_model(lone).factor_frames, lone.factor_frames)
