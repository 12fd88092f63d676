"""Fixtures of the simulation tests; skip the whole folder when the ``sim`` extra is missing.

The 20-trial (skills) and 10-trial (tasks) success statistics take about ten minutes on one core,
so they carry ``@pytest.mark.slow`` and run only with ``SKILLSEQ_SLOW=1``::

    SKILLSEQ_SLOW=1 .venv/bin/python -m pytest tests/sim -m slow

The default run keeps one seeded trial of every skill instance and task sequence.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

pytest.importorskip("mujoco")

HERE = Path(__file__).parent


def pytest_configure(config) -> None:
    config.addinivalue_line("markers", "slow: long statistics runs of the simulator (enable with SKILLSEQ_SLOW=1)")


def pytest_collection_modifyitems(config, items) -> None:
    if os.environ.get("SKILLSEQ_SLOW") == "1":
        return
    skip = pytest.mark.skip(reason="slow simulator statistics: set SKILLSEQ_SLOW=1 to run")
    for item in items:
        if "slow" in item.keywords and HERE in Path(item.fspath).parents:
            item.add_marker(skip)
