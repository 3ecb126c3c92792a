"""``kapture`` (format 1.1), one model per split group as ``DEST/<group>/sensors/``:

- ``sensors.txt``: one camera per camera of the rig model (``lsi_tools.export.rigs``): per camera_id, or per
  distinct intrinsics of a camera_id when they vary (Cambridge's per-image focal); ``MODEL, w, h, params``;
- ``rigs.txt``: ``rig_id, sensor_id, qw..tz`` of **sensor_from_rig**, for every multi-camera rig;
- ``trajectories.txt``: ``timestamp, device_id, qw..tz`` of **device_from_world**: the rig's pose
  (rig_from_world) at each capture location, or the camera's own (cam_from_world) for a camera on no rig
  and for the images of a location the rig does not reproduce (``lsi_tools.export.rigs``);
- ``records_camera.txt``: ``timestamp, sensor_id, image_path`` and ``records_data/<NAME>`` links.

Timestamps are microseconds, the frame table's ``timestamp_us`` (the earliest of a location's images, so
every camera of one rig shot shares it); locations without one get the synthetic clock described in
``lsi_tools.export.rigs`` (7-Scenes and Cambridge: 0, 1, 2, ... in frame-table order). A camera needs at
least its image size; rows without one are refused. Numbers are written with ``repr``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lsi_tools.core.errors import LsiError
from lsi_tools.core.geometry import compose, invert
from lsi_tools.core.io import Dataset
from lsi_tools.core.schema import column_array
from lsi_tools.export.common import intrinsics, link_image, num
from lsi_tools.export.rigs import RigModel, rig_model

KAPTURE_HEAD = "# kapture format: 1.1\n"


def pose_text(q: np.ndarray, t: np.ndarray) -> str:
    return ", ".join(num(v) for v in (*q, *t))


def device_names(m: RigModel) -> tuple[list[str], list[str], np.ndarray]:
    """(sensor id per camera, device id per rig, whether each rig is a real rig (>= 2 sensors))."""
    sensors = m.camera_names()
    real = np.bincount(m.rig_of_camera, minlength=len(m.rigs)) > 1
    rig_ids = [m.rigs[r].replace("/", "_").replace(",", "_").replace(" ", "_") if real[r]
               else sensors[int(m.ref_camera[r])] for r in range(len(m.rigs))]
    clash = set(sensors) & {d for d, is_rig in zip(rig_ids, real, strict=True) if is_rig}
    if clash:
        raise LsiError(f"cannot export: rig {sorted(clash)[0]!r} has the name of one of the cameras")
    return sensors, rig_ids, real


def sensor_lines(m: RigModel, sensors: list[str]) -> str:
    return "".join(f"{sid}, {sid}, camera, {model}, {w}, {h}" + "".join(f", {num(p)}" for p in ps) + "\n"
                   for sid, (_, _, (model, w, h, ps)) in zip(sensors, m.cameras, strict=True))


def rig_lines(m: RigModel, sensors: list[str], rig_ids: list[str], real: np.ndarray, rig_from_sensor: bool) -> str:
    """One line per sensor of a real rig: sensor_from_rig (kapture) or rig_from_sensor (LaMAR)."""
    q, t = m.cam_from_rig_q, m.cam_from_rig_t
    if rig_from_sensor:
        q, t = invert(q, t)
    return "".join(f"{rig_ids[r]}, {sensors[c]}, {pose_text(q[c], t[c])}\n"
                   for c, r in enumerate(m.rig_of_camera) if real[r])


def trajectory_lines(m: RigModel, sensors: list[str], rig_ids: list[str], world_from_device: bool) -> str:
    """One pose per frame: the rig's, or, for one image of a location the rig missed, its camera's own
    (device = the sensor), so the image keeps the dataset's pose."""
    q, t = m.world_from_rig_q.copy(), m.world_from_rig_t.copy()
    one = np.flatnonzero(m.frame_single)
    cam = m.camera_of_row[m.frame_first_row[one]]
    q[one], t[one] = compose(q[one], t[one], *invert(m.cam_from_rig_q[cam], m.cam_from_rig_t[cam]))
    if not world_from_device:
        q, t = invert(q, t)
    device = [rig_ids[r] for r in m.frame_rig]
    for k, c in zip(one, cam, strict=True):
        device[k] = sensors[c]
    keys = list(zip(m.frame_time_us.tolist(), device, strict=True))
    if len(set(keys)) < len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise LsiError(f"cannot export: two poses of {dup[1]!r} have the same time {dup[0]} us")
    return "".join(f"{ts}, {dev}, {pose_text(q[k], t[k])}\n" for k, (ts, dev) in enumerate(keys))


def record_lines(m: RigModel, sensors: list[str], names: list[str]) -> str:
    return "".join(f"{m.frame_time_us[fk]}, {sensors[ck]}, {name}\n"
                   for fk, ck, name in zip(m.frame_of_row, m.camera_of_row, names, strict=True))


def write_kapture(ds: Dataset, out: Path, rows: np.ndarray, names: list[str], tol_m: float = 1e-6,
                  tol_deg: float = 1e-4) -> list[Path]:
    m = rig_model(ds, rows, intrinsics(ds, rows, "kapture", need_params=False), tol_m, tol_deg)
    sensors, rig_ids, real = device_names(m)
    row_names = [names[r] for r in rows]
    s = out / "sensors"
    s.mkdir(parents=True, exist_ok=True)
    files = {
        "sensors.txt": "# sensor_id, name, sensor_type, [sensor_params]+\n" + sensor_lines(m, sensors),
        "rigs.txt": "# rig_id, sensor_id, qw, qx, qy, qz, tx, ty, tz\n"
                    + rig_lines(m, sensors, rig_ids, real, rig_from_sensor=False),
        "trajectories.txt": "# timestamp, device_id, qw, qx, qy, qz, tx, ty, tz\n"
                            + trajectory_lines(m, sensors, rig_ids, world_from_device=False),
        "records_camera.txt": "# timestamp, device_id, image_path\n" + record_lines(m, sensors, row_names),
    }
    if not real.any():
        del files["rigs.txt"]
    for name, text in files.items():
        (s / name).write_text(KAPTURE_HEAD + text)
    paths = column_array(ds.frames, "image_path")
    for r in rows:
        link_image(ds, paths[r], s / "records_data" / names[r])
    return [s / name for name in files]
