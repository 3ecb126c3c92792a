"""Ctrl-C and SIGTERM at any moment: exit 130 / 143 with at most one line, no traceback, nothing half-written.

The moments that used to break: the first ~0.5 s (the signal arrived while Python imported numpy and pyarrow,
before ``main`` had a handler: a KeyboardInterrupt traceback) and a signal raised inside a native library that
turned it into an error of its own (pyarrow's compute: exit 1 with a TypeError traceback). Each command is run
in children signalled at spread delays from 0 to ~2 s, a few at a time.

Delays count from the moment the child begins loading numpy (seen in /proc/PID/maps), i.e. lsi's imports are
under way: before that the interpreter is still starting (site and the editable install's import hook, ~50 ms)
and a Ctrl-C there is the interpreter's own affair, out of this project's reach.
A child may also end *killed by* the signal (returncode -N, what a shell shows as 128 + N): Python re-raises
SIGINT at exit to tell its parent it was interrupted when the KeyboardInterrupt passed through some C code.
Either way nothing may be left behind and at most the one line printed.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from lsi_tools.core.io import read_dataset

ROWS = 20_000
DELAYS = np.linspace(0.0, 2.0, 10)
BATCH = 5  # children at a time: enough spread in a few seconds on two shared cores
LINES = {signal.SIGINT: "interrupted (nothing was left half-written)",
         signal.SIGTERM: "terminated by SIGTERM (nothing was left half-written)"}


def _lsi(*args: object) -> list[str]:
    return [sys.executable, "-m", "lsi_tools.cli", *map(str, args)]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("signals")
    src = root / "src" / "poses.csv"
    src.parent.mkdir()
    rows = [f"s{i % 40}/{i}.png,1,0,0,0,{i * 0.37!r},{i * 1.3 % 97!r},{i * 0.1 % 5!r}" for i in range(ROWS)]
    src.write_text("image,qw,qx,qy,qz,cx,cy,cz\n" + "\n".join(rows) + "\n")
    ds = root / "ds"
    subprocess.run(_lsi("convert", "csv", src, ds, "--rotation", "world_from_cam", "-q"), check=True)
    return src, ds


def _alive(p: subprocess.Popen) -> bool:
    """Still running, asked without reaping it (Popen.poll would, and the pid could then be reused)."""
    return os.waitid(os.P_PID, p.pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is None


def _loading_numpy(pid: int) -> bool:
    """The child has begun loading numpy: the interpreter's start-up is over and lsi's imports are under way
    (the window where a signal used to be a KeyboardInterrupt traceback)."""
    try:
        return "_multiarray_umath" in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


def _wait_start(p: subprocess.Popen) -> float:
    """Wait until lsi's imports have begun; returns when that was seen."""
    deadline = time.monotonic() + 60
    while _alive(p) and not _loading_numpy(p.pid) and time.monotonic() < deadline:
        time.sleep(0.0005)
    return time.monotonic()


def _signalled(cmds: list[tuple[list[str], float, int]]) -> list[tuple[int, str]]:
    """Start each command, send its signal after its delay; returns (returncode, stderr) per command."""
    results: list[tuple[int, str]] = []
    for i in range(0, len(cmds), BATCH):
        batch = cmds[i:i + BATCH]
        procs = [subprocess.Popen(c, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) for c, _, _ in batch]
        t0 = [_wait_start(p) for p in procs]
        for (_, delay, signum), p, t in sorted(zip(batch, procs, t0, strict=True), key=lambda x: x[0][1] + x[2]):
            time.sleep(max(0.0, t + delay - time.monotonic()))
            if _alive(p):
                p.send_signal(signum)
        for p in procs:
            _, err = p.communicate(timeout=120)
            results.append((p.returncode, err.decode("utf-8", "replace")))
    return results


def _check(code: int, err: str, signum: int) -> None:
    assert "Traceback" not in err, err[-2000:]
    lines = err.strip().splitlines()
    assert code in (0, 128 + signum, -signum), f"exit {code}: {err[-2000:]}"
    assert len(lines) <= 1, err[-2000:]
    if code == 128 + signum:
        assert lines == [LINES[signum]], err


def _no_leftovers(folder: Path) -> None:
    if not folder.exists():  # every run stopped before making it
        return
    left = [p.name for p in folder.iterdir() if ".tmp-" in p.name or p.name.endswith(".lock")]
    assert left == [], left


def _plan(make) -> list[tuple[list[str], float, int]]:  # type: ignore[no-untyped-def]
    """One run per delay, SIGINT and SIGTERM taking turns."""
    sigs = list(LINES)
    return [(make(f"run-{i}"), float(d), sigs[i % 2]) for i, d in enumerate(DELAYS)]


def test_convert_signalled_at_any_moment(dataset, tmp_path):
    src, _ = dataset
    plan = _plan(lambda n: _lsi("convert", "csv", src, tmp_path / n, "--rotation", "world_from_cam", "-q"))
    for (cmd, _, signum), (code, err) in zip(plan, _signalled(plan), strict=True):
        _check(code, err, signum)
        out = Path(cmd[-4])
        if out.exists():  # complete or absent
            assert read_dataset(out).frames.num_rows == ROWS
    _no_leftovers(tmp_path)


def test_split_signalled_at_any_moment(dataset):
    _, ds = dataset
    plan = _plan(lambda n: _lsi("split", ds, "--name", n, "--mode", "spatial", "-q"))
    for (cmd, _, signum), (code, err) in zip(plan, _signalled(plan), strict=True):
        _check(code, err, signum)
        f = ds / "splits" / f"{cmd[cmd.index('--name') + 1]}.parquet"
        if f.exists():
            assert pq.read_table(f).num_rows > 0
    _no_leftovers(ds)
    _no_leftovers(ds / "splits")


def test_validate_html_signalled_at_any_moment(dataset, tmp_path):
    _, ds = dataset
    plan = _plan(lambda n: _lsi("validate", ds, "--html", tmp_path / f"{n}.html", "-q"))
    for (cmd, _, signum), (code, err) in zip(plan, _signalled(plan), strict=True):
        _check(code, err, signum)
        html = Path(cmd[-2])
        if html.exists():
            assert html.read_text().rstrip().endswith("</html>")
    _no_leftovers(tmp_path)


CHILD = """
import os, signal, sys, time
import lsi_tools.cli
import lsi_tools.cli.schema as schema

def wrapped(args):
    # what a native library does with an exception raised by a signal handler inside its callback: catches
    # it and raises an error of its own (pyarrow's compute argument packing: TypeError)
    try:
        os.kill(os.getpid(), signal.{sig})
        for _ in range(10 ** 8):
            pass
    except BaseException:
        pass
    raise TypeError("Got unexpected argument type <class 'int'> for compute function")

def compute(args):
    import numpy as np, pyarrow as pa, pyarrow.compute as pc
    a = pa.array(np.arange(10_000, dtype=np.float64))
    print("ready", flush=True)
    while True:
        pc.min_max(pc.add(a, 1))
        pc.sort_indices(pc.multiply(a, 2.5))

schema.run = {func}
sys.exit(lsi_tools.cli.main(["schema"]))
"""


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_signal_a_library_wraps_is_still_the_signal(sig):
    p = subprocess.run([sys.executable, "-c", CHILD.format(sig=sig, func="wrapped")], capture_output=True,
                       text=True, timeout=60)
    signum = getattr(signal, sig)
    assert p.returncode == 128 + signum and p.stderr.strip() == LINES[signum], p.stderr[-2000:]


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_signal_inside_pyarrow_compute(sig):
    signum = getattr(signal, sig)
    for delay in (0.0, 0.1):
        p = subprocess.Popen([sys.executable, "-c", CHILD.format(sig=sig, func="compute")],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert p.stdout.readline().strip() == "ready"
        time.sleep(delay)
        p.send_signal(signum)
        _, err = p.communicate(timeout=60)
        assert p.returncode == 128 + signum and err.strip() == LINES[signum], err[-2000:]


def test_in_process_main_leaves_the_signal_state_as_it_found_it():
    """Tests and ``lsi demo`` call main() in-process: handlers and the signal mask come back unchanged."""
    from lsi_tools.cli import STOPS, main

    before = ({s: signal.getsignal(s) for s in STOPS}, signal.pthread_sigmask(signal.SIG_BLOCK, []))
    assert main(["schema", "--json"]) == 0
    assert ({s: signal.getsignal(s) for s in STOPS}, signal.pthread_sigmask(signal.SIG_BLOCK, [])) == before
