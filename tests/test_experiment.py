"""``skillseq demo --quick`` end to end: demonstrations, learning, composition, trials in the cell, report."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytest.importorskip("mujoco")
pytest.importorskip("matplotlib")

from skillseq import cli  # noqa: E402
from tests.conftest import headless_environment  # noqa: E402
from skillseq.experiment import (SEQUENCES, SKILL_SPECS, TASK_SPECS, VARIANTS, SingleSkillJob,  # noqa: E402
                                 failure_category, run_single_skill, run_trial, trial_seeds)
from skillseq.sim import skills as cell_skills  # noqa: E402
from skillseq.sim.perception import PerceptionNoise  # noqa: E402


HEADLESS = headless_environment()
"""The environment of a user on a headless machine who has set nothing for rendering."""


def skillseq_headless(*arguments: str, cwd=None) -> subprocess.CompletedProcess:
    """``python -m skillseq ARGUMENTS`` in a child process with :data:`HEADLESS` as its environment."""
    return subprocess.run([sys.executable, "-m", "skillseq", *arguments], env=HEADLESS, cwd=cwd,
                          capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """One quick run, as a user starts it on a headless machine, into a fresh folder with its own
    demonstration cache (about 1–2 minutes); it renders the two execution videos."""
    root = tmp_path_factory.mktemp("experiment")
    out = root / "report"
    done = skillseq_headless("demo", "--quick", "--out", str(out), "--cache", str(root / "cache"), "--seed", "0")
    assert done.returncode == 0, done.stderr[-2000:]
    assert "Traceback" not in done.stderr
    return out


def test_quick_demo_writes_the_report(report, capsys):
    for name in ("tables.md", "tables.json"):
        assert (report / name).stat().st_size > 0
    for spec in SKILL_SPECS:
        assert (report / "skills" / f"{spec.name}.skill").exists()
        assert (report / "figures" / f"skill_{spec.name}.png").stat().st_size > 0
    for spec in TASK_SPECS:
        assert (report / "tasks" / f"{'-'.join(spec.skills)}.task").exists()
    assert len(list((report / "figures").glob("tracking_*.png"))) == len(SEQUENCES)
    videos = sorted(path.name for path in (report / "videos").glob("*.mp4"))
    assert videos == ["task1_a1.mp4", "task2_a2.mp4"]
    assert all((report / "videos" / name).stat().st_size > 1000 for name in videos)


def test_tables_have_the_papers_structure(report):
    tables = json.loads((report / "tables.json").read_text())
    assert tables["quick"] is True
    assert [row["skill"] for row in tables["table1"]] == [spec.name for spec in SKILL_SPECS]
    for row, spec in zip(tables["table1"], SKILL_SPECS):
        assert row["K"] <= spec.components and row["B"] == spec.branches and row["M_paper"] == spec.demonstrations
        assert row["t_theta"] > 0 and row["t_gamma"] > 0
    for row in tables["table2"]:
        assert row["T"] > 0 and row["s_star"] > 0 and row["u_star"] > 0
        assert row["branch_right"] == row["instances"]              # the goal selects the branch
    rows = {row["sequence"]: row for row in tables["table3"]}
    assert set(rows) == {spec.name for spec in TASK_SPECS}
    assert rows["grasp·attach"]["K"] == 28 + 4 * 6                 # K_1 + K_1f · K_2, as in the paper (52)
    success = {row["sequence"]: row for row in tables["success"]}
    assert set(success) == set(SEQUENCES)
    for row in success.values():
        assert row["trials"] == 1 and 0 <= row["successes"] <= 1
        assert sum(row["causes"].values()) == row["trials"] - row["successes"]
    # every trial records its true world's sequence (drawn first) and the one chosen from the inspection
    for trial in tables["trials"]:
        assert trial["true_sequence"] in VARIANTS[trial["sequence"]]
        flat = trial["sequence"].endswith("'")
        assert (trial["cap_state"] != "standing") == flat and trial["defective"] == trial["sequence"].startswith("a2")
        if trial["chosen_sequence"] == trial["true_sequence"]:
            assert trial["inspected_cap_state"] == trial["cap_state"]
            assert trial["inspected_defective"] == trial["defective"]
    for row in success.values():
        chosen = sum(t["chosen_sequence"] == t["true_sequence"] for t in tables["trials"]
                     if t["sequence"] == row["sequence"])
        assert row["chosen_as_true"] == chosen
    assert "per observation 1 cm, 3°; persistent 3 mm, 1° per placement" in tables["perception"]["model"]
    markdown = (report / "tables.md").read_text()
    for title in ("Table I", "Table II", "Table III", "Task execution"):
        assert title in markdown
    assert markdown.count("\n| a1") == 2 and "| a2' |" in markdown
    assert "perception: per observation 1 cm, 3°; persistent 3 mm, 1° per placement (RMS)" in markdown


def test_every_paper_sequence_is_its_cell_variants_skills():
    for sequence, parts in SEQUENCES.items():
        names = [name for part in parts for name in part.split("·")]
        for variant in VARIANTS[sequence]:
            assert names == [skill for skill, _ in cell_skills.TASK_SEQUENCES[variant]]


def test_a_wrong_inspection_fails_the_trial_with_its_cause(report):
    # the defect flag always reported wrong: a good cap is inspected as defective, so Task-2's sequence is
    # chosen for a world that calls for Task-1's; the trial is not executed and says why
    record = run_trial(report, "a1", seed=4242, noise=PerceptionNoise(defect_error=1.0))
    assert record.true_sequence == "a1" and not record.defective and record.inspected_defective
    assert not record.success and record.skills == []
    assert record.cause == "inspection: a2 for a1"
    assert "calls for a2, the true state for a1" in record.reason


def test_trial_seeds_avoid_the_demonstration_seeds():
    first = trial_seeds(0, 5, set(), salt=0)
    assert len(set(first)) == 5
    assert trial_seeds(0, 5, set(), salt=0) == first                    # reproducible
    assert trial_seeds(0, 4, {first[0]}, salt=0) == first[1:5]          # an excluded seed is skipped
    assert trial_seeds(0, 5, set(), salt=1) != first


def test_failure_reasons_are_grouped_without_numbers():
    assert (failure_category("peg not in the hole (at [ 0.439 -0.424])")
            == failure_category("peg not in the hole (at [0.5 -0.3])"))
    assert failure_category("cap 6.5 mm off the peg axis") == "cap # mm off the peg axis"


def test_run_executes_one_more_trial_from_the_report(report, tmp_path):
    done = skillseq_headless("run", str(report), "--sequence", "a2'", "--seed", "4242", "--video",
                             str(tmp_path / "run.mp4"))
    printed = done.stdout
    assert done.returncode in (0, 1), done.stderr[-2000:]    # 1 = the task failed, reported as such
    assert printed.startswith("a2' from seed 4242") and "| grasp |" in printed and "| drop |" in printed
    assert (tmp_path / "run.mp4").stat().st_size > 1000


@pytest.mark.parametrize("arguments, message", [
    (["run", "{tmp}", "--sequence", "a2"], "not a report folder of `skillseq demo`"),
    (["run", "{report}", "--sequence", "a3"], "unknown 'a3'"),
])
def test_run_refuses_bad_input(report, capsys, tmp_path, arguments, message):
    status = cli.main([a.replace("{tmp}", str(tmp_path)).replace("{report}", str(report)) for a in arguments])
    error = capsys.readouterr().err
    assert status == 2 and error.startswith("skillseq: error: ") and message in error


def test_a_single_skill_job_runs_from_the_report(report):
    # the quick run skips the single-skill runs in the cell: run one such job here, as run_experiment would
    inputs = json.loads((report / "trial_inputs.json").read_text())
    final = int(next(k for k, label in inputs["labels"]["pick"].items() if label == "peg"))
    job = SingleSkillJob(str(report / "skills" / "pick.skill"), "pick", "peg", 777, final, PerceptionNoise())
    result = run_single_skill(job)
    assert (result.skill, result.instance, result.seed) == ("pick", "peg", 777)
    assert isinstance(result.success, bool) and result.reason
    assert result.max_position_error is not None and 0 <= result.max_position_error < 0.1
