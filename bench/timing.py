"""Wall-clock timing shared by the benchmark scripts (run them as ``python bench/<name>.py``)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def median_seconds(function: Callable[[], object], n_runs: int) -> float:
    """Median wall time of ``function()`` over ``n_runs`` calls after one warm-up call, in seconds."""
    return median_wall_and_cpu(function, n_runs)[0]


def median_wall_and_cpu(function: Callable[[], object], n_runs: int) -> tuple[float, float]:
    """Median wall and CPU (process) time of ``function()`` over ``n_runs`` calls after one warm-up call, in
    seconds: on a shared machine the CPU time is what the call itself costs."""
    function()
    wall, cpu = [], []
    for _ in range(n_runs):
        start, start_cpu = time.perf_counter(), time.process_time()
        function()
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return statistics.median(wall), statistics.median(cpu)
