"""Timing shared by the benchmark scripts (run as `python benchmarks/<script>.py`, so this folder is on sys.path)."""

from __future__ import annotations

import os
import sys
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


def small() -> bool:
    """The small mode: ``LSI_BENCH_SMALL=1`` in the environment or ``--small`` on the command line. The same code
    paths on inputs that take seconds, not minutes; tests/test_benchmarks.py runs every benchmark this way so
    none of them rots. Its numbers say the benchmark works, not how fast lsi is."""
    if "--small" in sys.argv:
        sys.argv.remove("--small")
        os.environ["LSI_BENCH_SMALL"] = "1"
    return os.environ.get("LSI_BENCH_SMALL") == "1"


def ratio(what: str, value: float) -> None:
    """The line every benchmark ends with (the test looks for it): ``ratio <what>: <value>x``."""
    print(f"ratio {what}: {value:.2f}x", flush=True)
