"""``colmap``: the text model ``pycolmap.Reconstruction.read_text`` reads, one per split group (a named split's
labels, else ``source_split``, else one group ``all``), as ``DEST/<group>/``:
``cameras.txt`` (one camera per distinct intrinsics: ``CAMERA_ID MODEL WIDTH HEIGHT PARAMS``),
``images.txt`` (``IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME`` of **cam_from_world**, then an empty
points line), an empty ``points3D.txt``, and ``images/<NAME>`` links to the dataset's images when it has them.
COLMAP needs intrinsics: rows without them are refused (the NavVis release publishes none). Numbers are
written with ``repr`` so they read back as the same float64.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lsi_tools.core.geometry import invert
from lsi_tools.core.io import Dataset
from lsi_tools.core.schema import column_array, pose_arrays
from lsi_tools.export.common import intrinsics, link_image, num

COLMAP_IMAGES_HEADER = ("# Image list with two lines of data per image:\n"
                        "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
                        "#   POINTS2D[] as (X, Y, POINT3D_ID)\n")
COLMAP_CAMERAS_HEADER = ("# Camera list with one line of data per camera:\n"
                         "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n")
COLMAP_POINTS_HEADER = ("# 3D point list with one line of data per point:\n"
                        "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[]\n")


def write_colmap(ds: Dataset, out: Path, rows: np.ndarray, names: list[str]) -> list[Path]:
    q, t = pose_arrays(ds.frames)
    q_cw, t_cw = invert(q[rows], t[rows])
    cams = intrinsics(ds, rows, "colmap", need_params=True)
    cam_id: dict[tuple, int] = {}
    for c in cams:
        cam_id.setdefault(c, len(cam_id) + 1)
    out.mkdir(parents=True, exist_ok=True)
    (out / "cameras.txt").write_text(COLMAP_CAMERAS_HEADER + "".join(
        f"{i} {m} {w} {h} " + " ".join(num(p) for p in ps) + "\n" for (m, w, h, ps), i in cam_id.items()))
    paths = column_array(ds.frames, "image_path")
    lines = []
    for k, r in enumerate(rows):
        vals = " ".join(num(v) for v in (*q_cw[k], *t_cw[k]))
        lines.append(f"{k + 1} {vals} {cam_id[cams[k]]} {names[r]}\n\n")
        link_image(ds, paths[r], out / "images" / names[r])
    (out / "images.txt").write_text(COLMAP_IMAGES_HEADER + "".join(lines))
    (out / "points3D.txt").write_text(COLMAP_POINTS_HEADER)
    return [out / "cameras.txt", out / "images.txt", out / "points3D.txt"]
