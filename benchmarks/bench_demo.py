"""The whole default ``lsi demo`` against its 180 s budget (issue 11), with the time of every stage.

Runs ``lsi demo DIR --overwrite`` in a fresh subprocess (so imports are counted as a user pays them), with the
stage commands timed by wrapping the demo's own ``_step``; then reads the verdict from the reports the demo
wrote: every method's median on the spatial split and on its control, the regressor / mean-pose ratios, the
SIFT localised share, and the leakage verdicts.
Run: .venv/bin/python benchmarks/bench_demo.py [DIR]
Small mode (``LSI_BENCH_SMALL=1`` or ``--small``): the demo at its fewest locations (8), 64x48 images and
--no-train (synth, conversions, splits, validations with reports); the ratio line is wall over the 180 s budget.
"""

from __future__ import annotations

import json
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _timing import ratio, small

CHILD = r"""
import json, sys, time
import lsi_tools.cli.demo as demo
from lsi_tools.cli import main
times = []
inner = demo._step
def timed(argv, quiet=False):
    t = time.perf_counter(); rc = inner(argv, quiet); times.append((" ".join(argv[:2]), time.perf_counter() - t))
    return rc
demo._step = timed
t0 = time.perf_counter()
rc = main(["demo", sys.argv[1], "--overwrite", "-q", *sys.argv[3:]])
json.dump({"rc": rc, "total": time.perf_counter() - t0, "stages": times}, open(sys.argv[2], "w"))
"""


def main() -> None:
    tiny = small()
    if len(sys.argv) > 1:
        d = Path(sys.argv[1])
    else:  # the small mode (run by the tests) in a folder of its own each time, so no earlier run is in its way
        d = Path(tempfile.mkdtemp(prefix="bench-demo-small-")) / "demo" if tiny else Path("/tmp/bench-demo")
    res = Path(str(d) + ".timing.json")
    # train and evaluate (torch features, the SIFT baseline) take minutes at any size; their tests run them
    extra = ["--locations", "8", "--image-size", "64x48", "--no-train"] if tiny else []
    t = time.perf_counter()
    subprocess.run([sys.executable, "-c", CHILD, str(d), str(res), *extra], check=True)
    wall = time.perf_counter() - t
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = ru.ru_utime + ru.ru_stime
    r = json.loads(res.read_text())
    # On a loaded machine wall time says little; CPU seconds (all threads, user + system) bound the wall time
    # of the same run on an idle machine with as many cores as threads it keeps busy.
    print(f"demo exit {r['rc']}: {wall:.1f} s wall in a fresh process ({r['total']:.1f} s after imports), "
          f"{cpu:.1f} CPU s (user + system, all threads), peak RSS {ru.ru_maxrss / 1024:.0f} MiB; "
          f"wall {wall / 180:.2f} of the 180 s budget")
    for name, sec in r["stages"]:
        print(f"  {name:<28} {sec:7.1f} s")
    for rep in sorted(d.glob("report-*.json")):
        doc = json.loads(rep.read_text())
        lk = next((s for s in doc["sections"] if s["id"] == "leakage"), None)
        level = lk["data"]["verdict"]["level"] if lk else "?"
        sec = next((s for s in doc["sections"] if s["id"] == "regressor"), None)
        print(f"{rep.name}: leakage {level}")
        if sec is None:
            continue
        m = sec["data"]["methods"]
        for name, s in m.items():
            share = f", placed {s['placed_share']:.2f}" if s.get("placed_share") is not None else ""
            pos = "-" if s["median_position_m"] is None else f"{s['median_position_m']:.3f} m"
            rot = "-" if s["median_rotation_deg"] is None else f"{s['median_rotation_deg']:.1f} deg"
            print(f"    {name:<20} {pos} / {rot}{share}")
        print("  ", sec["data"]["interpretation"]["line"])
    if tiny and len(sys.argv) <= 1:
        shutil.rmtree(d.parent, ignore_errors=True)
    if r["rc"] != 0:
        raise SystemExit(f"demo exit {r['rc']}")
    ratio("wall / 180 s budget", wall / 180)


if __name__ == "__main__":
    main()
