"""COLMAP and kapture exports: the two formats localization pipelines (hloc, kapture-localization) read.

Both write one model per split group (a named split's labels, else ``source_split``, else one group
``all``), as ``DEST/<group>/...``, and link the dataset's images beside it when it has them.

``colmap`` (text model, the layout ``pycolmap.Reconstruction.read_text`` reads):
``cameras.txt`` (one camera per distinct intrinsics: ``CAMERA_ID MODEL WIDTH HEIGHT PARAMS``),
``images.txt`` (``IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME`` of **cam_from_world**, then an empty
points line), an empty ``points3D.txt``, and ``images/<NAME>`` links. COLMAP needs intrinsics: rows without
them are refused (the NavVis release publishes none).

``kapture`` (format 1.1): ``sensors/sensors.txt`` (one camera sensor per camera_id, or per distinct
intrinsics of a camera_id when they vary, e.g. Cambridge's per-image focal), ``sensors/trajectories.txt``
(``timestamp, device_id, qw, qx, qy, qz, tx, ty, tz`` of **cam_from_world**, kapture's device_from_world),
``sensors/records_camera.txt`` and ``sensors/records_data/<NAME>`` links. kapture groups the images of one
rig shot by timestamp, so the timestamp is the capture location's index (its order in the frame table).
A camera needs at least its image size; rows without one are refused.

Numbers are written with ``repr`` so they read back as the same float64.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from lsi_tools.errors import LsiError
from lsi_tools.geometry import invert
from lsi_tools.io import Dataset
from lsi_tools.schema import column_array, pose_arrays

COLMAP_IMAGES_HEADER = ("# Image list with two lines of data per image:\n"
                        "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
                        "#   POINTS2D[] as (X, Y, POINT3D_ID)\n")
COLMAP_CAMERAS_HEADER = ("# Camera list with one line of data per camera:\n"
                         "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n")
COLMAP_POINTS_HEADER = ("# 3D point list with one line of data per point:\n"
                        "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[]\n")
KAPTURE_HEAD = "# kapture format: 1.1\n"


def _num(v: float) -> str:
    return repr(float(v))


def _intrinsics(ds: Dataset, rows: np.ndarray, fmt: str, need_params: bool) -> list[tuple]:
    """(model, width, height, params tuple) per row; refuses rows the format cannot describe."""
    f = ds.frames
    model, w, h, params = (f.column(c).to_pylist() for c in ("camera_model", "width", "height", "params"))
    out = []
    for r in rows:
        if w[r] is None or h[r] is None or (need_params and (model[r] is None or params[r] is None)):
            what = "camera model, parameters and image size" if need_params else "image size"
            ids = column_array(f, "image_id")
            raise LsiError(f"cannot export to {fmt}: image {ids[r]!r} has no {what} (this dataset's source "
                           "publishes none); export posenet or tum instead")
        out.append((model[r] or "UNKNOWN_CAMERA", int(w[r]), int(h[r]), tuple(params[r] or ())))
    return out


def _link_image(ds: Dataset, rel: str | None, dest: Path) -> None:
    """Link the dataset's image (following its own link) to dest, when the dataset has it."""
    if rel is None:
        return
    src = (ds.root / rel).resolve()
    if src.is_file():
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.symlink(src, dest)


def write_colmap(ds: Dataset, out: Path, rows: np.ndarray, names: list[str]) -> list[Path]:
    q, t = pose_arrays(ds.frames)
    q_cw, t_cw = invert(q[rows], t[rows])
    cams = _intrinsics(ds, rows, "colmap", need_params=True)
    cam_id: dict[tuple, int] = {}
    for c in cams:
        cam_id.setdefault(c, len(cam_id) + 1)
    out.mkdir(parents=True, exist_ok=True)
    (out / "cameras.txt").write_text(COLMAP_CAMERAS_HEADER + "".join(
        f"{i} {m} {w} {h} " + " ".join(_num(p) for p in ps) + "\n" for (m, w, h, ps), i in cam_id.items()))
    paths = column_array(ds.frames, "image_path")
    lines = []
    for k, r in enumerate(rows):
        vals = " ".join(_num(v) for v in (*q_cw[k], *t_cw[k]))
        lines.append(f"{k + 1} {vals} {cam_id[cams[k]]} {names[r]}\n\n")
        _link_image(ds, paths[r], out / "images" / names[r])
    (out / "images.txt").write_text(COLMAP_IMAGES_HEADER + "".join(lines))
    (out / "points3D.txt").write_text(COLMAP_POINTS_HEADER)
    return [out / "cameras.txt", out / "images.txt", out / "points3D.txt"]


def write_kapture(ds: Dataset, out: Path, rows: np.ndarray, names: list[str]) -> list[Path]:
    f = ds.frames
    q, t = pose_arrays(f)
    q_cw, t_cw = invert(q[rows], t[rows])
    cams = _intrinsics(ds, rows, "kapture", need_params=False)
    cam = column_array(f, "camera_id")
    variants: dict[str, dict[tuple, str]] = {}
    for r, c in zip(rows, cams, strict=True):
        variants.setdefault(cam[r], {}).setdefault(c, "")
    for cid, v in variants.items():  # one sensor per camera_id unless its intrinsics vary
        for k, c in enumerate(v):
            v[c] = cid if len(v) == 1 else f"{cid}_{k}"
    loc = column_array(f, "location_id")
    loc_index = {name: i for i, name in enumerate(dict.fromkeys(loc[rows]))}
    sensors = "".join(f"{sid}, {sid}, camera, {m}, {w}, {h}" + "".join(f", {_num(p)}" for p in ps) + "\n"
                      for v in variants.values() for (m, w, h, ps), sid in v.items())
    traj, recs = [], []
    paths = column_array(f, "image_path")
    for k, r in enumerate(rows):
        sid, ts = variants[cam[r]][cams[k]], loc_index[loc[r]]
        traj.append(f"{ts}, {sid}, " + ", ".join(_num(v) for v in (*q_cw[k], *t_cw[k])) + "\n")
        recs.append(f"{ts}, {sid}, {names[r]}\n")
        _link_image(ds, paths[r], out / "sensors" / "records_data" / names[r])
    s = out / "sensors"
    s.mkdir(parents=True, exist_ok=True)
    (s / "sensors.txt").write_text(KAPTURE_HEAD + "# sensor_id, name, sensor_type, [sensor_params]+\n" + sensors)
    (s / "trajectories.txt").write_text(KAPTURE_HEAD + "# timestamp, device_id, qw, qx, qy, qz, tx, ty, tz\n"
                                        + "".join(traj))
    (s / "records_camera.txt").write_text(KAPTURE_HEAD + "# timestamp, device_id, image_path\n" + "".join(recs))
    return [s / "sensors.txt", s / "trajectories.txt", s / "records_camera.txt"]
