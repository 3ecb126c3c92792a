"""The structure-based (SIFT) baseline on a demo folder: stage times (wall and CPU) and accuracy per split, and
the two SIFT extractors on the same images in the same run (pycolmap's CPU SIFT is the baseline).

Needs a demo folder (``lsi demo DIR --no-train``) with a control split (``lsi split DIR/dataset --name control
--mode random``). The NavVis layout publishes no intrinsics, so the cameras' calibration is read from the
capture's rig.yaml and passed as ``intrinsics``.
Run: .venv/bin/python benchmarks/bench_sift.py DIR [SPLIT ...]   (default splits: control spatial-2m)
Small mode (``LSI_BENCH_SMALL=1`` or ``--small``, no DIR): makes its own demo folder at the demo's fewest
locations (8) and 96x72 images, with the control split, and runs the baseline on the control split only.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml
from _timing import ratio, small

from lsi_tools.core.geometry import position_error, rotation_error_deg
from lsi_tools.core.io import read_dataset
from lsi_tools.core.schema import column_array, pose_arrays
from lsi_tools.localize.features import extract
from lsi_tools.localize.structure import structure_baseline


def main() -> None:
    if small() and len(sys.argv) < 2:
        demo, splits = tiny_demo(Path(tempfile.mkdtemp(prefix="bench-sift-"))), ["control"]
    else:
        demo, splits = Path(sys.argv[1]), sys.argv[2:] or ["control", "spatial-2m"]
    cpu_per_image = {}
    root = demo / "dataset"
    rig = yaml.safe_load((demo / "capture" / "rig.yaml").read_text())
    intr = {c["id"]: (c["model"], c["width"], c["height"], c["params"]) for c in rig["cameras"]}
    ds = read_dataset(root)
    q, t = pose_arrays(ds.frames)
    names = [p for p in column_array(ds.frames, "image_path")[:60] if p is not None]
    for ex in ("colmap", "opencv"):
        c0, w0 = time.process_time(), time.perf_counter()
        extract(root, names, None, extractor=ex)
        cpu_per_image[ex] = (time.process_time() - c0) / len(names)
        print(f"extractor {ex}: {(time.process_time() - c0) / len(names) * 1e3:.1f} ms CPU, "
              f"{(time.perf_counter() - w0) / len(names) * 1e3:.1f} ms wall per image ({len(names)} images)")
    with tempfile.TemporaryDirectory() as work:
        for split in splits:
            r = structure_baseline(root, split, work, intrinsics=intr)
            te, ok = r["rows_test"], r["ok"]
            pe, re = np.full(len(te), np.inf), np.full(len(te), np.inf)
            pe[ok] = position_error(r["t"][ok], t[te][ok])
            re[ok] = rotation_error_deg(r["q"][ok], q[te][ok])
            print(f"{split} ({r['extractor']}): wall {r['seconds']}, CPU {r['cpu_seconds']}")
            print(f"  median {np.median(pe):.3f} m / {np.median(re):.2f} deg (failures infinite); localised "
                  f"{ok.sum()}/{len(te)}; within 0.1 m {np.sum(pe < 0.1)}, 0.5 m {np.sum(pe < 0.5)}; "
                  f"> 150 deg {np.sum(np.isfinite(re) & (re > 150))}; {r['counts']}")
    ratio("colmap / opencv extractor CPU per image", cpu_per_image["colmap"] / max(cpu_per_image["opencv"], 1e-9))


def tiny_demo(d: Path) -> Path:
    from lsi_tools.cli import main as lsi

    args = ["demo", str(d), "--locations", "8", "--image-size", "96x72", "--no-train", "-q"]
    if lsi(args) != 0 or lsi(["split", str(d / "dataset"), "--name", "control", "--mode", "random", "-q"]) != 0:
        raise SystemExit("could not make the small demo folder")
    return d


if __name__ == "__main__":
    main()
