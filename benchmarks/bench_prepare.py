"""Image preparation engines (issue 15): `lsi prepare` images/s with the local engine vs Ray Data, same run.
Small mode (``LSI_BENCH_SMALL=1`` or ``--small``): 12 images, the local engine only (Ray starts in ~20 s).

A dataset of N photo-like 1024x768 JPEGs (one OPENCV camera, k1 = -0.2) is cached at --size (default 256,
so libjpeg decodes at 1/2): (a) plain, (b) with --undistort. Each engine writes into a fresh cache folder and
the two folders are compared byte for byte. Ray runs on a local Ray of --cpus CPUs started once (its start is
timed apart); the first Ray pass also pays for starting and importing its workers ("cold"), the second is
"warm". The local engine uses --cpus threads. Local and warm Ray passes alternate, twice each; the best counts.

Run: .venv/bin/python benchmarks/bench_prepare.py [--images N] [--size S] [--cpus C]
Work files go to benchmarks/_work/prepare/ (git-ignored).
"""

from __future__ import annotations

import argparse
import os
import shutil
import time
from pathlib import Path

import cv2
import numpy as np
from _timing import ratio, small

WORK = Path(__file__).resolve().parent / "_work" / "prepare"
W, H = 1024, 768
CAMERA = ("OPENCV", [800.0, 800.0, 512.0, 384.0, -0.2, 0.05, 0.0005, -0.0005])


def photo_like(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    acc = np.zeros((H, W, 3), np.float32)
    for cell, amp in ((128, 90.0), (16, 30.0), (4, 6.0)):
        small = rng.normal(0, 1, (H // cell + 1, W // cell + 1, 3)).astype(np.float32)
        acc += amp * cv2.resize(small, (W, H), interpolation=cv2.INTER_CUBIC)
    return np.clip(acc + 128, 0, 255).astype(np.uint8)


def dataset(n: int) -> Path:
    from lsi_tools.core.io import ImageTransfer, write_dataset
    from lsi_tools.core.schema import build_frames

    root = WORK / f"ds-{n}"
    if (root / "frames.parquet").is_file():
        return root
    src = WORK / "src"
    src.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(n):
        p = src / f"{i:06d}.jpg"
        if not p.is_file():
            cv2.imwrite(str(p), photo_like(i), [cv2.IMWRITE_JPEG_QUALITY, 92])
        paths.append(p)
    t = np.zeros((n, 3))
    t[:, 0] = np.arange(n)
    cols = {"image_id": [f"s/{i:06d}" for i in range(n)], "image_path": [f"images/{i:06d}.jpg" for i in range(n)],
            "dataset": ["bench"] * n, "scene": ["a"] * n, "sequence": ["s"] * n,
            "location_id": [f"s/{i:06d}" for i in range(n)], "camera_id": ["cam0"] * n,
            "world_from_cam_q": np.tile([1.0, 0, 0, 0], (n, 1)), "world_from_cam_t": t,
            "width": [W] * n, "height": [H] * n, "is_ceiling": np.zeros(n, bool),
            "camera_model": [CAMERA[0]] * n, "params": [CAMERA[1]] * n}
    manifest = {"name": "bench", "source": {"format": "bench"}, "licence": "CC0", "world_frame": {"name": "w"},
                "georef": None}
    write_dataset(root, build_frames(cols), manifest,
                  images=ImageTransfer(paths, cols["image_path"], "link"))
    return root


def tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def timed(root: Path, size: int, cpus: int, undistort: bool, engine: str) -> tuple[float, dict[str, bytes]]:
    from lsi_tools.torch.prepare import cache_dir, prepare

    out = cache_dir(root, size, undistort)
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    res = prepare(root, size, cpus, undistort=undistort, engine=engine)
    dt = time.perf_counter() - t0
    assert res.written == res.total
    return dt, tree(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--images", type=int, default=12 if small() else 300)
    ap.add_argument("--size", type=int, default=64 if small() else 256)
    ap.add_argument("--cpus", type=int, default=2)
    a = ap.parse_args()
    root = dataset(a.images)
    from lsi_tools.torch.prepare_ray import ray_session

    n = a.images
    print(f"{n} JPEGs {W}x{H} -> shorter side {a.size}; {a.cpus} CPUs; load {os.getloadavg()[0]:.1f}")
    local_plain, files_local = timed(root, a.size, a.cpus, False, "local")
    if small():  # Ray's start alone takes ~20 s on two cores (its engine has tests/test_torch_prepare_ray.py)
        local_und, files_und = timed(root, a.size, a.cpus, True, "local")
        print(f"local engine: plain {local_plain:.2f} s, undistort {local_und:.2f} s ({len(files_und)} files)")
        ratio("undistort / plain (local engine)", local_und / local_plain)
        return
    t0 = time.perf_counter()
    with ray_session(None, a.cpus):
        start = time.perf_counter() - t0
        cold, files_cold = timed(root, a.size, a.cpus, False, "ray")
        times: dict[tuple[bool, str], list[float]] = {}
        files: dict[tuple[bool, str], dict[str, bytes]] = {}
        for _ in range(2):  # alternate the engines: the machine is shared, the best pass of each counts
            for key in ((False, "local"), (False, "ray"), (True, "local"), (True, "ray")):
                dt, files[key] = timed(root, a.size, a.cpus, key[0], key[1])
                times.setdefault(key, []).append(dt)
    local_plain = min(local_plain, *times[False, "local"])
    warm, local_und, ray_und = min(times[False, "ray"]), min(times[True, "local"]), min(times[True, "ray"])
    same = (files_local == files_cold == files[False, "ray"] == files[False, "local"]
            and files[True, "local"] == files[True, "ray"])
    rows = [("plain", "local", local_plain), ("plain", "ray, cold (first pass)", cold), ("plain", "ray, warm", warm),
            ("undistort", "local", local_und), ("undistort", "ray, warm", ray_und)]
    print("| work | engine | seconds | images/s | vs local |")
    print("|---|---|---|---|---|")
    for work, engine, dt in rows:
        base = local_plain if work == "plain" else local_und
        print(f"| {work} | {engine} | {dt:.2f} | {n / dt:.1f} | {base / dt:.2f}x |")
    print(f"Ray start (ray.init, local, {a.cpus} CPUs): {start:.1f} s; byte-identical outputs: {same}; "
          f"load after {os.getloadavg()[0]:.1f}")
    ratio("local / ray warm (plain)", local_plain / warm)


if __name__ == "__main__":
    main()
