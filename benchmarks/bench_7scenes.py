"""7-Scenes conversion: ``lsi convert 7scenes`` vs kapture's 7-Scenes importer vs just reading the bytes.

Generates (once, under benchmarks/_work/) a full-size 7-Scenes pose tree: the seven scenes with the real
sequence numbers, frame counts and split files (43,000 frames), each ``pose.txt`` in the release's format
(CRLF, tabs, 7 decimals, 3-digit exponents). Colour and depth files exist but are empty: kapture's importer
needs their names, neither tool reads their pixels here.

Timed, on the same tree in the same run:
- read: every pose.txt's bytes, paths known in advance, two ways: ``open(p, 'rb').read()`` (the ordinary
  way) and ``os.open``/``os.read``/``os.close`` (the floor: the cheapest calls Python has, which lsi uses);
- lsi: ``run_conversion(SevenScenes(SRC), OUT, images='none')``: listing, parsing, orthonormalising,
  validating and writing frames.parquet + dataset.json;
- kapture: ``import_7scenes`` (kapture 1.1.12) per scene with images skipped and its depth-map conversion
  loop disabled (its ``tqdm`` is replaced by an empty iterator; that loop decodes and re-registers every
  depth PNG, work lsi does not do), so what remains is its walk, pose reading and kapture writing.
lsi and the reads run in 5 interleaved rounds (best of each); kapture runs once (it is slow, so its noise
is relatively small).
The centres kapture writes are checked against lsi's for one scene.
Run: .venv/bin/python benchmarks/bench_7scenes.py
"""

from __future__ import annotations

import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np
from _timing import best_of, ratio, small

WORK = Path(__file__).resolve().parent / "_work"
SMALL = small()
ROUNDS = 1 if SMALL else 5
TREE = WORK / ("7scenes_small" if SMALL else "7scenes_full")
# scene: (train sequences, test sequences, frames per sequence) as released.
LAYOUT = {
    "chess": ((1, 2, 4, 6), (3, 5), 1000), "fire": ((1, 2), (3, 4), 1000), "heads": ((2,), (1,), 1000),
    "office": ((1, 3, 4, 5, 8, 10), (2, 6, 7, 9), 1000), "pumpkin": ((2, 3, 6, 8), (1, 7), 1000),
    "redkitchen": ((1, 2, 5, 7, 8, 11, 13), (3, 4, 6, 12, 14), 1000), "stairs": ((2, 3, 5, 6), (1, 4), 500),
}
if SMALL:  # every scene and sequence, 10 frames each
    LAYOUT = {k: (train, test, 10) for k, (train, test, _) in LAYOUT.items()}


def c_exp(v: float) -> str:
    mant, exp = f"{v:.7e}".split("e")
    return f"{mant}e{int(exp):+04d}"


def generate() -> int:
    marker = TREE / ".complete"
    if marker.is_file():
        return int(marker.read_text())
    from scipy.spatial.transform import Rotation

    shutil.rmtree(TREE, ignore_errors=True)
    rng = np.random.default_rng(0)
    total = 0
    for scene, (train, test, n) in LAYOUT.items():
        sdir = TREE / scene
        sdir.mkdir(parents=True)
        for name, seqs in (("TrainSplit.txt", train), ("TestSplit.txt", test)):
            (sdir / name).write_bytes("".join(f"sequence{k}\r\n" for k in seqs).encode())
        for seq in (*train, *test):
            d = sdir / f"seq-{seq:02d}"
            d.mkdir()
            rot = Rotation.random(n, random_state=rng).as_matrix()
            rot += rng.normal(scale=5e-5, size=rot.shape)  # the release's blocks are not orthonormal
            cen = np.cumsum(rng.normal(scale=0.01, size=(n, 3)), axis=0)
            for k in range(n):
                m = np.eye(4)
                m[:3, :3], m[:3, 3] = rot[k], cen[k]
                text = "".join("\t".join(c_exp(v) for v in row) + "\t\r\n" for row in m)
                (d / f"frame-{k:06d}.pose.txt").write_bytes(text.encode())
                (d / f"frame-{k:06d}.color.png").write_bytes(b"")
                (d / f"frame-{k:06d}.depth.png").write_bytes(b"")
            total += n
    marker.write_text(str(total))
    return total


def pose_paths() -> list[str]:
    out = []
    for scene in LAYOUT:
        for seq in sorted(os.listdir(TREE / scene)):
            if seq.startswith("seq-"):
                d = TREE / scene / seq
                out += [str(d / f) for f in sorted(os.listdir(d)) if f.endswith(".pose.txt")]
    return out


def read_bytes_open(paths: list[str]) -> int:
    """The ordinary way: ``open(p, 'rb').read()`` per file."""
    size = 0
    for p in paths:
        with open(p, "rb") as f:
            size += len(f.read())
    return size


def read_bytes(paths: list[str]) -> int:
    """The floor: open, read and close each file with the cheapest calls Python has (no file objects)."""
    size = 0
    for p in paths:
        fd = os.open(p, os.O_RDONLY)
        try:
            size += len(os.read(fd, 1 << 16))
        finally:
            os.close(fd)
    return size


def run_lsi():
    from lsi_tools.ingest import run_conversion
    from lsi_tools.ingest.sevenscenes import SevenScenes

    return run_conversion(SevenScenes(TREE), WORK / "lsi_out", images="none", overwrite=True, command="bench")


def run_kapture() -> None:
    import logging

    tools_mod = __import__("tools.kapture_import_7scenes", fromlist=["import_7scenes"])
    tools_mod.tqdm = lambda it, disable=None: iter(())  # skip the depth-map conversion loop only
    tools_mod.logger.setLevel(logging.CRITICAL)
    from kapture.io.records import TransferAction

    for scene in LAYOUT:
        tools_mod.import_7scenes(str(TREE / scene), str(WORK / "kapture_out" / scene),
                                 force_overwrite_existing=True, images_import_method=TransferAction.skip)


def check_against_kapture(ds, scene: str = "heads") -> float:
    """Max |centre difference| between lsi and kapture (kapture stores cam_from_world: centre = -R^T t)."""
    from lsi_tools.core.geometry import quat_normalize, quat_rotate
    from lsi_tools.core.schema import column_array, pose_arrays

    rows = []
    for line in (WORK / "kapture_out" / scene / "sensors" / "trajectories.txt").read_text().splitlines():
        if line and not line.startswith("#"):
            rows.append([float(v) for v in line.split(",")[2:]])
    k = np.array(rows)
    q_cw = quat_normalize(k[:, :4])
    centre_k = -quat_rotate(q_cw * [1.0, -1.0, -1.0, -1.0], k[:, 4:])
    _, t = pose_arrays(ds.frames)
    t = t[column_array(ds.frames, "scene") == scene]
    return float(np.abs(centre_k - t).max())


def main() -> None:
    t0 = time.perf_counter()
    n = generate()
    print(f"tree: {n:,} frames under {TREE} (generated or reused in {time.perf_counter() - t0:.1f} s)")
    paths = pose_paths()
    # The benchmark's own scratch output, cleared once: one left by another lsi version (no inventory, or another
    # one) would be refused by --overwrite, as a user's folder is.
    shutil.rmtree(WORK / "lsi_out", ignore_errors=True)
    # Interleaved rounds, so that the three see the same load on a shared machine; best of each.
    t_open = t_read = t_lsi = float("inf")
    for _ in range(ROUNDS):
        t, _ = best_of(1, lambda: read_bytes_open(paths))
        t_open = min(t_open, t)
        t, size = best_of(1, lambda: read_bytes(paths))
        t_read = min(t_read, t)
        t, ds = best_of(1, run_lsi)
        t_lsi = min(t_lsi, t)
    t0 = time.perf_counter()
    run_kapture()
    t_kap = time.perf_counter() - t0
    diff = check_against_kapture(ds)
    print(f"read bytes: {len(paths):,} files, {size / 1e6:.1f} MB: open().read() {t_open:.3f} s, "
          f"os.read {t_read:.3f} s")
    print(f"lsi convert 7scenes: {ds.frames.num_rows:,} frames in {t_lsi:.3f} s")
    print(f"kapture import_7scenes (no depth conversion): {t_kap:.3f} s")
    print(f"lsi vs kapture: {t_kap / t_lsi:.1f}x faster; lsi / open().read(): {t_lsi / t_open:.2f}x; "
          f"lsi / os.read floor: {t_lsi / t_read:.2f}x")
    ratio("kapture / lsi", t_kap / t_lsi)
    print(f"max |centre difference| lsi vs kapture (heads): {diff:.1e} m")


if __name__ == "__main__":
    sys.exit(main())
