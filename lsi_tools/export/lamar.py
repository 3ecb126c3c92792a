"""``lamar``: LaMAR Capture sessions, one per split group, as ``DEST/sessions/<group>/``:
``sensors.txt`` (``sensor_id, name, camera, MODEL, w, h, params``), ``rigs.txt`` (``rig_id, sensor_id,
qw..tz`` of **rig_from_sensor**), ``trajectories.txt`` (``timestamp, device_id, qw..tz`` of
**world_from_device**: the rig at each capture location, or the camera itself where there is no rig or the
rig does not reproduce the location), ``images.txt``
(``timestamp, sensor_id, image_path``) and ``raw_data/<NAME>`` links to the images.

The same cameras, rigs, frames and clock as the kapture export (``lsi_tools.export.rigs``), with both
transforms in the opposite direction: LaMAR stores world_from_device and rig_from_sensor where kapture stores
device_from_world and sensor_from_rig, under the same file names. Quaternions w first, timestamps in
microseconds, numbers written with ``repr``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lsi_tools.core.io import Dataset
from lsi_tools.core.schema import column_array
from lsi_tools.export.common import intrinsics, link_image
from lsi_tools.export.kapture import device_names, record_lines, rig_lines, sensor_lines, trajectory_lines
from lsi_tools.export.rigs import rig_model


def write_lamar(ds: Dataset, out: Path, rows: np.ndarray, names: list[str], tol_m: float = 1e-6,
                tol_deg: float = 1e-4) -> list[Path]:
    """``out`` is the session folder ``DEST/sessions/<group>``."""
    m = rig_model(ds, rows, intrinsics(ds, rows, "lamar", need_params=True), tol_m, tol_deg)
    sensors, rig_ids, real = device_names(m)
    out.mkdir(parents=True, exist_ok=True)
    files = {
        "sensors.txt": "# sensor_id, name, sensor_type, [sensor_params]+\n" + sensor_lines(m, sensors),
        "rigs.txt": "# rig_id, sensor_id, qw, qx, qy, qz, tx, ty, tz\n"
                    + rig_lines(m, sensors, rig_ids, real, rig_from_sensor=True),
        "trajectories.txt": "# timestamp, device_id, qw, qx, qy, qz, tx, ty, tz\n"
                            + trajectory_lines(m, sensors, rig_ids, world_from_device=True),
        "images.txt": "# timestamp, sensor_id, image_path\n" + record_lines(m, sensors, [names[r] for r in rows]),
    }
    for name, text in files.items():
        (out / name).write_text(text)
    paths = column_array(ds.frames, "image_path")
    for r in rows:
        link_image(ds, paths[r], out / "raw_data" / names[r])
    return [out / name for name in files]
