"""reuse_freed_memory: large freed blocks stay in the heap for reuse instead of being mapped (and
zero-filled by the kernel) again on every pass; after the block, glibc's behaviour is back and the kept
memory is handed back."""

from __future__ import annotations

import ctypes
import platform
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc",
                                reason="the setting exists in glibc's malloc only")


CHECK = r"""
import ctypes
import numpy as np
from lsi_tools.torch.memory import reuse_freed_memory

BLOCK = 48_000_000  # above glibc's largest dynamic mmap threshold (32 MiB): by default a mapping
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
    assert info().hblkhd < base + BLOCK, "inside: from the heap"
    del a
    assert info().fordblks >= BLOCK, "freed, it stays in the heap for the next pass"
assert info().fordblks < BLOCK, "after: handed back"
a = np.ones(BLOCK // 8)
assert info().hblkhd >= base + BLOCK, "after: glibc maps such blocks again"
print("ok")
"""


def test_freed_blocks_stay_in_the_heap_inside_and_are_handed_back_after():
    # In a fresh process: in this one, earlier tests may have left free heap chunks that serve any block.
    if not hasattr(ctypes.CDLL(None), "mallinfo2"):
        pytest.skip("glibc older than 2.33 (no mallinfo2)")
    run = subprocess.run([sys.executable, "-c", CHECK], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0 and run.stdout.strip() == "ok", run.stderr[-800:]
