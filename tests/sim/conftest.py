"""Fixtures of the simulation tests; skip the whole folder when the ``sim`` extra is missing."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
pytest.importorskip("mujoco")
