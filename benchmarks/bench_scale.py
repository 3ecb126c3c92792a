"""Scale (issue 15): a poses-only rig capture of N images through convert, split, validate, read and PoseDataset.

Data (generated under benchmarks/_work/scale-N/src/, not timed): a five-camera ``rig.yaml``, a 10 Hz TUM trajectory
(N / 5 + 1 poses, a rig shot 50 ms after each but the last) and an image list of N images in four
sequences' worth of folders (one sequence as far as lsi is concerned: a rig capture is one run).

Each step runs in a child process of its own:
- CLI steps (``lsi convert rig --image-mode none``, ``lsi split --mode random``, ``lsi validate --json``;
  a spatial split is no use here: shots 0.1 m apart chain the whole path into one place): wall time and the
  child's peak resident set (``os.wait4``'s rusage, per child);
- library steps (``read_dataset`` of every column, ``read_dataset(columns=["image_id", "world_from_cam_t"])``,
  ``PoseDataset`` over every row): the child imports first, then resets its peak counter
  (``/proc/self/clear_refs``), runs the step once and reports wall time, the RSS the result holds ("held")
  and the peak above the post-import RSS ("peak added"); ``cpu_seconds`` (user + system of the child) is
  less disturbed than wall time on a shared machine.
PoseDataset needs image paths: its dataset is the converted table with ``image_path = images/<image_id>.jpg``
written by ``write_dataset`` (no image files; building the dataset opens none).

Run: .venv/bin/python benchmarks/bench_scale.py [--images 1000000] [--json FILE] [--skip STEP ...]
With PYTHONPATH pointing at another checkout, the same script measures that code (the baseline of RESULTS.md);
steps the older code cannot do (column reads) report null.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from _rigs import ring_rig_yaml
from _timing import ratio, small

HERE = Path(__file__).resolve().parent
SELF = str(Path(__file__).resolve())
N_CAMS = 5
RATE_HZ = 10
T0_US = 1_700_000_000_000_000
CHILD_CWD = Path("/")
STEPS = ("convert", "layout", "split-random", "validate", "read-all", "read-columns", "posedataset")


def make_capture(work: Path, n_images: int) -> None:
    """rig.yaml, trajectory.txt and images.txt of a five-camera rig shooting every 100 ms (idempotent)."""
    if (work / "images.txt").is_file():
        return
    work.mkdir(parents=True, exist_ok=True)
    shots = n_images // N_CAMS
    poses = shots + 1  # every shot lies between two poses
    rng = np.random.default_rng(15)
    yaw = np.cumsum(rng.normal(0, 0.01, poses))
    step = np.stack([np.cos(yaw), np.sin(yaw), rng.normal(0, 0.01, poses)], 1) * 0.1
    c = np.cumsum(step, axis=0)
    q = np.stack([np.cos(yaw / 2), np.zeros(poses), np.zeros(poses), np.sin(yaw / 2)], 1)
    t_us = T0_US + np.arange(poses, dtype=np.int64) * (1_000_000 // RATE_HZ)
    with open(work / "trajectory.tmp", "w") as f:
        f.write("# timestamp tx ty tz qx qy qz qw\n")
        for a in range(0, poses, 200_000):
            b = min(a + 200_000, poses)
            body = np.column_stack([c[a:b], q[a:b, 1:], q[a:b, :1]]).tolist()
            f.writelines(f"{t // 1_000_000}.{t % 1_000_000:06d} " + " ".join(map(repr, r)) + "\n"
                         for t, r in zip(t_us[a:b].tolist(), body, strict=True))
    shot_us = (t_us[:-1] + 50_000).tolist()
    with open(work / "images.tmp", "w") as f:
        for a in range(0, shots, 200_000):
            f.writelines(f"{s // 1_000_000}.{s % 1_000_000:06d} cam{k} part{i * 4 // shots}/cam{k}/{i:08d}.jpg\n"
                         for i, s in enumerate(shot_us[a:a + 200_000], a) for k in range(N_CAMS))
    (work / "rig.yaml").write_text(ring_rig_yaml("scale", N_CAMS))
    os.replace(work / "trajectory.tmp", work / "trajectory.txt")
    os.replace(work / "images.tmp", work / "images.txt")


def run_child(cmd: list[str], cwd: Path | None = None) -> dict[str, Any]:
    """Wall seconds and peak RSS (MiB) of one child, from its own rusage: the pipes are drained by hand so the
    child stays unreaped until ``os.wait4`` (Popen.communicate would reap it and lose the rusage)."""
    t = time.perf_counter()
    # cwd: ``python -m`` puts the working directory first on sys.path, ahead of PYTHONPATH: run the children
    # where no lsi_tools lies, so PYTHONPATH decides which code is measured
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=cwd or CHILD_CWD)
    out_chunks, err_chunks = [], []
    assert p.stdout is not None and p.stderr is not None
    import selectors

    sel = selectors.DefaultSelector()
    sel.register(p.stdout, selectors.EVENT_READ, out_chunks)
    sel.register(p.stderr, selectors.EVENT_READ, err_chunks)
    open_pipes = 2
    while open_pipes:
        for key, _ in sel.select():
            data = os.read(key.fileobj.fileno(), 1 << 16)  # type: ignore[union-attr]
            if data:
                key.data.append(data)
            else:
                sel.unregister(key.fileobj)
                open_pipes -= 1
    _, status, ru = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - t
    res: dict[str, Any] = {"seconds": round(wall, 3), "cpu_seconds": round(ru.ru_utime + ru.ru_stime, 3),
                           "peak_mib": round(ru.ru_maxrss / 1024, 1), "rc": p.returncode}
    out, errs = b"".join(out_chunks).decode(errors="replace"), b"".join(err_chunks).decode(errors="replace")
    if p.returncode != 0:
        res["error"] = (errs or out).strip()[-400:]
    else:
        lines = out.strip().splitlines()
        if lines and lines[-1].startswith("{"):
            res.update(json.loads(lines[-1]))
    return res


def lsi(*args: str) -> list[str]:
    return [sys.executable, "-m", "lsi_tools.cli", *args]


# --------------------------------------------------------------------------- steps run inside a child
def _mib(key: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1]) / 1024
    raise KeyError(key)


def child_step(step: str, root: Path) -> None:
    import inspect

    import pyarrow as pa

    from lsi_tools.core import io

    pa.array([0.0]).to_numpy()  # pyarrow imports pandas on first use (~46 MB): an import, counted before
    if step == "posedataset":
        import torch  # noqa: F401  (imports counted before the reset, as the issue counts them apart)

        from lsi_tools.torch.dataset import PoseDataset
    before = _mib("VmRSS")
    Path("/proc/self/clear_refs").write_text("5")  # peak (VmHWM) := current
    t = time.perf_counter()
    keep: Any
    if step == "read-all":
        keep = io.read_dataset(root)
        extra = {"arrow_mib": round(keep.frames.nbytes / 2**20, 1), "columns": keep.frames.num_columns}
    elif step == "read-columns":
        if "columns" not in inspect.signature(io.read_dataset).parameters:
            print(json.dumps({"unsupported": True}))
            return
        keep = io.read_dataset(root, columns=["image_id", "world_from_cam_t"])
        extra = {"arrow_mib": round(keep.frames.nbytes / 2**20, 1), "columns": keep.frames.num_columns}
    elif step == "posedataset":
        keep = PoseDataset(root, "random", "train", decode_size=None)
        extra = {"items": len(keep)}
    else:
        raise SystemExit(f"unknown step {step}")
    wall = time.perf_counter() - t
    print(json.dumps({"step_seconds": round(wall, 3), "rss_after_imports_mib": round(before, 1),
                      "held_mib": round(_mib("VmRSS") - before, 1),
                      "peak_added_mib": round(_mib("VmHWM") - before, 1), **extra}))


def child_with_paths(src: Path, dest: Path) -> None:
    """The converted table with image paths, as a dataset of its own (for PoseDataset), and a random split."""
    import pyarrow as pa

    from lsi_tools import split as sp
    from lsi_tools.core import io

    ds = io.read_dataset(src)
    f = ds.frames
    paths = pa.compute.binary_join_element_wise("images/", f.column("image_id"), ".jpg", "")
    f = f.set_column(f.schema.get_field_index("image_path"), "image_path", paths)
    io.write_dataset(dest, f, {k: v for k, v in ds.manifest.items() if k not in ("counts", "created", "images")},
                     overwrite=True)
    res = sp.random_split(f, 0.2, 0)
    io.write_split(dest, "random", res.image_ids, res.labels, res.info, overwrite=True, frames=f)


def layout(root: Path) -> dict[str, Any]:
    import pyarrow.parquet as pq

    out: dict[str, Any] = {}
    for name, path in (("frames", root / "frames.parquet"), ("split", root / "splits" / "random.parquet")):
        if not path.is_file():
            continue
        md = pq.ParquetFile(path).metadata
        rows = [md.row_group(i).num_rows for i in range(md.num_row_groups)]
        stats = md.row_group(0).column(0).statistics
        out[name] = {"row_groups": md.num_row_groups, "max_rows_per_group": max(rows),
                     "file_mib": round(path.stat().st_size / 2**20, 1), "stats": stats is not None
                     and stats.has_min_max}
    return out


# --------------------------------------------------------------------------- parent
def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--images", type=int, default=2_000 if small() else 1_000_000)
    ap.add_argument("--json", type=Path)
    # small mode: no posedataset step (importing torch alone is ~10 s; bench_torch's small mode reads a PoseDataset)
    ap.add_argument("--skip", nargs="*", default=["posedataset"] if small() else [], choices=STEPS)
    ap.add_argument("--keep", action="store_true", help="keep the converted datasets")
    ap.add_argument("--child", nargs=2, metavar=("STEP", "ROOT"), help=argparse.SUPPRESS)
    ap.add_argument("--with-paths", nargs=2, metavar=("SRC", "DEST"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child_step(args.child[0], Path(args.child[1]))
        return
    if args.with_paths:
        child_with_paths(Path(args.with_paths[0]), Path(args.with_paths[1]))
        return
    import lsi_tools

    work = HERE / "_work" / f"scale-{args.images}"
    t = time.perf_counter()
    make_capture(work / "src", args.images)
    print(f"data: {args.images:,} images ({time.perf_counter() - t:.1f} s to make) in {work}", flush=True)
    out, posed = work / "out", work / "out-paths"
    res: dict[str, Any] = {"images": args.images, "lsi_tools": str(Path(lsi_tools.__file__).parent),
                           "cores": os.cpu_count(), "load_at_start": os.getloadavg()[0]}

    def step(name: str, cmd: list[str]) -> None:
        if name in args.skip:
            return
        r = run_child(cmd)
        res[name] = r
        print(f"{name:14s} {json.dumps(r)}", flush=True)

    step("convert", lsi("convert", "rig", "--rig", str(work / "src" / "rig.yaml"), "--trajectory",
                        str(work / "src" / "trajectory.txt"), "--images", str(work / "src" / "images.txt"), str(out),
                        "--image-mode", "none", "--overwrite", "-q"))
    step("split-random", lsi("split", str(out), "--name", "random", "--mode", "random", "--overwrite", "-q"))
    if "layout" not in args.skip:
        res["layout"] = layout(out)
        print(f"{'layout':14s} {json.dumps(res['layout'])}", flush=True)
    step("validate", lsi("validate", str(out), "--json", str(work / "report.json"), "--overwrite", "-q"))
    step("read-all", [sys.executable, SELF, "--child", "read-all", str(out)])
    step("read-columns", [sys.executable, SELF, "--child", "read-columns", str(out)])
    if "posedataset" not in args.skip:
        res["with-paths"] = run_child([sys.executable, SELF, "--with-paths", str(out), str(posed)])
        if "error" in res.get("with-paths", {}):
            print(res["with-paths"]["error"])
        step("posedataset", [sys.executable, SELF, "--child", "posedataset", str(posed)])
    res["load_at_end"] = os.getloadavg()[0]
    if "step_seconds" in res.get("read-all", {}) and "step_seconds" in res.get("read-columns", {}):
        ratio("read-all / read-columns", res["read-all"]["step_seconds"] / res["read-columns"]["step_seconds"])
    if args.json:
        args.json.write_text(json.dumps(res, indent=2) + "\n")
    if not args.keep:
        for d in (out, posed):
            shutil.rmtree(d, ignore_errors=True)


if __name__ == "__main__":
    main()
