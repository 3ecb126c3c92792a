"""``lsi convert 4seasons`` vs kapture's ``kapture_import_4seasons`` on the same generated recording.

A recording in the real layout with 10,000 frames, all of them GNSS key frames (20,000 images, absent:
poses only; kapture then records no images, so both sides do the pose work). In the same run:

  kapture: ``import_4seasons_sequence`` (calibration, times, GNSSPoses + the ECEF chain, writes a kapture);
  lsi:     the whole ``lsi convert 4seasons`` path (strict parse, the chain into ENU, lat/lon through pyproj,
           validation, atomic Parquet write) through ``run_conversion``.

Best of 3 each. Run: .venv/bin/python benchmarks/bench_4seasons.py
"""

from __future__ import annotations

import logging
import shutil
import tempfile
from pathlib import Path

import numpy as np
from _timing import best_of, ratio, small

from lsi_tools.ingest import run_conversion
from lsi_tools.ingest.fourseasons import FourSeasons

FRAMES = 300 if small() else 10_000
IDENT = "0,0,0,0,0,0,1"


def write_recording(root: Path) -> Path:
    rng = np.random.default_rng(0)
    rec, cal = root / "recording_2020-10-07_14-47-51", root / "calibration"
    rec.mkdir(parents=True)
    cal.mkdir()
    for k in (0, 1):
        (cal / f"undistorted_calib_{k}.txt").write_text("Pinhole 501.47 501.47 421.79 167.65 0 0 0 0\n800 400\n"
                                                        "crop\n800 400\n")
    (cal / "undistorted_calib_stereo.txt").write_text("1 0 0 -0.3005\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")
    e_gpsw = "4176000.0,855000.0,4727000.0,0.1,0.2,0.3,0.927"
    blocks = [("transform_S_AS", IDENT), ("TS_cam_imu", IDENT), ("transform_w_gpsw", "1,2,3,0,0,0.6,0.8"),
              ("transform_gps_imu", IDENT), ("transform_e_gpsw", e_gpsw)]
    (rec / "Transformations.txt").write_text("".join(f"# {n}: translation vector, rotation quaternion\n{v}\n\n"
                                                     for n, v in blocks) + "# GNSS scale\n1.3\n")
    ids = 1602074877 * 10**9 + np.arange(FRAMES, dtype=np.int64) * 256 * 195_313
    q = rng.normal(size=(FRAMES, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    t = np.cumsum(rng.normal(size=(FRAMES, 3)), axis=0)
    (rec / "GNSSPoses.txt").write_text(
        "# timestamp_ns, tran_x, tran_y, tran_z, quat_x, quat_y, quat_z, quat_w, scale, fusion_quality, v3\n"
        + "".join(f"{i},{','.join(repr(float(v)) for v in (*t[k], *q[k]))},1.3,1,1\n"
                  for k, i in enumerate(ids.tolist())))
    (rec / "times.txt").write_text("".join(f"{i} {i // 10**9}.{i % 10**9:09d} 2.5\n" for i in ids.tolist()))
    return rec


def main() -> None:
    from kapture.io.records import TransferAction
    from tools.kapture_import_4seasons import import_4seasons_sequence

    logging.getLogger("kapture").setLevel(logging.CRITICAL)
    work = Path(tempfile.mkdtemp(prefix="bench-4seasons-"))
    try:
        rec = write_recording(work)

        def kap() -> int:
            import_4seasons_sequence(str(work / "calibration"), str(rec), str(work / "kap"), TransferAction.skip,
                                     True)
            return sum(1 for line in (work / "kap" / "sensors" / "trajectories.txt").read_text().splitlines()
                       if line and not line.startswith("#"))

        def lsi() -> int:
            ds = run_conversion(FourSeasons(rec), work / "out", images="none", overwrite=True, command="bench")
            return ds.frames.num_rows

        t_kap, n = best_of(3, kap)
        t_lsi, m = best_of(3, lsi)
        assert n == FRAMES and m == 2 * FRAMES, (n, m)
        print(f"frames: {FRAMES:,} (all key frames), images: {2 * FRAMES:,}")
        print(f"kapture_import_4seasons : {t_kap:.3f} s")
        print(f"lsi convert 4seasons    : {t_lsi:.3f} s")
        ratio("kapture / lsi", t_kap / t_lsi)
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
