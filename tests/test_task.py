"""Task composition and planning on learned skills: the grasp (top/side) → place task of tests/pick_place.py."""

import numpy as np
import pytest

import skillseq as ss
from skillseq import archive
from skillseq.errors import InfeasibleHorizon, InvalidInput, InvalidModelFile, UnknownFrame
from tests import pick_place as pp


@pytest.fixture(scope="module")
def grasp():
    return pp.grasp_skill()


@pytest.fixture(scope="module")
def place():
    return pp.place_skill()


@pytest.fixture(scope="module")
def task(grasp, place):
    return ss.Task.compose([grasp, place])


def _chosen_grasp(plan, grasp):
    return pp.final_labels(grasp, pp.grasp_demonstrations())[int(plan.segments[0].original[-1])]


def test_composed_model_sizes_frames_and_provenance(task, grasp, place):
    model = task.model
    n_final = len(grasp.model.final_components)
    assert n_final == 2
    assert model.n_components == grasp.model.n_components + n_final * place.model.n_components
    assert len(model.final_components) == n_final * len(place.model.final_components)
    np.testing.assert_array_equal(model.initial_components, grasp.model.initial_components)
    assert model.frames == ("cap", "plate")            # place's cap frame stays the cap: a grasp does not move it
    assert model.mean_length == grasp.model.mean_length + place.model.mean_length
    np.testing.assert_allclose(model.trans.sum(axis=1) + model.exit, 1.0, atol=1e-12)
    assert {record.skill for record in model.provenance} == {"grasp", "place"}
    assert task.names == ("grasp", "place") and len(task.junctions) == 1


def test_eq_4_joins_each_grasp_to_the_place_branch_taught_after_it(task, grasp, place):
    grasp_labels = pp.final_labels(grasp, pp.grasp_demonstrations())
    start_labels = {}
    for demo, sequence in zip(pp.place_demonstrations_for(False), place.training.sequences):
        start_labels.setdefault(int(sequence[0]), set()).add(demo.label)
    junction = task.junctions[0]
    best = junction.initial[np.argmax(junction.log_weights, axis=1)]
    for final, initial in zip(junction.final, best):
        assert start_labels[int(initial)] == {grasp_labels[int(final)]}
    np.testing.assert_allclose(np.exp(junction.log_weights).sum(axis=1), 1.0, atol=1e-12)


def test_place_components_are_where_place_itself_puts_them(task, place):
    """Check 11 on learned skills: the cap does not move in a grasp (effect ≈ identity), so every copy of
    place predicts at the initial state exactly what place's own model gives there."""
    state = pp.random_situation(np.random.default_rng(0))
    means, covariances = task.model.global_gaussians(state.frame_poses(task.model.frames))
    own_means, own_covariances = place.global_gaussians(state)
    k = task.skills[0].model.n_components
    for c in range(2):
        copy = slice(k + c * place.model.n_components, k + (c + 1) * place.model.n_components)
        np.testing.assert_allclose(means[copy], own_means, atol=1e-9)
        np.testing.assert_allclose(covariances[copy], own_covariances, atol=1e-9)


@pytest.mark.parametrize("weighting", ["paper", "feasibility"])
def test_the_goal_selects_the_grasp_that_makes_it_reachable(grasp, place, weighting):
    task = ss.Task.compose([grasp, place], ss.CascadeOptions(transition_weighting=weighting))
    rng = np.random.default_rng(11)
    for label in ("top", "side", "side", "top"):
        state = pp.random_situation(rng)
        plan = task.plan(state, goal=pp.place_goal(state.objects["plate"], pp.INSTANCES[label]))
        assert _chosen_grasp(plan, grasp) == label


def test_which_weighting_picks_the_right_grasp_when_place_was_taught_after_top_grasps_only(grasp):
    """The paper's Task-1 situation (attach only after top grasps): measured on 10 random situations with
    a place goal, "paper" picked the side grasp 4 times (its softmax over place's single initial component
    gives the side junction the whole exit mass), "feasibility" (τ = 1) never."""
    place = pp.place_skill(top_only=True)
    correct = {}
    for weighting in ("paper", "feasibility"):
        task = ss.Task.compose([grasp, place], ss.CascadeOptions(transition_weighting=weighting))
        rng = np.random.default_rng(5)
        plans = []
        for _ in range(10):
            state = pp.random_situation(rng)
            plans.append(task.plan(state, goal=pp.place_goal(state.objects["plate"], pp.INSTANCES["top"])))
        correct[weighting] = sum(_chosen_grasp(plan, grasp) == "top" for plan in plans)
    print(f"correct grasp branch out of 10: {correct}")
    assert correct["feasibility"] == 10
    assert correct["paper"] < 10


def test_plan_segments_split_s_star_by_skill(task, grasp, place):
    state = pp.random_situation(np.random.default_rng(3))
    plan = task.plan(state, goal=pp.place_goal(state.objects["plate"], pp.INSTANCES["side"]))
    assert plan.horizon == task.model.mean_length
    first, second = plan.segments
    assert (first.skill, first.position, first.start) == ("grasp", 0, 0)
    assert (second.skill, second.position, second.stop) == ("place", 1, plan.horizon)
    assert first.stop == second.start and first.n_steps > 0 and second.n_steps > 0
    np.testing.assert_array_equal(np.r_[first.components, second.components], plan.path)
    assert first.original[0] in grasp.model.initial_components and first.original[-1] in grasp.model.final_components
    assert second.original[0] in place.model.initial_components and second.original[-1] in place.model.final_components
    assert plan.path[-1] in task.model.final_components
    assert plan.means.shape == (plan.horizon, 8) and plan.covariances.shape == (plan.horizon, 7, 7)
    assert np.all(np.diff([task.model.provenance[k].position for k in plan.path]) >= 0)
    shorter = task.plan(state, goal=plan.goal, horizon=150)
    assert shorter.horizon == 150
    again = task.plan(state, goal=plan.goal)
    np.testing.assert_array_equal(again.path, plan.path)                  # deterministic
    assert again.log_likelihood == plan.log_likelihood


def test_a_one_skill_task_plans_like_the_skill(grasp):
    state = pp.random_situation(np.random.default_rng(4))
    goal = pp.held_state(state.objects["cap"], pp.INSTANCES["side"])
    plan = ss.Task.compose([grasp]).plan(state, goal)
    np.testing.assert_array_equal(plan.path, grasp.reproduce(state, goal).components)
    assert len(plan.segments) == 1 and plan.segments[0].skill == "grasp"


def test_task_file_round_trip(task, tmp_path):
    path = task.save(tmp_path / "pick_place.task")
    loaded = ss.Task.load(path)
    assert loaded.names == task.names and loaded.options == task.options
    for name in ("factor_frames", "factor_means", "factor_covariances", "init", "trans", "exit", "duration_mean",
                 "duration_std"):
        np.testing.assert_array_equal(getattr(loaded.model, name), getattr(task.model, name))
    assert loaded.model.frames == task.model.frames and loaded.model.provenance == task.model.provenance
    np.testing.assert_array_equal(loaded.junctions[0].costs, task.junctions[0].costs)
    state = pp.random_situation(np.random.default_rng(9))
    goal = pp.place_goal(state.objects["plate"], pp.INSTANCES["top"])
    np.testing.assert_array_equal(loaded.plan(state, goal).path, task.plan(state, goal).path)
    for original, copy in zip(task.skills, loaded.skills):
        np.testing.assert_array_equal(copy.model.factor_means, original.model.factor_means)
        assert sorted(copy.conditions.effect) == sorted(original.conditions.effect)


def test_pruned_junctions_round_trip(grasp, place, tmp_path):
    pruned = ss.Task.compose([grasp, place], ss.CascadeOptions(temperature=100.0, prune_below=0.3))
    weights = pruned.junctions[0].log_weights
    assert np.isneginf(weights).any()
    loaded = ss.Task.load(pruned.save(tmp_path / "pruned.task"))
    np.testing.assert_array_equal(loaded.junctions[0].log_weights, weights)
    assert loaded.options.prune_below == 0.3 and loaded.options.temperature == 100.0


def test_without_the_final_restriction_a_plan_may_stop_inside_an_earlier_skill(task, grasp):
    state = pp.random_situation(np.random.default_rng(3))
    plan = task.plan(state, goal=pp.held_state(state.objects["cap"], pp.INSTANCES["top"]),
                     horizon=grasp.model.mean_length, restrict_final=False)
    assert [segment.skill for segment in plan.segments] == ["grasp"]
    assert plan.segments[0].stop == plan.horizon


def test_bad_task_files_are_refused(task, tmp_path):
    good = task.save(tmp_path / "good.task")
    truncated = tmp_path / "truncated.task"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 3])
    with pytest.raises(InvalidModelFile, match="truncated.task"):
        ss.Task.load(truncated)
    with pytest.raises(InvalidModelFile, match="expected a 'task' file"):
        ss.Task.load(task.skills[0].save(tmp_path / "grasp.skill"))
    header, arrays = archive.read_archive(good, "task", ss.task.FILE_VERSION)
    user = {k: v for k, v in header.items() if k not in archive.RESERVED_KEYS}
    renamed = {**user, "skills": [dict(user["skills"][0], name="other"), user["skills"][1]]}
    archive.write_archive(tmp_path / "renamed.task", "task", ss.task.FILE_VERSION, renamed, arrays)
    with pytest.raises(InvalidModelFile, match="renamed.task: provenance of component 0"):
        ss.Task.load(tmp_path / "renamed.task")
    archive.write_archive(tmp_path / "partial.task", "task", ss.task.FILE_VERSION, {k: v for k, v in user.items() if k != "options"},
                          arrays)
    with pytest.raises(InvalidModelFile, match="lacks the field 'options'"):
        ss.Task.load(tmp_path / "partial.task")


def test_composition_errors_name_the_problem(grasp, place):
    with pytest.raises(InvalidInput, match="empty"):
        ss.Task.compose([])
    bare = ss.Skill(name="bare", model=place.model)
    with pytest.raises(InvalidInput, match="skill 1 \\('bare'\\) has no condition models"):
        ss.Task.compose([grasp, bare])
    slow = ss.Skill(name="slow", model=place.model, dt=0.01, conditions=place.conditions)
    with pytest.raises(InvalidInput, match="skill 1 \\('slow'\\) has dt = 0.01"):
        ss.Task.compose([grasp, slow])
    with pytest.raises(InvalidInput, match="transition_weighting"):
        ss.Task.compose([grasp, place], ss.CascadeOptions(transition_weighting="softmax"))


def test_planning_errors_explain_themselves(task, grasp, place):
    state = pp.random_situation(np.random.default_rng(2))
    with pytest.raises(UnknownFrame, match="'plate'"):
        task.plan(ss.State(state.robot, {"cap": state.objects["cap"]}))
    with pytest.raises(InfeasibleHorizon, match=r"T=3\).*sum of the skills' mean lengths"):
        task.plan(state, horizon=3)
    # the matching ends cost a few nats (weights e^-KL well below 0.5), the others thousands: pruned at 0.5
    # no end of a grasp matches place well enough
    strict = ss.Task.compose([grasp, place], ss.CascadeOptions(transition_weighting="feasibility", prune_below=0.5))
    with pytest.raises(InfeasibleHorizon, match="no transition from skill 'grasp' into skill 'place' survives eq. \\(4\\)"):
        strict.plan(state)


def test_task_files_hold_skill_records_and_need_their_conditions(task, tmp_path):
    """The task file stores every skill as Skill.to_record does (under skills/<n>/), and refuses a skill or a
    composed model without condition models (composition and execution need them)."""
    header, arrays = task.to_record()
    for n, skill in enumerate(task.skills):
        record, skill_arrays = skill.to_record(f"skills/{n}/")
        assert header["skills"][n] == record
        for name, array in skill_arrays.items():
            np.testing.assert_array_equal(arrays[name], array)
    again = ss.Task.from_record(header, arrays, "memory")
    np.testing.assert_array_equal(again.model.trans, task.model.trans)
    assert again.names == task.names and again.options == task.options
    bare = dict(header, skills=[{k: v for k, v in header["skills"][0].items() if k != "conditions"}, header["skills"][1]])
    with pytest.raises(InvalidModelFile, match="memory: task file lacks the condition models of skill 0"):
        ss.Task.from_record(bare, arrays, "memory")
    composed = {k: v for k, v in header.items() if k != "conditions"}
    with pytest.raises(InvalidModelFile, match="memory: task file lacks the condition models of the composed model"):
        ss.Task.from_record(composed, arrays, "memory")
