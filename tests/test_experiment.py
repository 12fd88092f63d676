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
from skillseq.experiment import SEQUENCES, SKILLS, TASKS, _category, trial_seeds  # noqa: E402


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
    for spec in SKILLS:
        assert (report / "skills" / f"{spec.name}.skill").exists()
        assert (report / "figures" / f"skill_{spec.name}.png").stat().st_size > 0
    for spec in TASKS:
        assert (report / "tasks" / f"{'-'.join(spec.skills)}.task").exists()
    assert len(list((report / "figures").glob("tracking_*.png"))) == len(SEQUENCES)
    videos = sorted(path.name for path in (report / "videos").glob("*.mp4"))
    assert videos == ["task1_a1.mp4", "task2_a2.mp4"]
    assert all((report / "videos" / name).stat().st_size > 1000 for name in videos)


def test_tables_have_the_papers_structure(report):
    tables = json.loads((report / "tables.json").read_text())
    assert tables["quick"] is True
    assert [row["skill"] for row in tables["table1"]] == [spec.name for spec in SKILLS]
    for row, spec in zip(tables["table1"], SKILLS):
        assert row["K"] <= spec.components and row["B"] == spec.branches and row["M_paper"] == spec.demonstrations
        assert row["t_theta"] > 0 and row["t_gamma"] > 0
    for row in tables["table2"]:
        assert row["T"] > 0 and row["s_star"] > 0 and row["u_star"] > 0
        assert row["branch_right"] == row["instances"]              # the goal selects the branch
    rows = {row["sequence"]: row for row in tables["table3"]}
    assert set(rows) == {spec.name for spec in TASKS}
    assert rows["grasp·attach"]["K"] == 28 + 4 * 6                 # K_1 + K_1f · K_2, as in the paper (52)
    success = {row["sequence"]: row for row in tables["success"]}
    assert set(success) == set(SEQUENCES)
    for row in success.values():
        assert row["trials"] == 1 and 0 <= row["successes"] <= 1
        assert sum(row["causes"].values()) == row["trials"] - row["successes"]
    markdown = (report / "tables.md").read_text()
    for title in ("Table I", "Table II", "Table III", "Task execution"):
        assert title in markdown
    assert markdown.count("\n| a1") == 2 and "| a2' |" in markdown


def test_trial_seeds_avoid_the_demonstration_seeds():
    first = trial_seeds(0, 5, set(), salt=0)
    assert len(set(first)) == 5
    assert trial_seeds(0, 5, set(), salt=0) == first                    # reproducible
    assert trial_seeds(0, 4, {first[0]}, salt=0) == first[1:5]          # an excluded seed is skipped
    assert trial_seeds(0, 5, set(), salt=1) != first


def test_failure_reasons_are_grouped_without_numbers():
    assert _category("peg not in the hole (at [ 0.439 -0.424])") == _category("peg not in the hole (at [0.5 -0.3])")
    assert _category("cap 6.5 mm off the peg axis") == "cap # mm off the peg axis"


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
