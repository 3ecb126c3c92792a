"""Keeping freed memory for reuse while torch runs many same-sized passes (glibc only; elsewhere a no-op).

glibc's malloc serves every block above its mmap threshold (128 KiB at first, at most 32 MiB) with a fresh
mmap and returns it on free, and trims the heap's free top. A CNN pass allocates and frees tens of
such blocks (activations of 13-50 MB for a batch of 32 crops), so the kernel zero-fills those pages again
on every pass: on this project's 2-core machine a third of the backbone's CPU time was system time
(22 of 58 ms a crop). Inside ``reuse_freed_memory`` blocks come from the heap and freed ones stay there
for the next pass: 29.4 -> 17.6 ms a crop (benchmarks/RESULTS.md). On leaving, the free memory is handed back
(``malloc_trim``) and the thresholds stay fixed at glibc's own ceilings for its dynamic ones (32 MiB for mmap,
64 MiB for trimming): glibc's dynamic adjustment cannot be switched back on. glibc before 2.35 refuses an mmap
threshold above 32 MiB; then 32 MiB is used. Nothing is changed when the user tuned malloc already
(``MALLOC_MMAP_THRESHOLD_``, ``MALLOC_TRIM_THRESHOLD_`` or ``GLIBC_TUNABLES`` in the environment).
"""

from __future__ import annotations

import ctypes
import os
import platform
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_KEEP = 1 << 30          # blocks up to 1 GiB from the heap; free heap top up to 1 GiB kept
_AFTER_MMAP = 32 << 20   # glibc's ceiling for its own dynamic mmap threshold (64-bit)
_AFTER_TRIM = 64 << 20   # twice that, as glibc's dynamic rule keeps it
_lock = threading.Lock()
_depth = 0


def _glibc() -> Any | None:
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return None
    if any(k in os.environ for k in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "GLIBC_TUNABLES")):
        return None  # the user's own malloc tuning wins
    try:
        return ctypes.CDLL(None)
    except OSError:
        return None


@contextmanager
def reuse_freed_memory() -> Iterator[None]:
    """Within the block, large freed blocks stay in the heap for reuse (nested blocks are fine)."""
    global _depth
    libc = _glibc()
    if libc is None:
        yield
        return
    with _lock:
        if _depth == 0:
            if not libc.mallopt(_M_MMAP_THRESHOLD, _KEEP):  # glibc < 2.35: at most its dynamic ceiling
                libc.mallopt(_M_MMAP_THRESHOLD, _AFTER_MMAP)
            libc.mallopt(_M_TRIM_THRESHOLD, _KEEP)
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                libc.mallopt(_M_MMAP_THRESHOLD, _AFTER_MMAP)
                libc.mallopt(_M_TRIM_THRESHOLD, _AFTER_TRIM)
                libc.malloc_trim(0)
