"""Condition models Γ_1, Γ_T, Γ_1T (docs/theory.md §7): frame sets, fitting, storage in skill files."""

import re

import numpy as np
import pytest

import skillseq as ss
from skillseq import archive, synthetic
from skillseq.errors import InvalidInput, InvalidModelFile
from skillseq.geometry import frames, manifold
from skillseq.models.conditions import (ConditionModels, Gaussian, condition_frames, conditions_from_record,
                                        conditions_to_record, effect_entities, effect_frames, learn_conditions)
from skillseq.stats.gaussian import CONDITION_REGULARIZATION
from tests.conftest import random_poses, random_robot_states


@pytest.fixture(scope="module")
def two_way():
    demos = synthetic.approach_demonstrations(10, (synthetic.TOP, synthetic.SIDE), seed=0)
    return demos, ss.Skill.learn("grasp", demos, frames=["cap"], n_components=8, seed=0, branches=2)


def test_frame_sets_follow_math_md_section_7():
    assert condition_frames(["cap"]) == ("cap", "g")
    assert condition_frames(["cap", "r", "g"]) == ("cap", "g")
    assert condition_frames(["peg", "r"]) == ("peg", "g")
    assert effect_frames(["cap"]) == ("cap", "r", "g")
    assert effect_frames(["cap", "g"]) == ("cap", "g", "r")
    assert effect_entities(["cap", "r", "g"]) == ("cap", "r")
    assert effect_entities(["peg", "station"]) == ("peg", "station", "r")


def test_entries_are_the_fits_of_the_local_states(rng):
    """Hand-computed: Γ entries are Karcher mean/covariance of f⁻¹_{X_p}(x) with frames at start or end."""
    n = 4
    robots = random_robot_states(rng, 2 * n)
    caps = random_poses(rng, 2 * n)
    starts = [ss.State(robots[m], {"cap": caps[m]}) for m in range(n)]
    ends = [ss.State(robots[n + m], {"cap": caps[n + m]}) for m in range(n)]
    first, last = [0, 0, 0, 2], [5, 5, 3, 3]
    gamma = learn_conditions(starts, ends, first, last, ["cap"])
    np.testing.assert_array_equal(gamma.initial_components, [0, 2])
    np.testing.assert_array_equal(gamma.final_components, [3, 5])
    assert set(gamma.precondition[0]) == {"cap", "g"} and set(gamma.effect[5]) == {"cap", "r"}
    assert set(gamma.effect[5]["cap"]) == {"cap", "r", "g"}

    # precondition of component 0: robot start in the cap frame at the start, demos 0..2
    local = frames.to_local(caps[:3], robots[:3])
    mean = ss.stats.gaussian.karcher_mean(local)
    np.testing.assert_allclose(gamma.precondition[0]["cap"].mean, mean, atol=1e-9)
    np.testing.assert_allclose(gamma.precondition[0]["cap"].covariance,
                               ss.stats.gaussian.weighted_covariance(local, mean, regularization=CONDITION_REGULARIZATION),
                               atol=1e-12)
    # a component reached by one demonstration gets exactly the regularization as covariance
    np.testing.assert_allclose(gamma.precondition[2]["g"].mean, robots[3], atol=1e-15)
    np.testing.assert_allclose(gamma.precondition[2]["g"].covariance, np.diag(CONDITION_REGULARIZATION), atol=1e-15)
    # final condition: robot end seen from the cap at the *end*
    local_end = frames.to_local(caps[n + 2:n + 4], robots[n + 2:n + 4])
    np.testing.assert_allclose(gamma.final[3]["cap"].mean, ss.stats.gaussian.karcher_mean(local_end), atol=1e-9)
    # effect: where the cap and the robot end, seen from frames at the *start*
    cap_end_from_robot_start = frames.to_local(robots[2:4, :7], caps[n + 2:n + 4])
    np.testing.assert_allclose(gamma.effect[3]["cap"]["r"].mean,
                               ss.stats.gaussian.karcher_mean(cap_end_from_robot_start), atol=1e-9)
    assert gamma.effect[3]["cap"]["r"].covariance.shape == (6, 6)
    robot_end_from_cap_start = frames.to_local(caps[2:4], robots[n + 2:n + 4])
    np.testing.assert_allclose(gamma.effect[3]["r"]["cap"].mean,
                               ss.stats.gaussian.karcher_mean(robot_end_from_cap_start), atol=1e-9)
    assert gamma.effect[3]["r"]["g"].covariance.shape == (7, 7)
    gamma.check([0, 2], [3, 5], "test")


def test_learned_grasp_conditions_describe_the_grasp(two_way):
    demos, skill = two_way
    gamma = skill.conditions
    model = skill.model
    gamma.check(model.initial_components, model.final_components, "grasp")
    assert len(model.final_components) == 2
    by_label = {}
    for demo, sequence in zip(demos, skill.training.sequences):
        by_label.setdefault(demo.label, set()).add(int(sequence[-1]))
    assert len(by_label["top"]) == len(by_label["side"]) == 1 and by_label["top"] != by_label["side"]
    for label, instance in (("top", synthetic.TOP), ("side", synthetic.SIDE)):
        (k,) = by_label[label]
        end_in_cap = gamma.final[k]["cap"].mean
        assert np.linalg.norm(end_in_cap[:3] - instance.grasp[:3]) < 0.003
        assert manifold.orientation_angle(end_in_cap[:7], instance.grasp) < 0.02
        assert abs(end_in_cap[7] - synthetic.CLOSED_WIDTH) < 1e-9
        # the cap does not move during a grasp: its end pose seen from its start pose is the identity
        still = gamma.effect[k]["cap"]["cap"]
        np.testing.assert_allclose(still.mean, frames.IDENTITY_POSE, atol=1e-9)
        np.testing.assert_allclose(still.covariance, np.diag(CONDITION_REGULARIZATION[:6]), atol=1e-12)
        # the robot's end is predicted best from the cap (the grasp pose), worst from its own start
        robot = gamma.effect[k]["r"]
        np.testing.assert_allclose(robot["cap"].mean, end_in_cap, atol=1e-12)  # cap static: start = end frame
        assert robot["cap"].pose_log_det < robot["g"].pose_log_det
        assert robot["cap"].pose_log_det < robot["r"].pose_log_det


def test_record_round_trip_is_exact(two_way):
    gamma = two_way[1].conditions
    header, arrays = conditions_to_record(gamma)
    back = conditions_from_record(header, arrays, "here")
    for kind in ("precondition", "final"):
        table, other = getattr(gamma, kind), getattr(back, kind)
        assert list(table) == list(other)
        for k in table:
            assert list(table[k]) == list(other[k])
            for p in table[k]:
                np.testing.assert_array_equal(table[k][p].mean, other[k][p].mean)
                np.testing.assert_array_equal(table[k][p].covariance, other[k][p].covariance)
    for k in gamma.effect:
        assert list(gamma.effect[k]) == list(back.effect[k])
        for o in gamma.effect[k]:
            for p in gamma.effect[k][o]:
                np.testing.assert_array_equal(gamma.effect[k][o][p].mean, back.effect[k][o][p].mean)
    with pytest.raises(InvalidInput, match="condition table 'final' lists"):
        conditions_from_record({**header, "final": header["final"][:-1]}, arrays, "here")
    with pytest.raises(InvalidInput, match="here: condition record is incomplete"):
        conditions_from_record({k: v for k, v in header.items() if k != "effect_robot"}, arrays, "here")


def test_skill_files_carry_the_conditions(two_way, tmp_path):
    skill = two_way[1]
    loaded = ss.Skill.load(skill.save(tmp_path / "grasp.skill"))
    k = int(skill.model.final_components[0])
    np.testing.assert_array_equal(loaded.conditions.effect[k]["r"]["cap"].covariance,
                                  skill.conditions.effect[k]["r"]["cap"].covariance)
    header, arrays = archive.read_archive(tmp_path / "grasp.skill", "skill", ss.skill.FILE_VERSION)
    user_header = {key: value for key, value in header.items() if key not in archive.RESERVED_KEYS}
    bad = dict(arrays)
    bad["conditions/final/covariances"] = -bad["conditions/final/covariances"]
    archive.write_archive(tmp_path / "bad.skill", "skill", ss.skill.FILE_VERSION, user_header, bad)
    with pytest.raises(InvalidModelFile, match=r"bad.skill: final\[\d+\]\['cap'\]: covariance is not symmetric positive"):
        ss.Skill.load(tmp_path / "bad.skill")
    rows = user_header["conditions"]["precondition"]
    wrong = {**user_header, "conditions": {**user_header["conditions"], "precondition": [[99 + k, p] for k, p in rows]}}
    archive.write_archive(tmp_path / "wrong.skill", "skill", ss.skill.FILE_VERSION, wrong, arrays)
    moved = sorted({99 + k for k, _ in rows})
    with pytest.raises(InvalidModelFile, match=re.escape(f"preconditions exist for components {moved}")):
        ss.Skill.load(tmp_path / "wrong.skill")
    twice = {**user_header, "conditions": {**user_header["conditions"], "precondition": [rows[0]] * len(rows)}}
    archive.write_archive(tmp_path / "twice.skill", "skill", ss.skill.FILE_VERSION, twice, arrays)
    with pytest.raises(InvalidModelFile, match=r"twice.skill: conditions.precondition\[1\]: the key .* appears twice"):
        ss.Skill.load(tmp_path / "twice.skill")
    bare = ss.Skill(name="bare", model=skill.model)
    assert ss.Skill.load(bare.save(tmp_path / "bare.skill")).conditions is None


def test_check_names_a_missing_global_frame():
    entry = Gaussian(np.r_[0, 0, 0, 1, 0, 0, 0, 0.0], np.eye(7))
    gamma = ConditionModels(precondition={0: {"cap": entry}}, final={1: {"g": entry}}, effect={1: {}})
    with pytest.raises(InvalidInput, match="precondition of component 0 lacks the global frame"):
        gamma.check([0], [1], "x")
    with pytest.raises(InvalidInput, match="but the model's final components are \\[2\\]"):
        gamma.check([0], [2], "x")
