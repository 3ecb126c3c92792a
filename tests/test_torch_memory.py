"""reuse_freed_memory: large freed blocks stay in the heap for reuse instead of being mapped (and
zero-filled by the kernel) again on every pass; after the block, glibc's behaviour is back and the kept
memory is handed back."""

from __future__ import annotations

import ctypes
import platform

import numpy as np
import pytest

from lsi_tools.torch.memory import reuse_freed_memory

pytestmark = pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc",
                                reason="the setting exists in glibc's malloc only")
BLOCK = 48_000_000  # above glibc's largest dynamic mmap threshold (32 MiB): by default always its own mapping


class _Mallinfo2(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                               "fsmblks", "uordblks", "fordblks", "keepcost")]


def _info() -> _Mallinfo2:
    libc = ctypes.CDLL(None)
    if not hasattr(libc, "mallinfo2"):
        pytest.skip("glibc older than 2.33 (no mallinfo2)")
    libc.mallinfo2.restype = _Mallinfo2
    return libc.mallinfo2()


def test_freed_blocks_stay_in_the_heap_inside_and_are_handed_back_after():
    base = _info().hblkhd
    a = np.ones(BLOCK // 8)
    assert _info().hblkhd >= base + BLOCK                # by default: a mapping of its own
    del a
    with reuse_freed_memory():
        with reuse_freed_memory():                       # nesting keeps the setting until the outer block ends
            pass
        a = np.ones(BLOCK // 8)
        assert _info().hblkhd < base + BLOCK             # inside: from the heap ...
        del a
        assert _info().fordblks >= BLOCK                 # ... and, freed, it stays there for the next pass
    assert _info().fordblks < BLOCK                      # after: handed back (malloc_trim)
    a = np.ones(BLOCK // 8)
    assert _info().hblkhd >= base + BLOCK                # and glibc maps such blocks again
    del a
