"""Shared test fixtures and hypothesis strategies."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from skillseq.geometry import quaternion

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)


@st.composite
def unit_quaternions(draw) -> np.ndarray:
    """A unit quaternion drawn from a non-degenerate 4-vector."""
    raw = draw(hnp.arrays(float, 4, elements=st.floats(-1.0, 1.0)).filter(lambda v: np.linalg.norm(v) > 0.1))
    return quaternion.normalize(raw)


@st.composite
def robot_points(draw) -> np.ndarray:
    position = draw(hnp.arrays(float, 3, elements=finite))
    gripper = draw(hnp.arrays(float, 1, elements=st.floats(0.0, 0.08)))
    return np.concatenate([position, draw(unit_quaternions()), gripper])


@st.composite
def poses(draw) -> np.ndarray:
    return np.concatenate([draw(hnp.arrays(float, 3, elements=finite)), draw(unit_quaternions())])


def random_quaternions(rng: np.random.Generator, n: int) -> np.ndarray:
    return quaternion.normalize(rng.normal(size=(n, 4)))


def random_robot_states(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.concatenate([rng.normal(size=(n, 3)), random_quaternions(rng, n), rng.uniform(0, 0.08, (n, 1))], axis=1)


def random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.concatenate([rng.normal(size=(n, 3)), random_quaternions(rng, n)], axis=1)


def random_spd(rng: np.random.Generator, d: int, scale: float = 1.0) -> np.ndarray:
    a = rng.normal(size=(d, d))
    return scale * (a @ a.T / d + 0.1 * np.eye(d))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


def baxter_demonstrations():
    """The eight real Baxter valve-turning demonstrations shipped in ``skillseq.datasets`` (frames
    ``valve`` and ``target``, both static; dt = 0.1)."""
    from skillseq.datasets import baxter_valve
    return baxter_valve()


def headless_environment() -> dict[str, str]:
    """This process's environment without the variables that choose a rendering backend or a display: what a
    user on a headless machine who has set nothing for rendering has (``skillseq.sim.render.RENDERING_VARIABLES``;
    without the ``sim`` extra, the display variables only)."""
    try:
        from skillseq.sim.render import RENDERING_VARIABLES as names
    except ImportError:
        names = ("PYOPENGL_PLATFORM", "DISPLAY", "WAYLAND_DISPLAY")
    return {name: value for name, value in os.environ.items() if name not in names}


def dtw_pairs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dynamic time warping of two position sequences; returns the aligned index pairs."""
    cost = np.linalg.norm(a[:, None] - b[None], axis=2)
    total = np.full((len(a) + 1, len(b) + 1), np.inf)
    total[0, 0] = 0.0
    for i in range(1, len(a) + 1):
        for j in range(1, len(b) + 1):
            total[i, j] = cost[i - 1, j - 1] + min(total[i - 1, j], total[i, j - 1], total[i - 1, j - 1])
    i, j, pairs = len(a), len(b), []
    while i > 0 and j > 0:
        pairs.append((i - 1, j - 1))
        step = int(np.argmin([total[i - 1, j - 1], total[i - 1, j], total[i, j - 1]]))
        i, j = (i - 1, j - 1) if step == 0 else (i - 1, j) if step == 1 else (i, j - 1)
    return np.array(pairs[::-1])
