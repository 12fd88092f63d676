"""Headless rendering of the cell: frames from a fixed camera, PNG stills and MP4/GIF rollouts.

Set ``MUJOCO_GL=egl`` (done here when unset) before MuJoCo creates a GL context; on these machines
EGL falls back to Mesa's software rasteriser, about 60 ms for a 640×480 frame.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from collections.abc import Iterable  # noqa: E402
from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from skillseq.sim.cell import Cell  # noqa: E402


class FrameRenderer:
    """Renders RGB frames ``(height, width, 3) uint8`` of a :class:`Cell` from a named camera.

    Use as a context manager (closes the GL context)::

        with FrameRenderer(cell) as r:
            image = r.frame()
    """

    def __init__(self, cell: Cell, width: int = 640, height: int = 480, camera: str = "cell",
                 shadows: bool = True):
        self.cell = cell
        self.camera = camera
        self._renderer = mujoco.Renderer(cell.model, height=height, width=width)
        self._options = mujoco.MjvOption()
        # group 3 holds the collision boxes, group 4 the TCP site: hidden in pictures
        self._options.geomgroup[3] = 0
        self._options.sitegroup[4] = 0
        scene = self._renderer.scene
        scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadows
        scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False

    def frame(self) -> np.ndarray:
        """The current state as an image ``(height, width, 3)`` uint8."""
        self._renderer.update_scene(self.cell.data, camera=self.camera, scene_option=self._options)
        scene = self._renderer.scene
        scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        return self._renderer.render().copy()

    def close(self) -> None:
        self._renderer.close()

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
