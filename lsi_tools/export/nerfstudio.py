"""``nerfstudio``: ``DEST/transforms.json`` as nerfstudio's ``nerfstudio-data`` parser reads it, and
``DEST/images/<NAME>`` links to the dataset's images when it has them.

- ``frames[].transform_matrix`` is camera-to-world in the OpenGL / Blender camera convention (x right, y up,
  z back): ``world_from_cam @ diag(1, -1, -1, 1)`` of the dataset's OpenCV-axis pose, in the dataset's own
  world frame (no axis swap, no re-centring, no scaling: nerfstudio's own COLMAP importer swaps world axes and
  records ``applied_transform``; this export needs neither and writes none).
- Intrinsics per frame: ``fl_x fl_y cx cy w h`` and the distortion of ``camera_model`` ``OPENCV`` (``k1 k2
  p1 p2``; the pinhole and radial COLMAP models map onto it with zeros) or ``OPENCV_FISHEYE`` (``k1 k2 k3
  k4``). Other COLMAP models are refused rather than approximated, as are rows without intrinsics.
- nerfstudio reads ``camera_model`` at the top level only (one per file), so a dataset with both kinds of
  camera gets one file per kind, ``transforms_opencv.json`` and ``transforms_opencv_fisheye.json`` (pass
  either to ``--data``); otherwise it is the one ``transforms.json``.
- ``file_path`` is relative to DEST (``images/<NAME>``); ``train_filenames`` / ``val_filenames`` /
  ``test_filenames`` list the rows of those labels in the named split (or ``source_split``); rows labelled
  otherwise (buffer, unassigned) are in ``frames`` but in none of the lists. Each frame also carries its
  ``image_id`` and ``split`` label.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from lsi_tools.core.errors import LsiError
from lsi_tools.core.geometry import quat_to_matrix
from lsi_tools.core.io import Dataset
from lsi_tools.core.schema import column_array, pose_arrays
from lsi_tools.export.common import export_names, intrinsics, link_image, split_groups

OPENCV_FROM_OPENGL = np.diag([1.0, -1.0, -1.0, 1.0])


def camera_fields(model: str, w: int, h: int, p: tuple) -> dict[str, Any]:
    """nerfstudio's intrinsics of one COLMAP camera."""
    p = tuple(float(v) for v in p)
    simple = {"SIMPLE_PINHOLE": 0, "SIMPLE_RADIAL": 1, "RADIAL": 2}
    if model in simple and len(p) == 3 + simple[model]:
        fx = fy = p[0]
        cx, cy, ks = p[1], p[2], p[3:] + (0.0,) * (2 - simple[model])
        dist = {"k1": ks[0], "k2": ks[1], "p1": 0.0, "p2": 0.0}
    elif model in ("PINHOLE", "OPENCV") and len(p) == (4 if model == "PINHOLE" else 8):
        fx, fy, cx, cy = p[:4]
        k = p[4:] or (0.0,) * 4
        dist = {"k1": k[0], "k2": k[1], "p1": k[2], "p2": k[3]}
    elif model == "OPENCV_FISHEYE" and len(p) == 8:
        fx, fy, cx, cy = p[:4]
        dist = {f"k{i + 1}": p[4 + i] for i in range(4)}
    else:
        raise LsiError(f"cannot export to nerfstudio: camera model {model} with {len(p)} parameters has no "
                       "nerfstudio equivalent (OPENCV or OPENCV_FISHEYE)")
    ns_model = "OPENCV_FISHEYE" if model == "OPENCV_FISHEYE" else "OPENCV"
    return {"camera_model": ns_model, "fl_x": fx, "fl_y": fy, "cx": cx, "cy": cy, "w": w, "h": h, **dist}


def opengl_world_from_cam(q_world_from_cam: np.ndarray, t_world_from_cam: np.ndarray) -> np.ndarray:
    """(N, 4, 4) camera-to-world matrices with OpenGL camera axes."""
    m = np.tile(np.eye(4), (len(q_world_from_cam), 1, 1))
    m[:, :3, :3] = quat_to_matrix(q_world_from_cam)
    m[:, :3, 3] = t_world_from_cam
    return m @ OPENCV_FROM_OPENGL


def write_nerfstudio(ds: Dataset, tmp: Path, split: str | None) -> list[Path]:
    f = ds.frames
    rows = np.arange(f.num_rows)
    cams = intrinsics(ds, rows, "nerfstudio", need_params=True)
    mats = opengl_world_from_cam(*pose_arrays(f))
    names = export_names(ds)
    groups, ids, paths = split_groups(ds, split), column_array(f, "image_id"), column_array(f, "image_path")
    fields = {c: camera_fields(*c) for c in dict.fromkeys(cams)}
    docs: dict[str, dict[str, Any]] = {}
    for r in rows:
        rel = f"images/{names[r]}"
        cam = fields[cams[r]]
        doc = docs.setdefault(cam["camera_model"], {"camera_model": cam["camera_model"], "frames": []})
        doc["frames"].append({"file_path": rel, "transform_matrix": mats[r].tolist(), **cam,
                              "image_id": ids[r], "split": groups[r]})
        if groups[r] in ("train", "val", "test"):
            doc.setdefault(f"{groups[r]}_filenames", []).append(rel)
        link_image(ds, paths[r], tmp / rel)
    written = []
    for model, doc in docs.items():
        rel_json = Path("transforms.json" if len(docs) == 1 else f"transforms_{model.lower()}.json")
        # json writes floats with repr: every number reads back as the same float64
        (tmp / rel_json).write_text(json.dumps(doc, indent=1) + "\n")
        written.append(rel_json)
    return written
