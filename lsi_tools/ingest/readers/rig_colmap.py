"""COLMAP (>= 3.12) ``rig_config.json``: one rig; ``cam_from_rig_rotation`` [w, x, y, z] and
``cam_from_rig_translation``; the ``ref_sensor`` is the rig frame; camera id = last folder of ``image_prefix``.
Sizes are not in that file (null)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.core.geometry import invert
from lsi_tools.ingest.readers.lined import get_field, get_numbers, line_of
from lsi_tools.ingest.readers.rig_model import (
    COLMAP_PARAMS,
    Rig,
    RigCamera,
    check_camera_count,
    check_unique_ids,
    unit_quat,
)


def read_colmap_rig(path: Path, doc: Any) -> Rig:
    if not isinstance(doc, list) or len(doc) != 1:
        raise SourceLayoutError(path, line_of(doc), "exactly one rig in rig_config.json (a list of one)",
                                f"{len(doc)} rigs" if isinstance(doc, list) else type(doc).__name__)
    cams = get_field(path, doc[0], "cameras", list, "a list of cameras")
    check_camera_count(path, line_of(doc[0], "cameras"), len(cams))
    out, lines = [], []
    for cam in cams:
        prefix = get_field(path, cam, "image_prefix", str, "the image path prefix of this camera")
        cid = prefix.strip("/").split("/")[-1]
        if cam.get("ref_sensor") is True:
            q_rc, t_rc = np.array([1.0, 0, 0, 0]), np.zeros(3)
        else:
            line = line_of(cam, "cam_from_rig_rotation")
            q = unit_quat(path, line, get_numbers(path, cam, "cam_from_rig_rotation", 4, "4 numbers (w, x, y, z)"))
            t = get_numbers(path, cam, "cam_from_rig_translation", 3, "3 numbers (x, y, z)")
            q_cam_from_rig, t_cam_from_rig = q, t
            qi, ti = invert(q_cam_from_rig, t_cam_from_rig)
            q_rc, t_rc = qi[0], ti[0]
        model, params = cam.get("camera_model_name"), cam.get("camera_params")
        if model is not None and model not in COLMAP_PARAMS:
            raise SourceLayoutError(path, line_of(cam, "camera_model_name"), "a COLMAP camera model", repr(model))
        if model is not None:
            params = tuple(float(x) for x in get_numbers(path, cam, "camera_params", COLMAP_PARAMS[model], model))
        out.append(RigCamera(cid, q_rc, t_rc, model, None, None, params if model else None))
        lines.append(line_of(cam))
    if sum(1 for c in cams if isinstance(c, dict) and c.get("ref_sensor") is True) != 1:
        raise SourceLayoutError(path, line_of(doc[0]), "exactly one camera with ref_sensor: true", "none or several")
    check_unique_ids(path, [c.id for c in out], lines)
    ref = next(c.id for c, raw in zip(out, cams, strict=True) if raw.get("ref_sensor") is True)
    return Rig(path.stem, tuple(out), path, "colmap", ref)
