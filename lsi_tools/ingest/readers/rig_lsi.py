"""The project's own rig file (YAML or JSON), format ``lsi``::

    lsi_rig: 1
    rig_id: trolley
    cameras:
      - {id: cam0, model: PINHOLE, width: 1024, height: 768, params: [fx, fy, cx, cy],
         rig_from_cam: {q_wxyz: [w, x, y, z], t: [x, y, z]}, time_offset_ms: 0.0, is_ceiling: false}

See converters/rig.md for every field.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.ingest.readers.lined import get_field, get_numbers, line_of
from lsi_tools.ingest.readers.rig_model import (
    COLMAP_PARAMS,
    MAX_SIDE,
    Rig,
    RigCamera,
    check_camera_count,
    check_unique_ids,
    unit_quat,
)


def _intrinsics(path: Path, cam: Any) -> tuple[str | None, int | None, int | None, tuple[float, ...] | None]:
    model = get_field(path, cam, "model", (str, type(None)), "a COLMAP camera model name or null", None)
    if model is None:
        return None, None, None, None
    if model not in COLMAP_PARAMS:
        raise SourceLayoutError(path, line_of(cam, "model"), "a COLMAP camera model name", repr(model))
    width = get_field(path, cam, "width", int, "the image width in pixels")
    height = get_field(path, cam, "height", int, "the image height in pixels")
    for key, v in (("width", width), ("height", height)):
        if not 0 < v <= MAX_SIDE:
            raise SourceLayoutError(path, line_of(cam, key), f"{key!r}: pixels in 1..{MAX_SIDE}", repr(v)[:40])
    params = get_numbers(path, cam, "params", COLMAP_PARAMS[model], f"{COLMAP_PARAMS[model]} numbers for {model}")
    return model, width, height, tuple(float(x) for x in params)


def read_lsi_rig(path: Path, doc: Any) -> Rig:
    version = get_field(path, doc, "lsi_rig", int, "the rig file version 1")
    if version != 1:
        raise SourceLayoutError(path, line_of(doc, "lsi_rig"), "lsi_rig: 1", str(version))
    rig_id = str(get_field(path, doc, "rig_id", (str, int), "the rig's name"))
    cams = get_field(path, doc, "cameras", list, "a list of cameras")
    if not cams:
        raise SourceLayoutError(path, line_of(doc, "cameras"), "at least one camera", "an empty list")
    check_camera_count(path, line_of(doc, "cameras"), len(cams))
    out = []
    for cam in cams:
        cid = str(get_field(path, cam, "id", (str, int), "the camera id used in the image list"))
        pose = get_field(path, cam, "rig_from_cam", dict, "a mapping with q_wxyz (w, x, y, z) and t (x, y, z)")
        q = unit_quat(path, line_of(pose, "q_wxyz"), get_numbers(path, pose, "q_wxyz", 4, "4 numbers (w, x, y, z)"))
        t = get_numbers(path, pose, "t", 3, "the camera centre (x, y, z) in the rig frame (m)")
        model, width, height, params = _intrinsics(path, cam)
        offset = float(get_field(path, cam, "time_offset_ms", (int, float), "milliseconds", 0.0))
        ceiling = get_field(path, cam, "is_ceiling", (bool, type(None)), "true or false", None)
        out.append(RigCamera(cid, q, t, model, width, height, params, offset, ceiling))
    check_unique_ids(path, [c.id for c in out], [line_of(c) for c in cams])
    return Rig(rig_id, tuple(out), path, "lsi", "as defined by the rig file")
