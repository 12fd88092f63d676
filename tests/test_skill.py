
import numpy as np
import pytest

import skillseq as ss
from skillseq import synthetic
from skillseq.errors import InvalidDemonstration, InvalidInput, InvalidModelFile, UnknownFrame
from skillseq.geometry import frames, manifold
from tests.conftest import baxter_demonstrations, dtw_pairs


@pytest.fixture(scope="module")
def reach():
    return ss.Skill.learn("reach", synthetic.approach_demonstrations(5, (synthetic.TOP,), seed=0), frames=["cap"],
                          n_components=6, seed=0)


@pytest.fixture(scope="module")
def two_way():
    demos = synthetic.approach_demonstrations(10, (synthetic.TOP, synthetic.SIDE), seed=0)
    return ss.Skill.learn("grasp", demos, frames=["cap"], n_components=8, seed=0, branches=2)


def _goal(cap, instance):
    return np.r_[frames.to_world(cap, instance.grasp), synthetic.CLOSED_WIDTH]


def test_reproduction_reaches_the_relative_goal_for_new_object_poses(reach):
    """Check 15 (single branch): within 1 cm / 0.05 rad of the demonstrated relative goal."""
    rng = np.random.default_rng(42)
    for _ in range(5):
        cap, start = synthetic.random_object_pose(rng), synthetic.random_start_state(rng)
        goal = _goal(cap, synthetic.TOP)
        rep = reach.reproduce(ss.State(start, {"cap": cap}), goal=goal)
        assert rep.states.shape == (reach.model.mean_length, 8)
        assert np.linalg.norm(rep.states[-1, :3] - goal[:3]) < 0.01
        assert manifold.orientation_angle(rep.states[-1, :7], goal[:7]) < 0.05
        np.testing.assert_allclose(rep.states[0], start, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(rep.states[:, 3:7], axis=1), 1.0, atol=1e-12)
        assert rep.components[-1] in reach.model.final_components
        assert np.all(np.diff(rep.components) >= 0)  # a left-right chain is followed in order


def test_the_goal_selects_the_matching_branch(two_way):
    """Check 15 (two branches): the final observation picks top or side, whatever the prior."""
    rng = np.random.default_rng(7)
    finals = {}
    for instance in (synthetic.TOP, synthetic.SIDE, synthetic.TOP, synthetic.SIDE):
        cap, start = synthetic.random_object_pose(rng), synthetic.random_start_state(rng)
        goal = _goal(cap, instance)
        rep = two_way.reproduce(ss.State(start, {"cap": cap}), goal=goal)
        finals.setdefault(instance.name, set()).add(int(rep.components[-1]))
        assert np.linalg.norm(rep.states[-1, :3] - goal[:3]) < 0.01
        assert manifold.orientation_angle(rep.states[-1, :7], goal[:7]) < 0.05
    assert len(finals["top"]) == len(finals["side"]) == 1
    assert finals["top"] != finals["side"]


def test_without_a_goal_the_plan_ends_in_a_final_component(two_way):
    rng = np.random.default_rng(3)
    state = ss.State(synthetic.random_start_state(rng), {"cap": synthetic.random_object_pose(rng)})
    rep = two_way.reproduce(state)
    assert rep.components[-1] in two_way.model.final_components
    assert np.isfinite(rep.log_likelihood)


def test_same_seed_same_model_and_plan():
    demos = synthetic.approach_demonstrations(6, (synthetic.TOP, synthetic.SIDE), seed=1)
    first = ss.Skill.learn("g", demos, ["cap"], 6, seed=4, branches=2)
    second = ss.Skill.learn("g", demos, ["cap"], 6, seed=4, branches=2)
    state = ss.State(synthetic.random_start_state(np.random.default_rng(0)), {"cap": demos[0].objects["cap"][0]})
    np.testing.assert_array_equal(first.reproduce(state).states, second.reproduce(state).states)


def test_skill_file_round_trip_is_exact(two_way, tmp_path):
    path = two_way.save(tmp_path / "grasp.skill")
    loaded = ss.Skill.load(path)
    assert loaded.name == "grasp" and loaded.frames == ("cap",) and loaded.dt == two_way.dt
    for name in ("factor_frames", "factor_means", "factor_covariances", "init", "trans", "exit", "duration_mean",
                 "duration_std"):
        np.testing.assert_array_equal(getattr(loaded.model, name), getattr(two_way.model, name))
    assert loaded.model.provenance == two_way.model.provenance
    assert loaded.info == two_way.info
    state = ss.State(synthetic.random_start_state(np.random.default_rng(1)), {"cap": synthetic.random_object_pose(np.random.default_rng(2))})
    np.testing.assert_array_equal(loaded.reproduce(state).states, two_way.reproduce(state).states)


def test_bad_skill_files_are_refused(two_way, tmp_path):
    good = two_way.save(tmp_path / "good.skill")
    truncated = tmp_path / "truncated.skill"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(InvalidModelFile, match="truncated.skill"):
        ss.Skill.load(truncated)
    demos_file = ss.save_demonstrations(tmp_path / "d.demos", synthetic.approach_demonstrations(1))
    with pytest.raises(InvalidModelFile, match="expected a 'skill' file"):
        ss.Skill.load(demos_file)
    with pytest.raises(InvalidModelFile, match="missing.skill"):
        ss.Skill.load(tmp_path / "missing.skill")
    # a well-formed archive whose content is not a valid model
    from skillseq import archive
    header, arrays = archive.read_archive(good, "skill", ss.skill.FILE_VERSION)
    user_header = {k: v for k, v in header.items() if k not in archive.RESERVED_KEYS}
    arrays["model/exit"] = np.ones_like(arrays["model/exit"])
    archive.write_archive(tmp_path / "bad.skill", "skill", ss.skill.FILE_VERSION, user_header, arrays)
    with pytest.raises(InvalidModelFile, match="sum to"):
        ss.Skill.load(tmp_path / "bad.skill")
    archive.write_archive(tmp_path / "newer.skill", "skill", ss.skill.FILE_VERSION + 1, user_header, arrays)
    with pytest.raises(InvalidModelFile, match=f"version {ss.skill.FILE_VERSION + 1}"):
        ss.Skill.load(tmp_path / "newer.skill")


def test_learning_input_errors_name_the_problem():
    demos = synthetic.approach_demonstrations(3, seed=0)
    with pytest.raises(UnknownFrame, match=r"demonstration 0: frame\(s\) \['peg'\]"):
        ss.Skill.learn("x", demos, ["peg"], 3)
    with pytest.raises(InvalidInput, match="names a frame twice"):
        ss.Skill.learn("x", demos, ["cap", "cap"], 3)
    with pytest.raises(InvalidInput, match="branches"):
        ss.Skill.learn("x", demos, ["cap"], 3, branches=5)
    other_rate = ss.Demonstration(robot=demos[0].robot, objects=demos[0].objects, dt=0.01)
    with pytest.raises(InvalidDemonstration, match="dt = 0.01 differs"):
        ss.Skill.learn("x", demos + [other_rate], ["cap"], 3)


def test_reproduction_needs_the_skill_frames(reach):
    with pytest.raises(UnknownFrame, match="'cap'"):
        reach.reproduce(ss.State(np.r_[0, 0, 0, 1, 0, 0, 0, 0.08], {"peg": [0, 0, 0, 1, 0, 0, 0]}))
    with pytest.raises(InvalidInput, match="goal"):
        reach.reproduce(ss.State(np.r_[0, 0, 0, 1, 0, 0, 0, 0.08], {"cap": [0, 0, 0, 1, 0, 0, 0]}), goal=np.zeros(8))


def test_baxter_leave_one_out_reproduction():
    """Learn on seven real demonstrations, reproduce the eighth from its first state to its last.

    The measured figures (K = 8 and 12, seed 0) are in docs/decisions.md ("Reaching the given goal"); the
    demonstrations differ from one another by 13.5 cm / 0.69 rad index-aligned.
    """
    demos = baxter_demonstrations()
    aligned_position, aligned_rotation, indexed_position, valve_miss = [], [], [], []
    for held in range(len(demos)):
        skill = ss.Skill.learn("valve", [d for i, d in enumerate(demos) if i != held], ["valve", "target"], 12, seed=0)
        test = demos[held]
        state = ss.State(test.robot[0], {"valve": test.objects["valve"][0], "target": test.objects["target"][0]})
        rep = skill.reproduce(state, goal=test.robot[-1], horizon=test.n_samples)
        pairs = dtw_pairs(rep.states[:, :3], test.robot[:, :3])
        aligned_position.append(np.linalg.norm(rep.states[pairs[:, 0], :3] - test.robot[pairs[:, 1], :3], axis=1).mean())
        aligned_rotation.append(manifold.orientation_angle(rep.states[pairs[:, 0], :7], test.robot[pairs[:, 1], :7]).mean())
        indexed_position.append(np.linalg.norm(rep.states[:, :3] - test.robot[:, :3], axis=1).mean())
        valve_miss.append(np.linalg.norm(rep.states[:, :3] - test.objects["valve"][0, :3], axis=1).min())
    print(f"LOO: DTW {np.mean(aligned_position):.4f} m / {np.mean(aligned_rotation):.3f} rad, "
          f"indexed {np.mean(indexed_position):.4f} m, valve miss {np.mean(valve_miss):.4f} m")
    assert np.mean(aligned_position) < 0.08
    assert np.mean(aligned_rotation) < 0.45
    assert np.mean(indexed_position) < 0.13   # below the demonstrations' own spread
    assert np.mean(valve_miss) < 0.015 and np.max(valve_miss) < 0.04


def test_decoding_a_demonstration_follows_its_branch(two_way):
    demos = synthetic.approach_demonstrations(4, (synthetic.TOP, synthetic.SIDE), seed=11)
    finals = {}
    for demo in demos:
        path = two_way.decode(demo)
        assert path.shape == (demo.n_samples,)
        finals.setdefault(demo.label, set()).add(int(path[-1]))
    assert len(finals["top"]) == len(finals["side"]) == 1 and finals["top"] != finals["side"]


def test_skill_with_the_robot_frame_evaluates_without_warnings():
    """Early components of a skill with frames {cap, r} have broad factors far apart; their product
    used to cycle (Gauss–Newton overshoot) and warn. Any warning here fails the test."""
    import warnings
    demos = synthetic.approach_demonstrations(20, (synthetic.TOP, synthetic.SIDE), seed=0)
    skill = ss.Skill.learn("grasp", demos, ["cap", "r"], 12, seed=0, branches=2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for demo in demos:
            skill.decode(demo)
