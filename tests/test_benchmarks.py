"""Every benchmark runs: each script in benchmarks/ (``bench_*.py`` and ``callgrind_*.py``, found by glob, so a
new one is covered without editing this file) is run in its small mode (``LSI_BENCH_SMALL=1``) in a fresh
process and must exit 0 and print its ratio line (``ratio <what>: <value>x``, from ``_timing.ratio``). A
benchmark without a small mode runs full size and fails on the time limit or the missing line.

The numbers of a small run say nothing about speed (fixed costs dominate); RESULTS.md keeps the real ones.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import NAVVIS

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
SCRIPTS = sorted([*BENCH.glob("bench_*.py"), *BENCH.glob("callgrind_*.py")])
RATIO = re.compile(r"^ratio \S.*: -?\d+(\.\d+)?x$", re.M)
LIMIT_S = 150  # per script, on two shared cores; the small modes take 1-30 s
MISSING = re.compile(r"ModuleNotFoundError: No module named '([^'.]+)")


def test_the_benchmarks_are_found():
    assert len(SCRIPTS) >= 15, SCRIPTS


@pytest.mark.parametrize("script", SCRIPTS, ids=[s.stem for s in SCRIPTS])
def test_benchmark_small_mode_runs_and_prints_its_ratio(script, tmp_path):
    text = script.read_text()
    assert "small" in text, f"{script.name} has no small mode (LSI_BENCH_SMALL / _timing.small())"
    if script.stem == "bench_navvis" and not (NAVVIS / "geo-reference.xml").is_file():
        pytest.skip(f"bench_navvis builds its release from the real scan, not found at {NAVVIS}")
    env = {**os.environ, "LSI_BENCH_SMALL": "1", "LSI_NAVVIS_DATA": str(NAVVIS),
           "PYTHONPATH": os.pathsep.join([str(BENCH.parent), os.environ.get("PYTHONPATH", "")])}
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=LIMIT_S, env=env,
                       cwd=tmp_path)
    missing = MISSING.search(p.stderr)
    if p.returncode != 0 and missing and missing.group(1) not in ("lsi_tools", "_timing", "_rigs"):
        pytest.skip(f"{script.name} needs {missing.group(1)!r}, not installed")
    assert p.returncode == 0, p.stderr[-3000:]
    assert RATIO.search(p.stdout), f"no ratio line in:\n{p.stdout[-2000:]}"
