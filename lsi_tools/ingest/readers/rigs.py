"""Rig calibration: which reader reads a file, by format name or by content. The readers: the project's rig
file, Kalibr ``camchain.yaml`` and COLMAP ``rig_config.json``.

Every reader returns a ``Rig`` whose cameras carry ``rig_from_cam`` (rotation w, x, y, z and the camera
centre in the rig frame, metres), COLMAP model name and parameters where the source has them, and the
camera's time offset (``t_trajectory = t_image + time_offset_ms / 1000``).

One module per format: ``rig_lsi`` (the project's rig file, see converters/rig.md), ``rig_kalibr``
(``camchain.yaml``), ``rig_colmap`` (``rig_config.json``), ``rig_kapture`` (kapture ``rigs.txt``, found by its
'# kapture format' first line); ``rig_model`` holds the ``Rig`` they return.

A rotation is accepted when it is within rounding of a rotation (quaternion |norm - 1| <= 1e-3, matrix
entries within 1e-3 of the nearest rotation, det > 0) and is then made exact; anything else is refused with
the file and line.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.ingest.readers.lined import line_of, load_lined
from lsi_tools.ingest.readers.rig_colmap import read_colmap_rig
from lsi_tools.ingest.readers.rig_kalibr import read_kalibr_rig
from lsi_tools.ingest.readers.rig_kapture import is_kapture_file, read_kapture_rig
from lsi_tools.ingest.readers.rig_lsi import read_lsi_rig
from lsi_tools.ingest.readers.rig_model import Rig, RigCamera

__all__ = ["RIG_FORMATS", "Rig", "RigCamera", "detect_rig_format", "read_rig"]

RIG_FORMATS = ("lsi", "kalibr", "colmap", "kapture")


def read_rig(path: Path, fmt: str = "auto", rig_frame: str = "auto") -> Rig:
    """Read a rig file in ``fmt`` (lsi, kalibr, colmap) or detect the format from its content."""
    path = Path(path)
    if not path.is_file():
        raise SourceLayoutError(path, None, "a rig calibration file", "no such file")
    if fmt == "kapture" or (fmt == "auto" and path.suffix == ".txt" and is_kapture_file(path)):
        return read_kapture_rig(path, rig_frame)
    doc = load_lined(path)
    if fmt == "auto":
        fmt = detect_rig_format(path, doc)
    if fmt == "lsi":
        return read_lsi_rig(path, doc)
    if fmt == "kalibr":
        return read_kalibr_rig(path, doc, rig_frame)
    if fmt == "colmap":
        return read_colmap_rig(path, doc)
    raise SourceLayoutError(path, None, f"a rig format among {', '.join(RIG_FORMATS)}", fmt)


def detect_rig_format(path: Path, doc: Any) -> str:
    if isinstance(doc, dict) and "lsi_rig" in doc:
        return "lsi"
    if isinstance(doc, dict) and any(re.fullmatch(r"cam\d+", str(k)) for k in doc):
        return "kalibr"
    if isinstance(doc, list) and doc and isinstance(doc[0], dict) and "cameras" in doc[0]:
        return "colmap"
    raise SourceLayoutError(path, line_of(doc), "an lsi rig file (lsi_rig: 1), a Kalibr camchain (cam0: ...) or a "
                            "COLMAP rig_config.json (a list of {cameras: [...]})", type(doc).__name__)
