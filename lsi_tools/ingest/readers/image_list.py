"""Timestamped image lists of a rig capture.

- ``timestamp_s camera_id path`` per line (path = the rest of the line, relative to the list's folder);
- EuRoC ``cam*/data.csv`` rows ``t_ns,filename``; the image is ``cam*/data/filename`` and the camera id
  is the ``cam*`` folder name. Pass one data.csv or the folder holding the cam* folders.

Timestamps are exact int64 nanoseconds of the image clock.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.ingest.readers.rig_kapture import read_kapture_records
from lsi_tools.ingest.readers.text import read_text
from lsi_tools.ingest.readers.text_table import read_table, row_line


@dataclass(frozen=True)
class ImageList:
    times_ns: np.ndarray    # (M,) int64, image clock, nanoseconds
    camera: np.ndarray      # (M,) camera ids (object array of str)
    rel_path: np.ndarray    # (M,) paths relative to ``root`` (object array of str)
    root: Path
    files: tuple[Path, ...]  # the list file(s)
    file_index: np.ndarray  # (M,) which of ``files`` each row came from
    row: np.ndarray         # (M,) data-row index inside that file (``line_of`` turns it into a line)

    @property
    def times_s(self) -> np.ndarray:
        return self.times_ns / 1e9

    def line_of(self, i: int) -> tuple[Path, int]:
        path = self.files[int(self.file_index[i])]
        return path, row_line(read_text(path, "an image list file"), int(self.row[i]))


def read_image_list(path: Path) -> ImageList:
    """``timestamp_s camera_id path`` lines, an EuRoC ``cam*/data.csv``, or a folder of ``cam*/data.csv``."""
    path = Path(path)
    if path.is_dir():
        files = sorted(path.glob("cam*/data.csv"))
        if not files:
            raise SourceLayoutError(path, None, "an image list file or a folder with cam*/data.csv", "neither")
        return _read_euroc_lists(path, tuple(files))
    if path.name == "records_camera.txt":  # kapture: timestamps in us, paths under records_data/ (its own reader)
        t, cam, rel, root = read_kapture_records(path)
        return ImageList(t, cam, rel, root, (path,), np.zeros(len(t), np.int32), np.arange(len(t)))
    if path.name == "data.csv":
        return _read_euroc_lists(path.parent.parent, (path,))
    data = read_text(path, "an image list file")
    t, cam, rel = read_table(path, data, "tsr", " ", "'timestamp_s camera_id path'")
    n = len(t)
    return ImageList(t, cam, rel, path.parent, (path,), np.zeros(n, np.int32), np.arange(n))


def _read_euroc_lists(root: Path, files: tuple[Path, ...]) -> ImageList:
    ts, cams, rels, fidx, rows = [], [], [], [], []
    for k, f in enumerate(files):
        ns, name = read_table(f, read_text(f, "an EuRoC data.csv"), "is", ",", "'t_ns,filename' (EuRoC data.csv)")
        cam = f.parent.name
        ts.append(ns)
        cams.append(np.full(len(ns), cam, dtype=object))
        rels.append(np.array([f"{cam}/data/{x}" for x in name.tolist()], dtype=object))
        fidx.append(np.full(len(ns), k, np.int32))
        rows.append(np.arange(len(ns)))
    return ImageList(np.concatenate(ts), np.concatenate(cams), np.concatenate(rels), root, files,
                     np.concatenate(fidx), np.concatenate(rows))
