"""The command line: every command on small inputs, and bad inputs give one line and exit status 2."""

import json

import numpy as np
import pytest

import skillseq as ss
from skillseq import synthetic
from skillseq.cli import main
from skillseq.geometry import frames
from skillseq.models.learning import LearningWarning


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cli")
    ss.save_demonstrations(folder / "grasp.demos", synthetic.approach_demonstrations(8, (synthetic.TOP, synthetic.SIDE), seed=0))
    cap = np.array([0.5, 0.05, 0.0, 1.0, 0.0, 0.0, 0.0])
    start = synthetic.random_start_state(np.random.default_rng(0))
    (folder / "state.json").write_text(json.dumps({"robot": start.tolist(), "objects": {"cap": cap.tolist()}}))
    goal = np.r_[frames.to_world(cap, synthetic.SIDE.grasp), 0.0]
    (folder / "goal.json").write_text(json.dumps({"robot": goal.tolist()}))
    return folder


def test_learn_show_compose_plan(files, capsys):
    assert main(["learn", str(files / "grasp.demos"), "--name", "grasp", "--frames", "cap", "--components", "6",
                 "--branches", "2", "-o", str(files / "grasp.skill")]) == 0
    assert "learned 'grasp' from 8 demonstrations" in capsys.readouterr().out
    assert main(["show", str(files / "grasp.skill")]) == 0
    assert "| component | duration mean" in capsys.readouterr().out
    assert main(["compose", str(files / "grasp.skill"), "-o", str(files / "grasp.task")]) == 0
    assert "composed grasp" in capsys.readouterr().out
    assert main(["plan", str(files / "grasp.task"), "--state", str(files / "state.json"),
                 "--goal", str(files / "goal.json")]) == 0
    printed = capsys.readouterr().out
    assert "| 0: grasp |" in printed and "log-likelihood" in printed


@pytest.mark.parametrize("arguments, message", [
    (["show", "missing.skill"], "missing.skill: no such file"),
    (["learn", "missing.demos", "--name", "x", "--frames", "cap", "--components", "3", "-o", "x.skill"], "missing.demos"),
    (["learn", "{dir}/grasp.demos", "--name", "x", "--frames", "peg", "--components", "3", "-o", "{dir}/x.skill"],
     "frame(s) ['peg']"),
    (["show", "{dir}/grasp.demos"], "expected a 'skill' file"),
    (["plan", "{dir}/grasp.skill", "--state", "{dir}/state.json"], "expected a 'task' file"),
    (["plan", "{dir}/grasp.task", "--state", "{dir}/goal.json"], "frame 'cap' is neither an object"),
    (["plan", "{dir}/grasp.task", "--state", "{dir}/bad.json"], "not valid JSON"),
    (["demos", "generate", "--skill", "fly", "--count", "1", "--out", "{dir}"], "unknown skill 'fly'"),
])
def test_bad_input_gives_one_line_and_status_2(files, capsys, arguments, message):
    (files / "bad.json").write_text("{not json")
    if not (files / "grasp.task").exists():
        test_learn_show_compose_plan(files, capsys)
        capsys.readouterr()
    status = main([a.replace("{dir}", str(files)) for a in arguments])
    error = capsys.readouterr().err
    assert status == 2
    assert error.startswith("skillseq: error: ") and error.count("\n") == 1
    assert message in error


def test_no_command_prints_help(capsys):
    assert main([]) == 2
    assert "commands" in capsys.readouterr().out


def test_every_option_of_the_library_reaches_it(files, capsys):
    """learn, compose and plan pass their options on: the files equal those the library writes with them."""
    demos = ss.load_demonstrations(files / "grasp.demos")
    learning = ss.LearningOptions(max_iterations=7, tol=1e-4, regularization=[2e-6] * 3 + [3e-5] * 3 + [2e-6],
                                  min_duration_std=1.5, feature_scaling="block")
    with pytest.warns(LearningWarning, match="EM stopped after 7 iterations"):
        status = main(["learn", str(files / "grasp.demos"), "--name", "grasp", "--frames", "cap", "--components", "6",
                       "--branches", "2", "--max-iterations", "7", "--tol", "1e-4", "--regularization", "2e-6", "2e-6",
                       "2e-6", "3e-5", "3e-5", "3e-5", "2e-6", "--min-duration-std", "1.5", "--feature-scaling",
                       "block", "-o", str(files / "tuned.skill")])
        expected = ss.Skill.learn("grasp", demos, ["cap"], 6, branches=2, options=learning)
    assert status == 0
    tuned = ss.Skill.load(files / "tuned.skill")
    np.testing.assert_array_equal(tuned.model.factor_means, expected.model.factor_means)
    np.testing.assert_array_equal(tuned.model.duration_std, expected.model.duration_std)
    assert main(["compose", str(files / "tuned.skill"), str(files / "tuned.skill"), "--weighting", "relative",
                 "--temperature", "3", "--divergence", "matched", "--prune-below", "1e-3", "--anchor", "cap=cap",
                 "-o", str(files / "tuned.task")]) == 0
    task = ss.Task.load(files / "tuned.task")
    assert task.options == ss.CascadeOptions(temperature=3.0, divergence="matched", transition_weighting="relative",
                                             prune_below=1e-3, anchors={"cap": "cap"})
    capsys.readouterr()
    assert main(["plan", str(files / "tuned.task"), "--state", str(files / "state.json"), "--horizon", "40",
                 "--unrestricted-end"]) == 0
    assert "planned 40 steps" in capsys.readouterr().out
    assert main(["compose", str(files / "tuned.skill"), "--anchor", "cap", "-o", str(files / "x.task")]) == 2
    assert "--anchor: expected ENTITY=FRAME" in capsys.readouterr().err


def test_learn_without_counts_finds_them_and_show_reports_the_choice(files, capsys):
    assert main(["learn", str(files / "grasp.demos"), "--name", "grasp", "--frames", "cap",
                 "-o", str(files / "auto.skill")]) == 0
    capsys.readouterr()
    assert main(["show", str(files / "auto.skill")]) == 0
    printed = capsys.readouterr().out
    assert "branches: 2 found from the demonstrations (B=1: BIC" in printed
    skill = ss.Skill.load(files / "auto.skill")
    assert f"components: K = {skill.model.n_components} chosen by BIC (K=6:" in printed


def test_plan_passes_every_tracking_option_to_the_lqt(files, tmp_path):
    """plan --out with every TrackingOptions flag writes the reference the library computes with them."""
    if not (files / "grasp.task").exists():
        assert main(["learn", str(files / "grasp.demos"), "--name", "grasp", "--frames", "cap", "--components", "6",
                     "--branches", "2", "-o", str(files / "grasp.skill")]) == 0
        assert main(["compose", str(files / "grasp.skill"), "-o", str(files / "grasp.task")]) == 0
    out = tmp_path / "reference.npz"
    assert main(["plan", str(files / "grasp.task"), "--state", str(files / "state.json"), "--goal",
                 str(files / "goal.json"), "--out", str(out), "--control-weight", "0.5",
                 "--terminal-velocity-weight", "1e4", "--b-mode", "exact", "--max-passes", "3",
                 "--lqt-tol", "1e-3"]) == 0
    task = ss.Task.load(files / "grasp.task")
    from skillseq.cli import read_goal, read_state
    plan = task.plan(read_state(files / "state.json"), goal=read_goal(files / "goal.json"))
    options = ss.TrackingOptions(control_weight=0.5, terminal_velocity_weight=1e4, b_mode="exact", max_passes=3,
                                 tol=1e-3)
    expected = ss.planning.lqt.track(plan.means, plan.covariances, plan.state.robot, dt=task.dt, options=options)
    with np.load(out) as written:
        np.testing.assert_array_equal(written["states"], expected.states)
    default = ss.planning.lqt.track(plan.means, plan.covariances, plan.state.robot, dt=task.dt)
    assert not np.array_equal(default.states, expected.states)
