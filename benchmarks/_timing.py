"""Timing shared by the benchmark scripts (run as `python benchmarks/<script>.py`, so this folder is on sys.path)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def best_of(k: int, fn: Callable[[], T]) -> tuple[float, T]:
    """Fastest of k runs in seconds (the machine may be shared; the minimum is the least disturbed run) and
    the result of the last run."""
    best, out = float("inf"), None
    for _ in range(k):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out  # type: ignore[return-value]
