"""Headless rendering of the cell: frames from a fixed camera, PNG stills and MP4/GIF rollouts.

MuJoCo's own ``mujoco.Renderer`` picks its OpenGL backend once, from ``MUJOCO_GL``, when ``mujoco`` is
first imported: on a machine without a display and without the variable set it picks GLFW and fails at
the first frame. So :class:`FrameRenderer` creates its offscreen context itself, whatever the import
order: the backend named by ``MUJOCO_GL`` when set, otherwise EGL, then OSMesa, then GLFW where a
display exists. Where none works, :class:`~skillseq.errors.RenderingUnavailable` says what to install.
On machines without a GPU, EGL runs on Mesa's software rasteriser (costs in ``docs/simulation.md``).
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Iterable, Mapping
from pathlib import Path

import mujoco
import numpy as np

from skillseq.errors import RenderingUnavailable
from skillseq.sim.cell import Cell

BACKEND_VARIABLE = "MUJOCO_GL"
"""The environment variable that names an OpenGL backend (``egl``, ``osmesa``, ``glfw``; ``disable``)."""

RENDERING_VARIABLES = (BACKEND_VARIABLE, "PYOPENGL_PLATFORM", "DISPLAY", "WAYLAND_DISPLAY")
"""The environment variables that decide which OpenGL backend renders (a user who set none of them on a
headless machine gets EGL)."""

_HEADLESS_BACKENDS = ("egl", "osmesa")
_ALIASES = {"": None, "enable": None, "enabled": None, "on": None, "true": None, "1": None}


def gl_backends(environ: Mapping[str, str] = os.environ) -> tuple[str, ...]:
    """The OpenGL backends to try, in order: the one ``MUJOCO_GL`` names when set, else EGL, OSMesa, and
    GLFW where a display (``DISPLAY`` or ``WAYLAND_DISPLAY``) exists; none when it says ``disable``."""
    requested = environ.get(BACKEND_VARIABLE, "").strip().lower()
    if requested in ("disable", "disabled", "off", "false", "0"):
        return ()
    if _ALIASES.get(requested, requested) is not None:
        return (requested,)
    display = environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY")
    return _HEADLESS_BACKENDS + (("glfw",) if display else ())


def gl_context(width: int, height: int):
    """A current offscreen OpenGL context of at least ``width`` × ``height`` for MuJoCo's renderer.

    Returns the backend's ``GLContext`` (call ``free()`` when done). Raises
    :class:`~skillseq.errors.RenderingUnavailable` naming every backend tried and why it failed.
    """
    failures = []
    for backend in gl_backends():
        try:
            module = importlib.import_module(f"mujoco.{backend}")
            context = module.GLContext(width, height)
            context.make_current()
            return context
        except Exception as exc:  # noqa: BLE001 - each backend fails in its own way (ImportError, OSError, RuntimeError, GLError)
            failures.append(f"{backend}: {type(exc).__name__}: {str(exc).strip().splitlines()[0] if str(exc).strip() else ''}")
    tried = "; ".join(failures) if failures else "MUJOCO_GL disables rendering"
    raise RenderingUnavailable(
        f"cannot create an OpenGL context for rendering ({tried}); install EGL or OSMesa "
        "(Debian/Ubuntu: apt-get install libegl1 libgl1, or libosmesa6) or set MUJOCO_GL to a working backend")


class FrameRenderer:
    """Renders RGB frames ``(height, width, 3) uint8`` of a :class:`Cell` from a named camera.

    Use as a context manager (frees the GL context)::

        with FrameRenderer(cell) as r:
            image = r.frame()
    """

    def __init__(self, cell: Cell, width: int = 640, height: int = 480, camera: str = "cell",
                 shadows: bool = True):
        model = cell.model
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise RenderingUnavailable(
                f"frame size {width}x{height} exceeds the cell's offscreen buffer "
                f"{model.vis.global_.offwidth}x{model.vis.global_.offheight}")
        self.cell = cell
        self.width, self.height = width, height
        self._gl = gl_context(width, height)
        self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._context)
        self._scene = mujoco.MjvScene(model, maxgeom=10_000)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadows
        self._scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if self._camera.fixedcamid < 0:
            raise RenderingUnavailable(f"the cell has no camera {camera!r}")
        self._options = mujoco.MjvOption()
        # group 3 holds the collision boxes, group 4 the TCP site: hidden in pictures
        self._options.geomgroup[3] = 0
        self._options.sitegroup[4] = 0
        self._viewport = mujoco.MjrRect(0, 0, width, height)
        self._pixels = np.empty((height, width, 3), dtype=np.uint8)

    def frame(self) -> np.ndarray:
        """The current state as an image ``(height, width, 3)`` uint8."""
        model = self.cell.model
        self._gl.make_current()
        mujoco.mjv_updateScene(model, self.cell.data, self._options, None, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL.value, self._scene)
        mujoco.mjr_render(self._viewport, self._scene, self._context)
        mujoco.mjr_readPixels(self._pixels, None, self._viewport, self._context)
        return np.flipud(self._pixels).copy()       # OpenGL rows run bottom-up

    def close(self) -> None:
        if self._gl is not None:
            self._gl.make_current()
            self._context.free()
            self._gl.free()
            self._gl = None

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def save_png(cell: Cell, path: str | Path, width: int = 1280, height: int = 960, camera: str = "cell") -> Path:
    """Write the current state of ``cell`` to a PNG at ``path``; returns the path."""
    import imageio.v3 as iio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with FrameRenderer(cell, width, height, camera) as r:
        iio.imwrite(path, r.frame())
    return path


def write_video(frames: Iterable[np.ndarray], path: str | Path, fps: int = 25) -> Path:
    """Write frames ``(H, W, 3) uint8`` to ``path``: MP4 (H.264 via the ffmpeg of imageio-ffmpeg) or
    an animated GIF, chosen by the suffix; returns the path."""
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".gif":
        imageio.mimsave(path, list(frames), duration=1.0 / fps, loop=0)
    else:
        with imageio.get_writer(path, fps=fps, codec="libx264", quality=7, macro_block_size=8) as w:
            for f in frames:
                w.append_data(f)
    return path


class VideoRecorder:
    """Collects frames at ``fps`` while a rollout runs: pass :meth:`callback` as a step hook.

    ``callback(cell)`` is called by the runner after every physics step and renders a frame whenever
    simulated time has advanced by ``1/fps`` since the last one.
    """

    def __init__(self, cell: Cell, fps: int = 25, width: int = 640, height: int = 480, camera: str = "cell",
                 shadows: bool = True):
        self.fps = fps
        self.frames: list[np.ndarray] = []
        # shadows cost ~2.5× per frame on the CPU rasteriser (0.28 s vs 0.1 s at 320×240)
        self._renderer = FrameRenderer(cell, width, height, camera, shadows=shadows)
        self._next = 0.0
        self.cell = cell

    def callback(self, cell: Cell | None = None) -> None:
        if self.cell.time + 1e-9 >= self._next:
            self.frames.append(self._renderer.frame())
            self._next += 1.0 / self.fps

    def hold(self, seconds: float = 1.0) -> None:
        """Append a still of the current state lasting ``seconds`` (e.g. to show the outcome at the end)."""
        still = self._renderer.frame()
        self.frames.extend([still] * max(1, int(round(seconds * self.fps))))

    def save(self, path: str | Path) -> Path:
        self._renderer.close()
        return write_video(self.frames, path, self.fps)



def record_scripted_task(sequence: str, seed: int, path: str | Path, fps: int = 25, width: int = 640,
                         height: int = 480) -> tuple[Path, bool]:
    """Run the scripted task ``sequence`` (e.g. 'a2') from ``seed`` and write its video to ``path``
    (MP4 or GIF by suffix). Returns the path and whether the task succeeded."""
    from skillseq.sim.demonstrator import ScriptedDemonstrator
    from skillseq.sim.tasks import run_scripted_task

    demonstrator = ScriptedDemonstrator()
    recorder = VideoRecorder(demonstrator.cell, fps=fps, width=width, height=height)
    run = run_scripted_task(sequence, seed, hook=recorder.callback, demonstrator=demonstrator)
    recorder.hold(1.0)  # a short still at the end so that the result can be seen
    return recorder.save(path), bool(run.verdict)
