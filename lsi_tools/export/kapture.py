"""``kapture`` (format 1.1), one model per split group as ``DEST/<group>/``: ``sensors/sensors.txt`` (one camera
sensor per camera_id, or per distinct intrinsics of a camera_id when they vary, e.g. Cambridge's per-image
focal), ``sensors/trajectories.txt`` (``timestamp, device_id, qw, qx, qy, qz, tx, ty, tz`` of
**cam_from_world**, kapture's device_from_world), ``sensors/records_camera.txt`` and
``sensors/records_data/<NAME>`` links. kapture groups the images of one rig shot by timestamp, so the
timestamp is the capture location's index (its order in the frame table). A camera needs at least its image
size; rows without one are refused. Numbers are written with ``repr`` so they read back as the same float64.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lsi_tools.core.geometry import invert
from lsi_tools.core.io import Dataset
from lsi_tools.core.schema import column_array, pose_arrays
from lsi_tools.export.common import intrinsics, link_image, num

KAPTURE_HEAD = "# kapture format: 1.1\n"


def write_kapture(ds: Dataset, out: Path, rows: np.ndarray, names: list[str]) -> list[Path]:
    f = ds.frames
    q, t = pose_arrays(f)
    q_cw, t_cw = invert(q[rows], t[rows])
    cams = intrinsics(ds, rows, "kapture", need_params=False)
    cam = column_array(f, "camera_id")
    variants: dict[str, dict[tuple, str]] = {}
    for r, c in zip(rows, cams, strict=True):
        variants.setdefault(cam[r], {}).setdefault(c, "")
    for cid, v in variants.items():  # one sensor per camera_id unless its intrinsics vary
        for k, c in enumerate(v):
            v[c] = cid if len(v) == 1 else f"{cid}_{k}"
    loc = column_array(f, "location_id")
    loc_index = {name: i for i, name in enumerate(dict.fromkeys(loc[rows]))}
    sensors = "".join(f"{sid}, {sid}, camera, {m}, {w}, {h}" + "".join(f", {num(p)}" for p in ps) + "\n"
                      for v in variants.values() for (m, w, h, ps), sid in v.items())
    traj, recs = [], []
    paths = column_array(f, "image_path")
    for k, r in enumerate(rows):
        sid, ts = variants[cam[r]][cams[k]], loc_index[loc[r]]
        traj.append(f"{ts}, {sid}, " + ", ".join(num(v) for v in (*q_cw[k], *t_cw[k])) + "\n")
        recs.append(f"{ts}, {sid}, {names[r]}\n")
        link_image(ds, paths[r], out / "sensors" / "records_data" / names[r])
    s = out / "sensors"
    s.mkdir(parents=True, exist_ok=True)
    (s / "sensors.txt").write_text(KAPTURE_HEAD + "# sensor_id, name, sensor_type, [sensor_params]+\n" + sensors)
    (s / "trajectories.txt").write_text(KAPTURE_HEAD + "# timestamp, device_id, qw, qx, qy, qz, tx, ty, tz\n"
                                        + "".join(traj))
    (s / "records_camera.txt").write_text(KAPTURE_HEAD + "# timestamp, device_id, image_path\n" + "".join(recs))
    return [s / "sensors.txt", s / "trajectories.txt", s / "records_camera.txt"]
