"""reuse_freed_memory: large freed blocks stay in the heap for reuse instead of being mapped (and
zero-filled by the kernel) again on every pass; after the block the kept memory is handed back and blocks above
32 MiB are mapped again."""

from __future__ import annotations

import ctypes
import os
import platform
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc",
                                reason="the setting exists in glibc's malloc only")


CHECK = r"""
import ctypes, platform, sys
import numpy as np
from lsi_tools.torch.memory import reuse_freed_memory

new_glibc = tuple(int(x) for x in platform.libc_ver()[1].split(".")[:2]) >= (2, 35)
# Above glibc's largest dynamic mmap threshold (32 MiB), so by default a mapping of its own; before 2.35
# glibc accepts no threshold above 32 MiB, so there a 24 MB block shows the same.
BLOCK = 48_000_000 if new_glibc else 24_000_000
class Mallinfo2(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                               "fsmblks", "uordblks", "fordblks", "keepcost")]
libc = ctypes.CDLL(None)
libc.mallinfo2.restype = Mallinfo2
info = libc.mallinfo2
base = info().hblkhd
a = np.ones(BLOCK // 8)
assert info().hblkhd >= base + BLOCK, "by default: a mapping of its own"
del a
with reuse_freed_memory():
    with reuse_freed_memory():          # nesting keeps the setting until the outer block ends
        pass
    a = np.ones(BLOCK // 8)
    if sys.argv[1] == "tuned":          # the user's own malloc settings: left alone, still a mapping
        assert info().hblkhd >= base + BLOCK, "tuned: left alone"
        print("ok")
        sys.exit(0)
    assert info().hblkhd < base + BLOCK, "inside: from the heap"
    del a
    assert info().fordblks >= BLOCK, "freed, it stays in the heap for the next pass"
assert info().fordblks < BLOCK, "after: handed back"
if BLOCK > 32 << 20:
    a = np.ones(BLOCK // 8)
    assert info().hblkhd >= base + BLOCK, "after: blocks above 32 MiB are mapped again"
print("ok")
"""
TUNING = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "GLIBC_TUNABLES")


def _check(mode: str, **extra: str) -> None:
    if not hasattr(ctypes.CDLL(None), "mallinfo2"):
        pytest.skip("glibc older than 2.33 (no mallinfo2)")
    env = {k: v for k, v in os.environ.items() if k not in TUNING} | extra
    run = subprocess.run([sys.executable, "-c", CHECK, mode], capture_output=True, text=True, timeout=120, env=env)
    assert run.returncode == 0 and run.stdout.strip() == "ok", run.stderr[-800:]


def test_freed_blocks_stay_in_the_heap_inside_and_are_handed_back_after():
    # In a fresh process: in this one, earlier tests may have left free heap chunks that serve any block.
    _check("plain")


def test_a_user_who_tuned_malloc_is_left_alone():
    # The user's threshold (here glibc's initial 128 KiB, fixed) stays: the block is still a mapping inside.
    _check("tuned", MALLOC_MMAP_THRESHOLD_="131072")
