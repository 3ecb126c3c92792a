"""Validation report of a 65,000-image dataset: the whole `lsi validate --split --html --json` path.

The dataset: 13,000 capture locations 1 m apart on a lawn-mower path over about 120 m x 110 m, five
horizontal cameras 72 deg apart per location (like TUM-LSI's cam0..cam4), poses only; a spatial split
(20 % test, 2 m gap) made by lsi_tools.split. Timed (best of 3; the machine is shared):

1. the whole report: checks + leakage + figures + JSON + HTML, against the 30 s budget of issue 7;
2. the leakage analysis (nearest training image, closest view within 2 m, near-duplicates) against the
   obvious per-test-image numpy loop (distances to every training image), on a subset, per test image;
3. the top-down map as drawn (downsampled to MAX_MAP_POINTS) against drawing every image.

Run: .venv/bin/python benchmarks/bench_report.py
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
from _timing import best_of, ratio, small

from lsi_tools.core import io
from lsi_tools.core.geometry import rotation_error_deg
from lsi_tools.core.schema import build_frames, pose_arrays
from lsi_tools.split import leakage, spatial_split
from lsi_tools.validate import report, validate_dataset

N_LOC, N_CAM = (600 if small() else 13_000), 5


def make_frames():
    row = np.arange(N_LOC)
    lane, along = row // 120, row % 120
    x = np.where(lane % 2 == 0, along, 119 - along).astype(float)
    y = lane * 1.0
    heading = np.where(lane % 2 == 0, 0.0, math.pi)
    loc = np.repeat(row, N_CAM)
    cam = np.tile(np.arange(N_CAM), N_LOC)
    # Camera k looks horizontally at heading + 72 k deg: world_from_cam = Rz(yaw) @ R(cam axes -> level).
    yaw = heading[loc] + np.radians(72.0) * cam
    level = np.array([0.5, -0.5, 0.5, -0.5])  # cam z -> world x, cam y -> world -z (upright camera)
    rz = np.stack([np.cos(yaw / 2), np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2)], 1)
    from lsi_tools.core.geometry import quat_canonical, quat_multiply

    q = quat_canonical(quat_multiply(rz, np.tile(level, (len(yaw), 1))))
    t = np.stack([x[loc], y[loc], np.full(len(loc), 1.85)], 1) + 0.1 * np.stack(
        [np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], 1)
    n = len(loc)
    return build_frames({
        "image_id": [f"s/{i:05d}-cam{k}" for i, k in zip(loc, cam, strict=True)],
        "dataset": ["bench"] * n, "scene": ["bench"] * n, "sequence": ["s"] * n,
        "location_id": [f"s/{i:05d}" for i in loc], "camera_id": [f"cam{k}" for k in cam],
        "world_from_cam_q": q, "world_from_cam_t": t, "is_ceiling": np.zeros(n, bool)})


def loop_nearest(train_q, train_t, test_q, test_t, reach):
    """Per test image: distances to every training image, nearest, smallest angle within reach."""
    out = []
    for j in range(len(test_t)):
        d = np.linalg.norm(train_t - test_t[j], axis=1)
        i = int(np.argmin(d))
        near = np.flatnonzero(d <= reach)
        ang = rotation_error_deg(np.repeat(test_q[j:j + 1], len(near), 0), train_q[near])
        out.append((i, d[i], ang.min() if len(near) else np.inf))
    return out


def full_report(root: Path, tmp: Path):
    rep = validate_dataset(root, split="spatial")
    doc = report.build_document(rep)
    report.write_report(doc, tmp / "r.json", tmp / "r.html", overwrite=True)
    return rep


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        frames = make_frames()
        root = io.write_dataset(tmp / "ds", frames, {"name": "bench", "source": {"format": "bench"},
                                                      "licence": "CC0", "world_frame": {"name": "w"},
                                                      "georef": None}).root
        res = spatial_split(frames, 0.2, 2.0, seed=0)
        io.write_split(root, "spatial", res.image_ids, res.labels, res.info, frames=frames)
        t_full, rep = best_of(1 if small() else 3, lambda: full_report(root, tmp))
        size = (tmp / "r.html").stat().st_size / 1e6

        q, t = pose_arrays(frames)
        lab = dict(zip(res.image_ids.tolist(), res.labels.tolist(), strict=True))
        labels = np.array([lab.get(i, "") for i in frames.column("image_id").to_pylist()])
        tr, te = np.flatnonzero(labels == "train"), np.flatnonzero(labels == "test")
        t_vec, near = best_of(3, lambda: leakage.nearest_train(q[tr], t[tr], q[te], t[te]))
        sub = te[:: max(1, len(te) // 500)]
        t_loop, ref = best_of(1, lambda: loop_nearest(q[tr], t[tr], q[sub], t[sub], leakage.REACH_M))
        pick = np.arange(len(te))[:: max(1, len(te) // 500)]
        # Compare distances, not indices: on a regular grid several training images tie for nearest.
        same = all(abs(near.dist_m[p] - r[1]) < 1e-12 and (near.view_deg[p] == r[2] or
                                                           abs(near.view_deg[p] - r[2]) < 1e-9)
                   for p, r in zip(pick, ref, strict=True))

        plot = next(p for p in rep.plots if p["kind"] == "map")
        t_map, _ = best_of(3, lambda: report.draw(plot, {}))
        cap = report.MAX_MAP_POINTS
        report.MAX_MAP_POINTS = len(labels)
        t_all, _ = best_of(1, lambda: report.draw(plot, {}))
        report.MAX_MAP_POINTS = cap

    per_vec, per_loop = t_vec / len(te), t_loop / len(sub)
    print(f"dataset: {frames.num_rows:,} images, {len(tr):,} train / {len(te):,} test")
    print(f"whole report (checks, leakage, 4 figures, JSON + HTML {size:.2f} MB): {t_full:.2f} s "
          f"= {t_full / 30.0:.2f} of the 30 s budget")
    print(f"leakage nearest/views/duplicates: vectorised {per_vec * 1e6:.1f} us/test image, per-image loop "
          f"{per_loop * 1e6:.1f} us/test image: speed-up {per_loop / per_vec:.0f}x (same answers: {same})")
    print(f"top-down map: downsampled to {cap:,} points {t_map:.2f} s, every image {t_all:.2f} s: "
          f"{t_all / t_map:.1f}x")
    ratio("per-image loop / vectorised leakage", per_loop / per_vec)


if __name__ == "__main__":
    main()
