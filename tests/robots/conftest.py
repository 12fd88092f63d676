"""Tests of skillseq.robots; the ones needing franky-control and franky-sim carry ``@pytest.mark.franka``."""

from __future__ import annotations


def pytest_configure(config) -> None:
    config.addinivalue_line("markers", "franka: needs the franka extra (franky-control) and franky-sim; starts "
                            "franky-sim on loopback (run alone with -m franka)")
