"""Timing shared by the benchmark scripts (run as `python benchmarks/<name>.py`, so this
module sits on their import path)."""

from __future__ import annotations

import time
from typing import Callable


def best_time(fn: Callable[[], object], repeats: int) -> float:
    """Fastest of `repeats` calls in seconds: on a shared machine the minimum is the cost
    of the call itself; the mean also counts other processes' time slices."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best
