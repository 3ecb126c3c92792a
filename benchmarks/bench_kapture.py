"""``lsi convert kapture`` vs kapture's own reader on the same kapture 1.1 folder.

A four-camera rig (sensor_from_rig in rigs.txt), 25,000 rig poses in trajectories.txt and 100,000 camera
records (images absent: poses only). In the same run:

  kapture: ``kapture.io.csv.kapture_from_dir`` + ``kapture.rigs_remove_inplace`` (per-camera poses in memory,
           nothing validated or written);
  lsi:     the whole ``lsi convert kapture`` path (strict parse, id and duplicate checks, rig composition,
           path policy, validation, atomic Parquet write) through ``run_conversion``.

Best of 3 each. Run: .venv/bin/python benchmarks/bench_kapture.py
"""

from __future__ import annotations

import logging
import shutil
import tempfile
from pathlib import Path

import numpy as np
from _timing import best_of, ratio, small

from lsi_tools.ingest import run_conversion
from lsi_tools.ingest.kapture import Kapture

SHOTS, CAMS = (500 if small() else 25_000), 4


def write_folder(root: Path) -> None:
    rng = np.random.default_rng(0)
    sdir = root / "sensors"
    sdir.mkdir(parents=True)
    head = "# kapture format: 1.1\n"

    def poses(n: int) -> list[str]:
        q = rng.normal(size=(n, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        t = rng.uniform(-100, 100, size=(n, 3))
        return [", ".join(repr(float(v)) for v in (*q[i], *t[i])) for i in range(n)]

    cams = [f"cam{i}" for i in range(CAMS)]
    (sdir / "sensors.txt").write_text(head + "# sensor_id, name, sensor_type, [sensor_params]+\n" + "".join(
        f"{c}, , camera, PINHOLE, 1024, 768, 600, 600, 512, 384\n" for c in cams))
    (sdir / "rigs.txt").write_text(head + "# rig_id, sensor_id, qw, qx, qy, qz, tx, ty, tz\n" + "".join(
        f"rig, {c}, {p}\n" for c, p in zip(cams, poses(CAMS), strict=True)))
    times = 1_600_000_000_000_000 + np.arange(SHOTS) * 100_000
    (sdir / "trajectories.txt").write_text(head + "# timestamp, device_id, qw, qx, qy, qz, tx, ty, tz\n" + "".join(
        f"{ts}, rig, {p}\n" for ts, p in zip(times.tolist(), poses(SHOTS), strict=True)))
    (sdir / "records_camera.txt").write_text(head + "# timestamp, device_id, image_path\n" + "".join(
        f"{ts}, {c}, {c}/{ts}.jpg\n" for ts in times.tolist() for c in cams))


def kapture_read(root: Path) -> int:
    import kapture
    from kapture.io.csv import kapture_from_dir

    kd = kapture_from_dir(str(root))
    kapture.rigs_remove_inplace(kd.trajectories, kd.rigs)
    return sum(1 for ts, cam, _ in kapture.flatten(kd.records_camera) if (ts, cam) in kd.trajectories)


def main() -> None:
    logging.getLogger("kapture").setLevel(logging.CRITICAL)
    work = Path(tempfile.mkdtemp(prefix="bench-kapture-"))
    try:
        src = work / "kapture"
        write_folder(src)
        t_kap, n = best_of(3, lambda: kapture_read(src))

        def lsi() -> int:
            ds = run_conversion(Kapture(src), work / "out", images="none", overwrite=True, command="bench")
            return ds.frames.num_rows

        t_lsi, m = best_of(3, lsi)
        assert n == m == SHOTS * CAMS, (n, m)
        print(f"records: {SHOTS * CAMS:,} ({CAMS} cameras on one rig), rig poses: {SHOTS:,}")
        print(f"kapture_from_dir + rigs_remove_inplace : {t_kap:.3f} s")
        print(f"lsi convert kapture                    : {t_lsi:.3f} s")
        ratio("kapture / lsi", t_kap / t_lsi)
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
