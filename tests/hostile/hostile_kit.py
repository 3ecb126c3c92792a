"""The hostile suite's runner: ``lsi`` in a child process, with its peak memory and a hard memory ceiling.

    from hostile_kit import run_cli, assert_one_line
    res = run_cli("convert", "rig", ..., limit_mb=1024)
    assert_one_line(res, "rig.yaml:3", code=1)     # exit code, one stderr line naming it, no traceback
    assert res.peak_mb < 1024                      # the child's peak resident memory (ru_maxrss)

A bomb must be refused before it is read: the child runs under RLIMIT_AS (a ceiling well above the asserted peak,
so a regression shows as a failed assertion, not as a machine that swaps), and its ru_maxrss is what is asserted.
"""

from __future__ import annotations

import contextlib
import os
import resource
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

CEILING_MB = 4096  # the child's address-space ceiling: a bomb that gets through fails fast instead of swapping


@dataclass(frozen=True)
class Proc:
    code: int
    out: str
    err: str
    peak_mb: float
    wall_s: float


def _limit(mb: int) -> None:
    resource.setrlimit(resource.RLIMIT_AS, (mb << 20, mb << 20))


def _reap(p: subprocess.Popen, stdin: bytes | None, timeout: float) -> tuple[int, bytes, bytes, float]:
    """Read the child's output, then reap it with wait4 for ITS OWN peak memory (RUSAGE_CHILDREN would be the
    largest child of the whole test session)."""
    bufs: dict[str, bytes] = {}

    def drain(name: str, f) -> None:  # type: ignore[no-untyped-def]
        bufs[name] = f.read()

    pipes = (("out", p.stdout), ("err", p.stderr))
    readers = [threading.Thread(target=drain, args=(n, f), daemon=True) for n, f in pipes]
    for t in readers:
        t.start()
    if p.stdin is not None:
        with contextlib.suppress(BrokenPipeError):
            p.stdin.write(stdin or b"")
            p.stdin.close()
    deadline = time.monotonic() + timeout
    while True:
        pid, status, usage = os.wait4(p.pid, os.WNOHANG)
        if pid:
            break
        if time.monotonic() > deadline:
            p.kill()
            os.wait4(p.pid, 0)
            raise AssertionError(f"ran past {timeout} s")
        time.sleep(0.01)
    p.returncode = os.waitstatus_to_exitcode(status)
    for t in readers:
        t.join(10)
    return p.returncode, bufs.get("out", b""), bufs.get("err", b""), usage.ru_maxrss / 1024


def run_cli(*args: object, ceiling_mb: int = CEILING_MB, timeout: float = 120, env: dict[str, str] | None = None,
            cwd: Path | None = None, stdin: bytes | None = None, signal_after: float | None = None,
            signum: int = signal.SIGINT) -> Proc:
    """``python -m lsi_tools.cli ARGS`` in a fresh process; ``signal_after`` sends ``signum`` that many seconds
    after the start. Returns exit code, output, peak resident memory in MiB, wall time. A bytes argument is
    passed as bytes (names that are not UTF-8)."""
    cmd = [sys.executable, "-m", "lsi_tools.cli", *[a if isinstance(a, bytes) else str(a) for a in args]]
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdin=subprocess.PIPE if stdin is not None else subprocess.DEVNULL,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, env={**os.environ, **(env or {})}, cwd=cwd,
                         preexec_fn=lambda: _limit(ceiling_mb))
    if signal_after is not None:
        time.sleep(signal_after)
        # look without reaping (Popen.poll would reap, and wait4 below would find no child)
        if os.waitid(os.P_PID, p.pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is None:
            os.kill(p.pid, signum)
    code, out, err, peak = _reap(p, stdin, timeout)
    return Proc(code, out.decode("utf-8", "replace"), err.decode("utf-8", "replace"), peak, time.perf_counter() - t0)


def run_py(code: str, ceiling_mb: int = CEILING_MB, timeout: float = 120) -> Proc:
    """A Python snippet in a fresh process under the same ceiling (for library calls without a CLI verb)."""
    t0 = time.perf_counter()
    p = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, preexec_fn=lambda: _limit(ceiling_mb))
    rc, out, err, peak = _reap(p, None, timeout)
    return Proc(rc, out.decode("utf-8", "replace"), err.decode("utf-8", "replace"), peak, time.perf_counter() - t0)


def assert_one_line(res: Proc, *needles: str, code: int = 1) -> None:
    """Exit ``code``, exactly one line on stderr that names every needle, and no traceback."""
    text = " ".join(res.err.split())
    assert res.code == code, f"exit {res.code}, expected {code}: {res.err[-2000:]}"
    assert "Traceback" not in res.err, res.err[-2000:]
    assert len(res.err.strip().splitlines()) == 1, res.err[-2000:]
    for n in needles:
        assert n in text, f"{n!r} not in: {res.err[-1000:]}"
