"""The template converter (``lsi convert csv``) vs a plain ``csv.reader`` parse of the same file.

A 100,000-row pose CSV (``image, qw, qx, qy, qz, cx, cy, cz``; images in 100 folders that are absent, so
poses only). In the same run:

  baseline: ``csv.reader`` over the file, each row's seven numbers turned into floats (nothing else);
  lsi:      the whole ``lsi convert csv`` path (header by name, parse, quaternion checks, path policy with
            folder listing, validation, atomic Parquet write) through ``run_conversion``.

Best of 3 each. Target (issue 16): lsi within 2x of the baseline.
Run: .venv/bin/python benchmarks/bench_posecsv.py
"""

from __future__ import annotations

import csv
import shutil
import tempfile
from pathlib import Path

import numpy as np
from _timing import best_of, ratio, small

from lsi_tools.ingest import run_conversion
from lsi_tools.ingest.posecsv import PoseCsv

ROWS = 3_000 if small() else 100_000


def write_csv(path: Path) -> None:
    rng = np.random.default_rng(0)
    q = rng.normal(size=(ROWS, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    c = rng.uniform(-50, 50, size=(ROWS, 3))
    lines = ["image,qw,qx,qy,qz,cx,cy,cz"]
    lines += [f"seq{i % 100:03d}/frame{i:06d}.png," + ",".join(repr(float(v)) for v in (*q[i], *c[i]))
              for i in range(ROWS)]
    path.write_text("\n".join(lines) + "\n")


def plain_parse(path: Path) -> int:
    with open(path, newline="") as f:
        rows = csv.reader(f)
        next(rows)
        parsed = [(r[0], *map(float, r[1:])) for r in rows]
    return len(parsed)


def main() -> None:
    work = Path(tempfile.mkdtemp(prefix="bench-posecsv-"))
    try:
        src = work / "poses.csv"
        write_csv(src)
        t_base, n = best_of(3, lambda: plain_parse(src))

        def lsi() -> int:
            out = work / "out"
            ds = run_conversion(PoseCsv(src, "world_from_cam"), out, images="none", overwrite=True, command="bench")
            return ds.frames.num_rows

        t_lsi, m = best_of(3, lsi)
        assert n == m == ROWS
        print(f"rows: {ROWS:,}; file {src.stat().st_size / 1e6:.1f} MB")
        print(f"csv.reader parse only : {t_base:.3f} s")
        print(f"lsi convert csv       : {t_lsi:.3f} s")
        print("target lsi / parse <= 2x")
        ratio("lsi / parse", t_lsi / t_base)
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
