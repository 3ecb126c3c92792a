"""kapture files in the rig route (``lsi convert rig``): ``sensors/rigs.txt`` as ``--rig`` and
``sensors/records_camera.txt`` as ``--images``.

- ``rigs.txt`` rows are **sensor_from_rig** (kapture's convention, w first); the rig reader returns
  ``rig_from_cam``, their inverse. Intrinsics and sizes come from ``sensors.txt`` beside it when present
  (COLMAP models); members that sensors.txt declares as non-cameras (gnss, lidar, ...) are not cameras of the
  rig. The file must hold one rig.
- ``records_camera.txt`` rows ``timestamp, camera_id, image_path``: paths are relative to the ``records_data``
  folder beside it; timestamps are integers taken as **microseconds** (kapture's usual unit, and the rig
  route's default ``--trajectory-time-unit``); a kapture in another unit converts with ``lsi convert kapture
  --time-unit``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.core.geometry import invert
from lsi_tools.ingest.readers import kapture as kr
from lsi_tools.ingest.readers.rig_model import Rig, RigCamera, check_camera_count
from lsi_tools.ingest.readers.text import optional_file, read_text
from lsi_tools.ingest.readers.text_table import read_table, row_line

NS_PER_US = 1000


def is_kapture_file(path: Path) -> bool:
    """kapture writes '# kapture format: 1.x' as the first line of each text file."""
    with open(path, "rb") as f:
        return f.readline().lstrip().startswith(b"# kapture format")


def read_kapture_rig(path: Path, rig_frame: str = "auto") -> Rig:
    sensors = kr.read_sensors(path.parent / "sensors.txt") if optional_file(path.parent / "sensors.txt") else None
    rigs = kr.read_rigs(path, sensors)
    check_camera_count(path, None, len(rigs.key))
    ids = list(dict.fromkeys(rigs.key.tolist()))
    if len(ids) != 1:
        raise SourceLayoutError(path, rigs.line(0) if ids else None, "one rig", f"rigs {', '.join(ids[:6])}")
    if rig_frame not in ("auto", ids[0]):
        raise SourceLayoutError(path, rigs.line(0), f"--rig-frame auto (the rig {ids[0]!r} is the frame)",
                                repr(rig_frame))
    q_rc, t_rc = invert(rigs.q, rigs.t)   # rig_from_cam = inverse(sensor_from_rig)
    cams, notes = [], []
    for i, sid in enumerate(rigs.device.tolist()):
        if sensors is not None and sid not in sensors.cameras:
            notes.append(f"{path.name}:{rigs.line(i)}: {sid} is a {sensors.types[sid]}, not a camera (not used)")
            continue
        c = sensors.cameras[sid] if sensors is not None else None
        cams.append(RigCamera(sid, q_rc[i], t_rc[i], c.model if c else None, c.width if c else None,
                              c.height if c else None, c.params if c else None))
    if not cams:
        raise SourceLayoutError(path, None, "at least one camera in the rig", "none")
    if sensors is None:
        notes.append(f"no sensors.txt beside {path.name}: no intrinsics")
    return Rig(ids[0], tuple(cams), path, "kapture", ids[0], notes)


def read_kapture_records(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, Path]:
    """records_camera.txt for an image list: (times in ns from microseconds, camera ids, paths, their root)."""
    data = read_text(path, "kapture's records_camera.txt")
    ts, cam, rel = read_table(path, data, "iss", ",", "'timestamp, device_id, image_path' (kapture)")
    line = lambda i: row_line(data, i)  # noqa: E731
    return kr.to_ns(path, line, ts, "us", NS_PER_US, "is what lsi convert rig reads records_camera.txt in"), cam, rel, \
        path.parent / "records_data"
