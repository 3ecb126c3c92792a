"""NavVis Indoor conversion at the size of the full release vs merely parsing its XML with the stdlib.

The public release has 234 scans and about 65,000 poses; only the TUM-LSI scan's poses ship with the
repository, so the release is rebuilt at full size from it: every scan named in the real geo-reference.xml gets
a poses file in the real format (same indentation, same 25-digit values), cut from the real scan's text with
locations renumbered, ~278 poses per file (46 locations of 6 cameras). Then, in the same run:

  baseline: ``xml.etree.ElementTree.parse`` of every poses file and geo-reference.xml (nothing else);
  lsi:      the whole ``lsi convert navvis-indoor`` (parse, geo chain, rig recovery, upright, lat/lon via pyproj,
            validation, atomic Parquet write) through ``run_conversion``.

Each side is the best of 3. Target (issue 3): lsi within 2x of the baseline.
Run: .venv/bin/python benchmarks/bench_navvis.py
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

from _timing import best_of, ratio, small

from lsi_tools.ingest import run_conversion
from lsi_tools.ingest.navvis import NavvisIndoor

# the real release beside the checkout (as the tests find it), or where LSI_NAVVIS_DATA says
REAL = Path(os.environ.get("LSI_NAVVIS_DATA")
            or Path(__file__).resolve().parents[2] / "shared" / "data" / "navvis-indoor")
WORK = Path(__file__).resolve().parent / "_work" / ("navvis-small" if small() else "navvis-full")
TUM_LSI = "2015-08-16_15.34.11"
TARGET_POSES = 600 if small() else 65_000


def build_release(dest: Path) -> tuple[int, int]:
    """Write a full-size release under dest from the real scan; returns (files, poses)."""
    text = (REAL / "poses" / f"{TUM_LSI}_poses.xml").read_text()
    blocks = re.findall(r"\t<pose>.*?</pose>\n", text, flags=re.S)
    per_loc = [blocks[i:i + 6] for i in range(0, len(blocks), 6)]
    scans = re.findall(r"<name>([^<]+)</name>", (REAL / "geo-reference.xml").read_text())
    if dest.exists():
        shutil.rmtree(dest)
    (dest / "poses").mkdir(parents=True)
    shutil.copy(REAL / "geo-reference.xml", dest / "geo-reference.xml")
    n_loc_total = max(TARGET_POSES // 6, 2 * len(scans))  # at least two locations per scan file
    total = 0
    for k, scan in enumerate(scans):
        n_loc = n_loc_total // len(scans) + (1 if k < n_loc_total % len(scans) else 0)
        start = (k * 37) % (len(per_loc) - n_loc)
        out = ['<?xml version="1.0" encoding="UTF-8" ?>\n<poses>\n']
        for j, loc in enumerate(per_loc[start:start + n_loc]):
            for b in loc:
                out.append(re.sub(r"<id>\d{5}-", f"<id>{j:05d}-", b))
        out.append("</poses>\n")
        (dest / "poses" / f"{scan}_poses.xml").write_text("".join(out))
        total += 6 * n_loc
    return len(scans), total


def stdlib_parse(src: Path) -> int:
    n = 0
    for p in sorted((src / "poses").glob("*_poses.xml")):
        n += len(ET.parse(p).getroot())
    ET.parse(src / "geo-reference.xml")
    return n


def lsi_convert(src: Path) -> int:
    with tempfile.TemporaryDirectory(dir=WORK.parent) as tmp:
        ds = run_conversion(NavvisIndoor(src=src), Path(tmp) / "out", images="none")
        return ds.frames.num_rows


def main() -> None:
    files, poses = build_release(WORK)
    size = sum(p.stat().st_size for p in (WORK / "poses").iterdir()) / 1e6
    k = 1 if small() else 3
    t_base, n_base = best_of(k, lambda: stdlib_parse(WORK))
    t_lsi, n_lsi = best_of(k, lambda: lsi_convert(WORK))
    if n_base != n_lsi or n_lsi != poses:
        raise SystemExit(f"pose counts differ: stdlib {n_base}, lsi {n_lsi}, generated {poses}")
    print(f"release: {files} scan files, {poses} poses, {size:.1f} MB of XML")
    print(f"stdlib ElementTree parse only: {t_base:.3f} s")
    print(f"lsi convert navvis-indoor (end to end): {t_lsi:.3f} s")
    print("target lsi / parse-only <= 2x")
    ratio("lsi / parse-only", t_lsi / t_base)


if __name__ == "__main__":
    main()
