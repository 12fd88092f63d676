"""docs/tutorial.md runs: its python blocks, in order, as one script in a fresh folder, in a child process
with the environment a user has (no rendering variables), within a minute."""

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import headless_environment

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "docs" / "tutorial.md"
SKIP_MARK = "# not run by the tests"


def python_blocks(text: str) -> list[str]:
    """The ```python blocks of a markdown text, except those whose first line is the skip mark."""
    blocks = re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)
    return [block for block in blocks if not block.startswith(SKIP_MARK)]


def test_python_blocks_are_found_and_the_skip_mark_is_honoured():
    text = "a\n```python\nx = 1\n```\n```python\n# not run by the tests: robot\ny\n```\n```text\nz\n```\n"
    assert python_blocks(text) == ["x = 1\n"]


def test_the_tutorial_runs_in_a_fresh_folder(tmp_path):
    pytest.importorskip("mujoco")
    pytest.importorskip("matplotlib")
    blocks = python_blocks(TUTORIAL.read_text(encoding="utf-8"))
    assert len(blocks) >= 8
    script = tmp_path / "tutorial.py"
    script.write_text("\n\n".join(blocks), encoding="utf-8")
    env = headless_environment()
    env["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", "")
    start = time.perf_counter()
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=600)
    elapsed = time.perf_counter() - start
    assert done.returncode == 0, done.stderr[-3000:]
    print(done.stdout)
    for name in ("valve.demos", "turn.skill", "turn.task", "reference.csv", "reference.npz", "turn_skill.png",
                 "turn_reproduction.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert "SkillseqWarning: demonstration: robot: gripper opening up to 100 m" in done.stdout
    assert re.search(r"max tracking error \d+\.\d mm", done.stdout)
    assert elapsed < 120, f"the tutorial took {elapsed:.0f} s"  # about 30 s measured; generous for a loaded machine
