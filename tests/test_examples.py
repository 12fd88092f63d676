"""The examples run as a user runs them on a headless machine: nothing set for rendering."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import headless_environment

pytest.importorskip("matplotlib")

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def run_example(name: str, *arguments: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(EXAMPLES / name), *arguments], cwd=cwd, env=headless_environment(),
                          capture_output=True, text=True, timeout=600)


def test_plot_skill_writes_its_three_figures(tmp_path):
    done = run_example("plot_skill.py", "--out", str(tmp_path / "figures"), cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    for name in ("skill.png", "reproduction.png", "tracking.png"):
        assert (tmp_path / "figures" / name).stat().st_size > 10_000


def test_render_cell_writes_a_still(tmp_path):
    pytest.importorskip("mujoco")
    done = run_example("render_cell.py", "--out", str(tmp_path / "cell.png"), "--width", "320", "--height", "240",
                       cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert (tmp_path / "cell.png").stat().st_size > 10_000
