"""A CSV of image poses -> lsi_tools frames (``lsi convert csv``); also the template for a new converter.

Source layout: one comma-separated file; its first line names the columns (any order, spaces allowed)::

    image, qw, qx, qy, qz, cx, cy, cz          # cx cy cz: the camera centre in the world frame
    seq1/frame001.png, 1, 0, 0, 0, 0.5, 2.0, 1.6

``image`` is the image path relative to the CSV's folder; ``qw qx qy qz`` is the rotation named by the
required ``--rotation`` (``world_from_cam`` or ``cam_from_world``: a file cannot say which, so the user must);
the position is either ``cx cy cz`` (the camera centre) or ``tx ty tz`` (the translation of the transform
``--rotation`` names). Optional columns: ``camera`` (default ``cam0``), ``sequence`` (default: the image's
folder), ``split`` (the source's own split). Lines starting with ``#`` are comments. Each image is its own
capture location (a single-camera format); nothing is geo-referenced.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.core.geometry import invert
from lsi_tools.ingest.base import FrameChunk, option
from lsi_tools.ingest.kit import (
    base_manifest,
    find_images,
    refuse_non_finite,
    sha256_bytes,
    single_camera_columns,
    unit_quaternions,
)
from lsi_tools.ingest.readers.text import read_text
from lsi_tools.ingest.readers.text_table import header_fields, read_table, row_line

QUAT = ("qw", "qx", "qy", "qz")
CENTRE, TRANSLATION = ("cx", "cy", "cz"), ("tx", "ty", "tz")
OPTIONAL = ("camera", "sequence", "split")


@dataclass(frozen=True)
class PoseCsv:
    """Converter of a CSV of image poses with a header naming its columns."""

    src: Path = option("the CSV file (its first line names the columns)", positional=True)
    rotation: str = option("what qw qx qy qz hold: world_from_cam or cam_from_world (required: a file cannot "
                           "say which)", choices=("world_from_cam", "cam_from_world"), type=str)
    scene: str = option("scene name written to every frame", default="csv")
    _state: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def frames(self) -> Iterator[FrameChunk]:
        path = Path(self.src)
        raw = read_text(path, "a CSV file of image poses")
        names, hline, data = header_fields(path, raw, ",")
        pos = CENTRE if set(CENTRE) <= set(names) else TRANSLATION
        need = ("image", *QUAT, *pos)
        missing = [c for c in need if c not in names]
        if missing or (set(CENTRE) <= set(names) and set(TRANSLATION) & set(names)):
            raise SourceLayoutError(path, hline, "a header naming image, qw, qx, qy, qz and either cx, cy, cz "
                                    "(camera centre) or tx, ty, tz (translation)", ", ".join(names))
        kinds = "".join("f" if n in QUAT + pos else "s" for n in names)
        cols = dict(zip(names, read_table(path, data, kinds, ",", f"{len(names)} fields: {', '.join(names)}"),
                        strict=True))

        def locate(i: int) -> tuple[Path, int]:
            return path, row_line(data, i)

        q = unit_quaternions(np.stack([cols[c] for c in QUAT], 1), locate).q
        t = np.stack([cols[c] for c in pos], 1)
        refuse_non_finite(t, locate, "position")
        if self.rotation == "cam_from_world":  # world_from_cam is its inverse; a centre stays a centre
            q, t_inv = invert(q, t)
            t = t if pos == CENTRE else t_inv
        # (the translation of world_from_cam is the camera centre: nothing to do for world_from_cam)
        images = find_images(path.parent, cols["image"], locate)
        self._state.update(files={path.name: sha256_bytes(raw)}, missing=images.missing, n=len(images.rel))
        columns = single_camera_columns("csv", self.scene, images, q, t, camera=cols.get("camera"),
                                        sequence=cols.get("sequence"))
        if "split" in cols:
            columns["source_split"] = cols["split"]
        yield FrameChunk(columns, images.sources, headers_read=True)

    def manifest(self) -> dict[str, Any]:
        s = self._state
        notes = [f"{s['missing']} of {s['n']} images missing (poses kept)"] if s["missing"] else []
        return base_manifest(f"csv/{self.scene}", "csv", f"pose CSV ({self.rotation})", Path(self.src).parent,
                             s["files"], licence="as provided by the data's owner (not stated in the CSV)",
                             world_frame=("csv-world", f"the frame the poses of {Path(self.src).name} are given in"),
                             notes=notes)
