"""Every export format on a disk that fills up: one line naming the destination, exit 1, nothing left behind.

The full disk is simulated with RLIMIT_FSIZE (writes past the limit fail with EFBIG; SIGXFSZ ignored), which
needs no root and hits a native writer (pycolmap's C++, SQLite) the same way as ENOSPC. COLMAP's text and
binary writers do not check their streams: a cut-short model used to be exported with exit 0.
"""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from lsi_tools.cli import main

FORMATS = ["colmap", "kapture", "lamar", "nerfstudio", "hloc", "glb", "posenet", "tum"]
LIMITS = [200, 5000]  # bytes per file: the first file fails, then a later one


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from sevenscenes_fakes import tiny_scene

    root = tmp_path_factory.mktemp("fulldisk")
    tiny_scene(root / "src", frames=30)
    assert main(["convert", "7scenes", str(root / "src"), str(root / "ds"), "-q"]) == 0
    return root / "ds"


def _pre(limit: int):  # type: ignore[no-untyped-def]
    def set_limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return set_limit


@pytest.mark.parametrize("fmt", FORMATS)
def test_export_on_a_full_disk_is_one_line_and_leaves_nothing(dataset, tmp_path, fmt):
    if fmt == "colmap":
        pytest.importorskip("pycolmap")
    dest = tmp_path / "out" / "ex"
    dest.parent.mkdir()
    for limit in LIMITS:
        p = subprocess.run([sys.executable, "-m", "lsi_tools.cli", "export", str(dataset), "--format", fmt,
                            str(dest), "-q"], preexec_fn=_pre(limit), capture_output=True, text=True, timeout=120)
        lines = p.stderr.strip().splitlines()
        assert "Traceback" not in p.stderr, p.stderr[-2000:]
        if p.returncode == 0:  # everything fitted: then it must be complete (a later test reads it back)
            assert dest.is_dir()
            break
        assert p.returncode == 1 and len(lines) == 1 and str(dest) in lines[0], p.stderr
        assert os.listdir(dest.parent) == [], os.listdir(dest.parent)  # no DEST, no temporary, no lock
    else:
        return
    assert limit > LIMITS[0]  # the smallest limit always fails: the test did exercise a failure


def test_a_cut_short_colmap_model_is_not_exported(dataset, tmp_path):
    """The limit lets the database through but cuts a text file: pycolmap reports nothing, the read-back does."""
    pytest.importorskip("pycolmap")
    dest = tmp_path / "ex"
    p = subprocess.run([sys.executable, "-m", "lsi_tools.cli", "export", str(dataset), "--format", "colmap",
                        str(dest), "-q"], preexec_fn=_pre(2000), capture_output=True, text=True, timeout=120)
    assert p.returncode == 1 and "cut short" in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not dest.exists()
