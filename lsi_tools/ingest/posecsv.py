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
from lsi_tools.core.geometry import invert, quat_canonical
from lsi_tools.ingest.base import FrameChunk, option
from lsi_tools.ingest.kit import SourceRoot, base_manifest, image_sizes, sha256_file, unit_quaternions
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
        if not path.is_file():
            raise SourceLayoutError(path, None, "a CSV file of image poses", "no such file")
        names, hline, data = header_fields(path, path.read_bytes(), ",")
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
        if not np.isfinite(t).all():
            raise SourceLayoutError(path, locate(int(np.flatnonzero(~np.isfinite(t).all(1))[0]))[1],
                                    "a finite position", "NaN or infinity")
        if self.rotation == "cam_from_world":  # world_from_cam is its inverse; a centre stays a centre
            q, t_inv = invert(q, t)
            t = t if pos == CENTRE else t_inv
        # (the translation of world_from_cam is the camera centre: nothing to do for world_from_cam)
        root = SourceRoot(path.parent)
        rel = root.clean(cols["image"], locate)
        root.refuse_duplicates(rel, locate)
        exists = root.find(rel, locate)
        sources = root.sources(rel, exists)
        n = len(rel)
        stems = [r.rsplit(".", 1)[0] for r in rel.tolist()]
        widths, heights = image_sizes(sources)
        ids = [f"{self.scene}/{s}" for s in stems]
        self._state.update(files={path.name: sha256_file(path)}, missing=n - int(exists.sum()), n=n)
        columns: dict[str, Any] = {
            "image_id": ids, "dataset": ["csv"] * n, "scene": [self.scene] * n, "location_id": ids,
            "sequence": cols["sequence"] if "sequence" in cols else [r.rpartition("/")[0] for r in rel.tolist()],
            "camera_id": cols["camera"] if "camera" in cols else ["cam0"] * n,
            "world_from_cam_q": quat_canonical(q), "world_from_cam_t": t, "is_ceiling": np.zeros(n, bool),
            "width": widths, "height": heights,
            "image_path": [f"images/{r}" if e else None for r, e in zip(rel.tolist(), exists, strict=True)],
        }
        if "split" in cols:
            columns["source_split"] = cols["split"]
        yield FrameChunk(columns, sources)

    def manifest(self) -> dict[str, Any]:
        s = self._state
        notes = [f"{s['missing']} of {s['n']} images missing (poses kept)"] if s["missing"] else []
        return base_manifest(f"csv/{self.scene}", "csv", f"pose CSV ({self.rotation})", Path(self.src).parent,
                             s["files"], licence="as provided by the data's owner (not stated in the CSV)",
                             world_frame=("csv-world", f"the frame the poses of {Path(self.src).name} are given in"),
                             notes=notes)
