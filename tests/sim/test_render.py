"""Rendering works headless whatever the import order, in worker processes too, and fails with one line."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from skillseq.errors import RenderingUnavailable
from skillseq.sim import render
from skillseq.sim.render import BACKEND_VARIABLE
from tests.conftest import headless_environment

HEADLESS = headless_environment()


def run_python(code: str, **extra_env: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env={**HEADLESS, **extra_env},
                          capture_output=True, text=True, timeout=300)


FRAME_STATS = """
    from skillseq.sim.cell import Cell
    from skillseq.sim.render import FrameRenderer
    with FrameRenderer(Cell(), 160, 120) as r:
        image = r.frame()
    print(image.shape, image.dtype, int(image.std() > 5))
"""


@pytest.mark.parametrize("first", ["", "import mujoco", "import mujoco, mujoco.rendering.classic.renderer"])
def test_a_frame_renders_headless_whatever_was_imported_first(first):
    done = run_python(first + "\n" + textwrap.dedent(FRAME_STATS))
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["(120,", "160,", "3)", "uint8", "1"]        # a real picture, not a blank


def test_frames_render_in_spawned_worker_processes():
    code = """
        from concurrent.futures import ProcessPoolExecutor
        from multiprocessing import get_context

        def frame_std(seed):
            import numpy as np
            from skillseq.sim import scene
            from skillseq.sim.cell import Cell
            from skillseq.sim.render import FrameRenderer
            cell = Cell()
            cell.reset(scene.sample_initial_state(np.random.default_rng(seed)))
            with FrameRenderer(cell, 96, 72) as r:
                return float(r.frame().std())

        if __name__ == "__main__":
            with ProcessPoolExecutor(2, mp_context=get_context("spawn")) as pool:
                print(min(pool.map(frame_std, [0, 1])) > 5)
    """
    path = os.path.join(os.environ.get("TMPDIR", "/tmp"), f"skillseq_spawn_{os.getpid()}.py")
    with open(path, "w") as f:
        f.write(textwrap.dedent(code))
    try:
        done = subprocess.run([sys.executable, path], env=HEADLESS, capture_output=True, text=True, timeout=300)
    finally:
        os.remove(path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == "True"


def test_the_backend_order_follows_the_environment():
    assert render.gl_backends({}) == ("egl", "osmesa")
    assert render.gl_backends({"DISPLAY": ":0"}) == ("egl", "osmesa", "glfw")
    assert render.gl_backends({BACKEND_VARIABLE: "OSMesa "}) == ("osmesa",)
    assert render.gl_backends({BACKEND_VARIABLE: "1", "WAYLAND_DISPLAY": "w"}) == ("egl", "osmesa", "glfw")
    assert render.gl_backends({BACKEND_VARIABLE: "off"}) == ()


def test_no_backend_gives_one_clear_error():
    done = run_python(FRAME_STATS, **{BACKEND_VARIABLE: "disable"})
    assert done.returncode != 0
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("skillseq.errors.RenderingUnavailable: cannot create an OpenGL context")
    assert "apt-get install libegl1" in last and BACKEND_VARIABLE in last


def test_an_unknown_camera_is_named():
    from skillseq.sim.cell import Cell
    with pytest.raises(RenderingUnavailable, match="no camera 'nowhere'"):
        render.FrameRenderer(Cell(), 64, 48, camera="nowhere")
