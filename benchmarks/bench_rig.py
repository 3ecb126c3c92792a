"""`lsi convert rig` end to end from files, next to kapture's trajectory interpolation, per image.

Data (generated under benchmarks/_work/rig, not timed): a 200 Hz trajectory of one hour (720,000 TUM poses,
world_from_rig), a five-camera rig file and an image list of 1,000,000 images (200,000 rig shots).

Measured:
1. lsi: ``lsi convert rig ... --image-mode none`` in a child process: wall time (best of 2) and the child's
   peak resident memory (getrusage of children). Covers parsing all three files, interpolation,
   composing with rig_from_cam, location grouping, building the table, validation and the atomic write.
2. kapture (peer), on a subset: the same trajectory's first 6 minutes (72,000 poses) written in kapture's
   trajectories.txt format, read with ``kapture.io.csv.trajectories_from_file``, then
   ``Trajectories.intermediate_pose`` once per image for the 100,000 images of that window (rig poses only:
   no rig composition, no table, no write, so the peer does less work per image than lsi).
   kapture interpolates the stored translation linearly; it is given world_from_rig so that translation is
   the rig centre, as lsi interpolates; the two then agree, which is checked on the subset.

Reported: seconds per image for each, and the ratio kapture / lsi.
Run: .venv/bin/python benchmarks/bench_rig.py
"""

from __future__ import annotations

import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from _rigs import ring_rig_yaml
from _timing import ratio, small

ROOT = Path(__file__).resolve().parent
SMALL = small()
WORK = ROOT / "_work" / ("rig-small" if SMALL else "rig")
OUT = ROOT / "_work" / ("rig-small-out" if SMALL else "rig-out")  # apart from its inputs (the overlap rule)
RATE_HZ, HOURS, N_CAMS, N_SHOTS = (200, 0.01, 5, 2_000) if SMALL else (200, 1.0, 5, 200_000)
T0_US = 1_700_000_000_000_000
SUBSET_S = 10.0 if SMALL else 360.0


def make_data() -> dict[str, object]:
    rng = np.random.default_rng(6)
    n = int(RATE_HZ * 3600 * HOURS)
    t_us = T0_US + np.arange(n, dtype=np.int64) * (1_000_000 // RATE_HZ)
    yaw = np.cumsum(rng.normal(0, 0.002, n))
    q = np.stack([np.cos(yaw / 2), np.zeros(n), np.zeros(n), np.sin(yaw / 2)], 1)
    c = np.cumsum(np.stack([np.cos(yaw), np.sin(yaw), rng.normal(0, 0.01, n)], 1) * 0.005, axis=0)
    shot_us = np.sort(rng.integers(t_us[0] + 10_000, t_us[-1] - 10_000, N_SHOTS))
    WORK.mkdir(parents=True, exist_ok=True)
    traj = WORK / "trajectory.txt"
    if not traj.exists():
        secs = [f"{t // 1_000_000}.{t % 1_000_000:06d}" for t in t_us.tolist()]
        body = np.column_stack([c, q[:, 1:], q[:, :1]])
        rows = [f"{s} " + " ".join(repr(v) for v in r) for s, r in zip(secs, body.tolist(), strict=True)]
        traj.write_text("# timestamp tx ty tz qx qy qz qw\n" + "\n".join(rows) + "\n")
        lines = [f"{s // 1_000_000}.{s % 1_000_000:06d} cam{k} cam{k}/{i:07d}.jpg"
                 for i, s in enumerate(shot_us.tolist()) for k in range(N_CAMS)]
        (WORK / "images.txt").write_text("\n".join(lines) + "\n")
        (WORK / "rig.yaml").write_text(ring_rig_yaml("bench", N_CAMS))
    return {"t_us": t_us, "q": q, "c": c, "shot_us": shot_us}


def run_lsi() -> tuple[float, float]:
    out = OUT
    cmd = [sys.executable, "-m", "lsi_tools.cli", "convert", "rig", "--rig", str(WORK / "rig.yaml"),
           "--trajectory", str(WORK / "trajectory.txt"), "--images", str(WORK / "images.txt"), str(out),
           "--image-mode", "none", "--overwrite", "-q"]
    best = float("inf")
    for _ in range(2):
        t = time.perf_counter()
        subprocess.run(cmd, check=True)
        best = min(best, time.perf_counter() - t)
    peak_mib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    shutil.rmtree(out)
    return best, peak_mib


def run_kapture(d: dict[str, object]) -> tuple[float, int, float]:
    import kapture
    from kapture.io.csv import trajectories_from_file

    from lsi_tools.core.geometry import rotation_error_deg
    from lsi_tools.core.interpolate import interpolate_trajectory

    t_us, q, c, shot_us = d["t_us"], d["q"], d["c"], d["shot_us"]
    m = int(SUBSET_S * RATE_HZ)
    path = WORK / "kapture_trajectories.txt"
    rows = [f"{t}, rig, " + ", ".join(repr(v) for v in np.concatenate([qq, cc]).tolist())
            for t, qq, cc in zip(t_us[:m].tolist(), q[:m], c[:m], strict=True)]
    path.write_text("# kapture format: 1.1\n# timestamp, device_id, qw, qx, qy, qz, tx, ty, tz\n"
                    + "\n".join(rows) + "\n")
    queries = np.repeat(shot_us[shot_us < t_us[m - 1]], N_CAMS)
    t = time.perf_counter()
    traj = trajectories_from_file(str(path))
    poses = [traj.intermediate_pose(int(s), "rig", 10_000) for s in queries.tolist()]
    dt = time.perf_counter() - t
    assert all(isinstance(p, kapture.PoseTransform) for p in poses)
    kq = np.array([p.r_raw for p in poses])
    kt = np.array([p.t_raw for p in poses])
    ours = interpolate_trajectory((t_us[:m] - t_us[0]) / 1e6, q[:m], c[:m], (queries - t_us[0]) / 1e6)
    dpos = float(np.abs(kt - ours.centre).max())
    drot = float(rotation_error_deg(kq, ours.q).max())
    print(f"  kapture vs lsi on the subset: max |centre difference| {dpos:.1e} m, rotation {drot:.1e} deg")
    return dt, len(queries), dpos


def main() -> None:
    t = time.perf_counter()
    d = make_data()
    print(f"data: {len(d['t_us']):,} poses, {N_SHOTS * N_CAMS:,} images ({time.perf_counter() - t:.1f} s to make)")
    lsi_s, peak = run_lsi()
    n_img = N_SHOTS * N_CAMS
    print(f"lsi convert rig: {n_img:,} images in {lsi_s:.2f} s ({lsi_s / n_img * 1e6:.2f} us/image), "
          f"peak RSS {peak:.0f} MiB")
    k_s, k_n, _ = run_kapture(d)
    print(f"kapture read + intermediate_pose: {k_n:,} images in {k_s:.2f} s ({k_s / k_n * 1e6:.2f} us/image)")
    ratio("kapture per image / lsi per image", (k_s / k_n) / (lsi_s / n_img))
    print(f"machine: {os.cpu_count()} cores reported")


if __name__ == "__main__":
    main()
