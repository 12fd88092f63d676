"""The command line for one's own data: --version, show on task files, plan --out (CSV and NPZ), run --task."""

import csv
import json

import numpy as np
import pytest

import skillseq as ss
from skillseq import synthetic
from skillseq.cli import main
from skillseq.planning import lqt


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("own")
    demos = synthetic.approach_demonstrations(8, seed=0, object_name="box")
    ss.save_demonstrations(folder / "reach.demos", demos)
    state = demos[0].state_at(0)
    (folder / "state.json").write_text(json.dumps({"robot": state.robot.tolist(),
                                                   "objects": {"box": state.objects["box"].tolist()}}))
    (folder / "goal.json").write_text(json.dumps({"robot": demos[0].robot[-1].tolist()}))
    assert main(["learn", str(folder / "reach.demos"), "--name", "reach", "--frames", "box", "--components", "6",
                 "-o", str(folder / "reach.skill")]) == 0
    assert main(["compose", str(folder / "reach.skill"), str(folder / "reach.skill"), "-o", str(folder / "twice.task")]) == 0
    return folder


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f"skillseq {ss.__version__}"


def test_show_takes_task_files(files, capsys):
    assert main(["show", str(files / "twice.task")]) == 0
    printed = capsys.readouterr().out
    assert "task reach · reach (2 skills" in printed
    assert "  0: skill 'reach': K = 6" in printed and "  1: skill 'reach': K = 6" in printed
    assert "| component | duration mean" in printed


def test_plan_exports_the_reference_as_csv_and_npz(files, capsys):
    common = ["plan", str(files / "twice.task"), "--state", str(files / "state.json"), "--goal", str(files / "goal.json")]
    assert main(common + ["--out", str(files / "reference.csv")]) == 0
    assert "-> " + str(files / "reference.csv") in capsys.readouterr().out
    assert main(common + ["--out", str(files / "reference.npz"), "--control-weight", "1.0"]) == 0
    with open(files / "reference.csv", newline="") as stream:
        rows = list(csv.reader(stream))
    assert rows[0] == ["t", "x", "y", "z", "qw", "qx", "qy", "qz", "gripper", "skill", "component"]
    table = np.array(rows[1:], dtype=float)
    with np.load(files / "reference.npz", allow_pickle=False) as data:
        states, skill, component, dt = data["states"], data["skill"], data["component"], float(data["dt"])
        np.testing.assert_allclose(table[:, 1:9], states, rtol=1e-8, atol=1e-9)
        np.testing.assert_array_equal(table[:, 9], skill)
        np.testing.assert_array_equal(table[:, 10], component)
        np.testing.assert_allclose(data["t"], np.arange(len(states)) * 0.02)
    assert dt == 0.02 and set(skill) == {0, 1} and np.all(np.diff(skill) >= 0)
    # the reference is the LQT through the plan's Gaussians from the state's robot
    task = ss.Task.load(files / "twice.task")
    state = ss.State(**json.loads((files / "state.json").read_text()))
    plan = task.plan(state, goal=np.array(json.loads((files / "goal.json").read_text())["robot"]))
    np.testing.assert_array_equal(component, plan.path)
    expected = lqt.track(plan.means, plan.covariances, state.robot, dt=0.02).states
    np.testing.assert_allclose(states, expected, atol=1e-12)
    np.testing.assert_allclose(states[0], state.robot, atol=1e-12)


@pytest.mark.parametrize("arguments, message", [
    (["plan", "{task}", "--state", "{state}", "--out", "{dir}/reference.txt"], "must end in .csv or .npz"),
    (["run", "--task", "{task}"], "needs --state"),
    (["run", "{dir}", "--sequence", "a1", "--task", "{task}", "--state", "{state}"], "not both"),
    (["run", "{dir}"], "give a report folder and --sequence, or --task"),
    (["run", "{dir}", "--sequence", "a1", "--state", "{state}"], "--state, --goal and --objects go with --task"),
    (["run", "--task", "{task}", "--state", "{state}", "--objects", "{dir}/bad_objects.json"], "object 'box' must be"),
    (["run", "--task", "{task}", "--state", "{state}", "--objects", "{dir}/bad_shape.json"], "unknown shape 'cone'"),
])
def test_bad_own_data_commands_give_one_line(files, capsys, arguments, message):
    (files / "bad_objects.json").write_text(json.dumps({"box": {"colour": "red"}}))
    (files / "bad_shape.json").write_text(json.dumps({"box": {"shape": "cone"}}))
    filled = [a.format(task=files / "twice.task", state=files / "state.json", dir=files) for a in arguments]
    assert main(filled) == 2
    error = capsys.readouterr().err
    assert error.startswith("skillseq: error:") and message in error and error.count("\n") == 1


def test_run_executes_a_task_file_in_the_cell_with_the_users_object(files, capsys):
    pytest.importorskip("mujoco")
    state = json.loads((files / "state.json").read_text())
    state["objects"]["box"][2] = 0.06   # standing on the platform (top at z = 0.04)
    (files / "raised.json").write_text(json.dumps(state))
    goal = {"robot": list(np.array(state["robot"]) + [0.0, 0.0, -0.05, 0, 0, 0, 0, 0])}
    (files / "raised_goal.json").write_text(json.dumps(goal))
    (files / "objects.json").write_text(json.dumps({"box": {"shape": "box", "size": [0.02, 0.02, 0.02]}}))
    assert main(["run", "--task", str(files / "reach.skill").replace(".skill", ".task"), "--state",
                 str(files / "raised.json"), "--objects", str(files / "objects.json"),
                 "--exact-perception"]) == 2  # no such task file yet
    capsys.readouterr()
    assert main(["compose", str(files / "reach.skill"), "-o", str(files / "reach.task")]) == 0
    capsys.readouterr()
    assert main(["run", "--task", str(files / "reach.task"), "--state", str(files / "raised.json"), "--objects",
                 str(files / "objects.json"), "--exact-perception"]) == 0
    printed = capsys.readouterr().out
    assert "executed reach in the cell" in printed and "| 0: reach | " in printed


def test_plan_conditions_on_the_goal_unless_told_not_to(files, capsys):
    """--no-goal-conditioning gives the paper's reference (ends at the last component's mean); the default
    ends at the goal; both equal the library's Task.plan with the same option."""
    goal = np.array(json.loads((files / "goal.json").read_text())["robot"]) + [0.02, -0.01, 0, 0, 0, 0, 0, 0]
    (files / "moved_goal.json").write_text(json.dumps({"robot": goal.tolist()}))
    common = ["plan", str(files / "twice.task"), "--state", str(files / "state.json"), "--goal",
              str(files / "moved_goal.json")]
    assert main(common + ["--out", str(files / "conditioned.npz")]) == 0
    assert main(common + ["--no-goal-conditioning", "--out", str(files / "paper.npz")]) == 0
    capsys.readouterr()
    task = ss.Task.load(files / "twice.task")
    state = ss.State(**json.loads((files / "state.json").read_text()))
    for name, option in (("conditioned.npz", True), ("paper.npz", False)):
        with np.load(files / name, allow_pickle=False) as data:
            plan = task.plan(state, goal=goal, condition_on_goal=option)
            np.testing.assert_allclose(data["states"], lqt.track(plan.means, plan.covariances, state.robot,
                                                                 dt=0.02).states, atol=1e-12)
    with np.load(files / "conditioned.npz") as conditioned, np.load(files / "paper.npz") as paper:
        assert np.linalg.norm(conditioned["states"][-1, :3] - goal[:3]) < 0.002
        assert np.linalg.norm(paper["states"][-1, :3] - goal[:3]) > 0.005


@pytest.mark.parametrize("arguments, message", [
    (["--goal-position-std", "0"], "GoalConditioning.position_std"),
    (["--goal-orientation-std", "nan"], "GoalConditioning.orientation_std"),
])
def test_bad_goal_conditioning_options_are_one_line(files, capsys, arguments, message):
    status = main(["plan", str(files / "twice.task"), "--state", str(files / "state.json"), "--goal",
                   str(files / "goal.json"), *arguments])
    error = capsys.readouterr().err
    assert status == 2 and error.startswith("skillseq: error:") and message in error and error.count("\n") == 1


def test_run_closed_loop_from_the_command_line(files, capsys):
    pytest.importorskip("mujoco")
    assert main(["compose", str(files / "reach.skill"), "-o", str(files / "reach1.task")]) == 0
    state = json.loads((files / "state.json").read_text())
    state["objects"]["box"][2] = 0.06
    (files / "raised1.json").write_text(json.dumps(state))
    (files / "objects1.json").write_text(json.dumps({"box": {"shape": "box", "size": [0.02, 0.02, 0.02]}}))
    capsys.readouterr()
    common = ["run", "--task", str(files / "reach1.task"), "--state", str(files / "raised1.json"), "--objects",
              str(files / "objects1.json"), "--exact-perception"]
    assert main(common + ["--replan-hz", "5"]) == 0
    assert "executed reach in the cell" in capsys.readouterr().out
    assert main(common + ["--replan-hz", "-1"]) == 2
    error = capsys.readouterr().err
    assert error.startswith("skillseq: error:") and "hz" in error and error.count("\n") == 1
