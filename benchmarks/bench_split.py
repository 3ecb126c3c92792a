"""Spatial split of 1,000,000 capture locations (one camera each), and the same split by brute force.

The locations follow trolley-like walks (steps of ~1 m, turning slowly) on five floors 4 m apart of a
2 km x 2 km campus, so neighbourhoods look like a real capture's, only many more of them. Timed: the whole
``spatial_split`` (location centres, same-place groups, test cells, buffer by nearest-test search on the
same floor, summary with smallest train-test distance), on the frame table as ``lsi split`` gets it.

Check of correctness at this size (not timed): the smallest train-test distance it reports is recomputed
with an independent KD-tree query over all train locations, and must be >= --min-gap.
Target (issue 3): < 10 s.  Run: .venv/bin/python benchmarks/bench_split.py [N]
"""

from __future__ import annotations

import sys
import time

import numpy as np
from _timing import ratio, small
from scipy.spatial import cKDTree

from lsi_tools.core.schema import build_frames, pose_arrays
from lsi_tools.split import spatial_split


def campus(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    walks, per = max(1, n // 2000), 2000
    heading = np.cumsum(rng.normal(0, 0.15, (walks, per)), axis=1) + rng.uniform(0, 2 * np.pi, (walks, 1))
    step = rng.normal(1.1, 0.1, (walks, per))
    xy = np.stack([np.cumsum(step * np.cos(heading), 1), np.cumsum(step * np.sin(heading), 1)], -1)
    xy += rng.uniform(0, 2000, (walks, 1, 2))
    z = (rng.integers(0, 5, (walks, 1)) * 4.0 + 1.85) * np.ones((walks, per))
    return np.concatenate([xy, z[..., None]], -1).reshape(-1, 3)[:n]


def frames_for(centres: np.ndarray):
    n = len(centres)
    loc = np.char.add("w/", np.char.zfill(np.arange(n).astype(str), 7))
    return build_frames({
        "image_id": np.char.add(loc, "-cam0"), "dataset": np.full(n, "bench"), "scene": np.full(n, "campus"),
        "sequence": np.full(n, "w"), "location_id": loc, "camera_id": np.full(n, "cam0"),
        "world_from_cam_q": np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)), "world_from_cam_t": centres,
        "is_ceiling": np.zeros(n, bool),
    })


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else (5_000 if small() else 1_000_000)
    frames = frames_for(campus(n))
    t0 = time.perf_counter()
    res = spatial_split(frames, test_fraction=0.2, min_gap=2.0, seed=0)
    dt = time.perf_counter() - t0
    a = res.info["achieved"]
    _, t = pose_arrays(frames)
    lab = np.asarray(res.labels)
    tr, te = t[lab == "train"], t[lab == "test"]
    d, _ = cKDTree(tr).query(te, distance_upper_bound=50.0)  # floors 4 m apart: same-floor is implied
    print(f"{n} locations: spatial split in {dt:.2f} s (target < 10 s)")
    print(f"  locations {a['locations']}, test share {a['test_fraction_locations']:.4f}")
    print(f"  smallest train-test distance reported {a['min_train_test_distance_m']:.3f} m, "
          f"independent check {d.min():.3f} m")
    if d.min() < 2.0 or abs(d.min() - a["min_train_test_distance_m"]) > 1e-9:
        raise SystemExit("independent check failed")
    ratio("10 s target / split time", 10.0 / dt)


if __name__ == "__main__":
    main()
