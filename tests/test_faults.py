"""Faults: a writer killed at any moment leaves OUT either absent/old or complete, never half; the next run
removes what it left; a reader never sees a replaced OUT missing; two writers of one target cannot both win.

Runs the real command in subprocesses on a pose CSV big enough (~1 s of work) to be killed mid-run.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from lsi_tools.core.io import read_dataset

ROWS = 60_000


@pytest.fixture(scope="module")
def big_csv(tmp_path_factory) -> Path:
    src = tmp_path_factory.mktemp("faults") / "src" / "poses.csv"
    src.parent.mkdir()
    rows = [f"s{i % 50}/{i}.png,1,0,0,0,{i * 0.37!r},{i * 1.3!r},{i * 0.1!r}" for i in range(ROWS)]
    src.write_text("image,qw,qx,qy,qz,cx,cy,cz\n" + "\n".join(rows) + "\n")
    return src


def convert_cmd(src: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "lsi_tools.cli", "convert", "csv", str(src), str(out), "--rotation",
            "world_from_cam", "-q", *extra]


def leftovers(out: Path) -> list[str]:
    return sorted(p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}."))


def state(out: Path) -> str:
    """'absent' or the scene of a complete dataset; anything else fails the test."""
    if not out.exists():
        return "absent"
    ds = read_dataset(out)
    assert ds.frames.num_rows == ROWS
    return ds.frames.column("scene")[0].as_py()


@pytest.mark.parametrize("delay", [0.4, 0.8, 1.2, 1.6])
def test_sigkill_during_convert_and_overwrite(big_csv, tmp_path, delay):
    out = tmp_path / "out"
    assert subprocess.run(convert_cmd(big_csv, out, "--scene", "old")).returncode == 0
    p = subprocess.Popen(convert_cmd(big_csv, out, "--scene", "new", "--overwrite"))
    time.sleep(delay)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert state(out) in ("old", "new")          # complete, old or new, whatever the moment
    assert subprocess.run(convert_cmd(big_csv, out, "--scene", "again", "--overwrite")).returncode == 0
    assert state(out) == "again" and leftovers(out) == []   # the next run removed what the killed one left


def test_sigkill_during_a_first_convert_leaves_no_out(big_csv, tmp_path):
    out = tmp_path / "out"
    p = subprocess.Popen(convert_cmd(big_csv, out))
    time.sleep(0.9)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert state(out) in ("absent", "csv")
    assert subprocess.run(convert_cmd(big_csv, out, "--overwrite")).returncode == 0
    assert leftovers(out) == []


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGHUP, 129), (signal.SIGINT, 130)])
def test_sigterm_sighup_sigint_clean_up_at_once(big_csv, tmp_path, sig, code):
    out = tmp_path / "out"
    p = subprocess.Popen(convert_cmd(big_csv, out), stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 20
    while not leftovers(out) and p.poll() is None and time.time() < deadline:  # wait until it is writing
        time.sleep(0.01)
    p.send_signal(sig)
    _, err = p.communicate()
    if p.returncode == 0:
        pytest.skip("the conversion finished before the signal arrived")
    assert p.returncode == code, err
    assert "Traceback" not in err and leftovers(out) == [] and not out.exists()


def test_a_reader_never_sees_a_replaced_out_missing(big_csv, tmp_path):
    out = tmp_path / "out"
    assert subprocess.run(convert_cmd(big_csv, out)).returncode == 0
    missing, polls, stop = [0], [0], threading.Event()

    def poll() -> None:
        while not stop.is_set():
            polls[0] += 1
            if not (out / "frames.parquet").is_file():
                missing[0] += 1

    t = threading.Thread(target=poll)
    t.start()
    try:
        for _ in range(3):
            assert subprocess.run(convert_cmd(big_csv, out, "--overwrite")).returncode == 0
    finally:
        stop.set()
        t.join()
    assert polls[0] > 1000 and missing[0] == 0


def test_two_writers_of_one_target_one_wins(big_csv, tmp_path):
    out = tmp_path / "out"
    procs = [subprocess.Popen(convert_cmd(big_csv, out), stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = [(p.wait(), p.stderr.read()) for p in procs]  # type: ignore[union-attr]
    codes = sorted(c for c, _ in results)
    assert codes == [0, 1], results
    loser = next(e for c, e in results if c == 1)
    assert "another lsi process" in loser or "already exists" in loser
    assert state(out) == "csv" and leftovers(out) == []


def test_stale_temporaries_of_dead_writers_are_removed(big_csv, tmp_path):
    out = tmp_path / "out"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    junk = tmp_path / f".out.tmp-{dead.pid}-0123abcd"
    (junk / "sub").mkdir(parents=True)
    mine = tmp_path / f".out.tmp-{os.getpid()}-0123abcd"   # a live writer's: kept
    mine.mkdir()
    assert subprocess.run(convert_cmd(big_csv, out)).returncode == 0
    assert not junk.exists() and mine.exists()


def test_a_signal_between_the_builder_and_its_block_leaves_no_temporary(tmp_path):
    """A signal can land after atomic_dir has made its folder but before the with-block runs (no except of
    the builder sees it); the CLI then removes every temporary still registered (remove_live)."""
    from lsi_tools.core.atomic import LIVE, atomic_dir, atomic_file, remove_live

    out = tmp_path / "out"
    builder = atomic_dir(out)
    tmp = builder.__enter__()               # the folder exists; the block never starts (as if interrupted here)
    (tmp / "half.txt").write_text("x")
    writer = atomic_file(tmp_path / "r.json")  # kept: a dropped builder is closed (and cleans up) at once
    f = writer.__enter__()
    f.write_text("{")
    assert tmp.is_dir() and f.is_file() and {tmp, f} <= LIVE
    remove_live()
    assert not tmp.exists() and not f.exists() and not out.exists() and not ({tmp, f} & LIVE)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in tmp_path.iterdir()
                                                                if p.name.endswith(".lock"))


def test_remove_live_releases_a_lock_whose_writer_never_finished(tmp_path):
    from lsi_tools.core.atomic import HELD, remove_live, target_lock

    out = tmp_path / "out"
    holder = target_lock(out)
    holder.__enter__()                      # held, as when a signal stops the writer inside its block
    lock = tmp_path / ".out.lock"
    assert lock.is_file() and lock in HELD
    remove_live()
    assert not lock.exists() and lock not in HELD
    with target_lock(out):                  # free again for the next writer
        assert lock.is_file()
    assert not lock.exists()
