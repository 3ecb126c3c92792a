"""Camera checks of a frame table: one camera_id within one sequence (one rig) is one physical camera. Part of
``lsi validate``; the intrinsics check itself is ``core.intrinsics.check_intrinsics`` (io runs it too)."""

from __future__ import annotations

import pyarrow as pa
import pyarrow.compute as pc

from lsi_tools.core.checks import MAX_LISTED, Finding
from lsi_tools.core.intrinsics import check_intrinsics

__all__ = ["check_cameras", "check_intrinsics"]


def check_cameras(frames: pa.Table, per_image_intrinsics: bool = False) -> list[Finding]:
    """One camera_id within one sequence (one rig) is one physical camera: one model and image size.

    Differing params are only a warning, and no finding at all when the manifest declares intrinsics per
    image (``intrinsics.per_image``: Cambridge's NVM gives every image its own focal length).
    """
    keys = ["sequence", "camera_id"]
    out = []
    checks = [(["camera_model", "width", "height"], "error", "model or image size")]
    if not per_image_intrinsics:
        checks.append((["params"], "warning", "intrinsics params"))
    for cols, level, what in checks:
        t = frames.select(keys + cols)
        if "width" in cols:  # an image the source lacks has no size: not a second camera
            t = t.filter(pc.and_(pc.is_valid(t.column("width")), pc.is_valid(t.column("height"))))
        if "params" in cols:  # lists cannot be grouped on: group on their text form
            t = t.set_column(2, "params", pa.array([str(v) for v in t.column("params").to_pylist()]))
        distinct = t.group_by(keys + cols).aggregate([]).group_by(keys).aggregate([([], "count_all")])
        many = distinct.filter(pc.greater(distinct.column("count_all"), 1))
        for row in many.to_pylist()[:MAX_LISTED]:
            out.append(Finding(level, "inconsistent-camera" if level == "error" else "camera-params-vary",
                               f"frames.parquet: camera {row['camera_id']!r} of sequence {row['sequence']!r} has "
                               f"{row['count_all']} different {what}; one rig camera should have one"))
    return out
