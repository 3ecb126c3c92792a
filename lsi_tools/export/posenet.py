"""``posenet``: per scene, ``DEST/<scene>/dataset_<split>.txt`` in the Cambridge Landmarks layout (3 header
lines, then ``IMAGE X Y Z W P Q R`` with X Y Z the camera centre and W P Q R the camera_from_world
quaternion, w first). Splits come from a named split of the dataset or else from ``source_split``; rows with
neither go to ``dataset_unassigned.txt``. Numbers are written with ``repr`` (the shortest text that reads
back as the same float), so a converted Cambridge scene exported again reproduces its numbers; only the
quaternion may differ: it was normalised on import (faulty lines) and its sign made canonical (w >= 0).

Image names: the image's path under ``images/<scene>/`` when the dataset has images, else the path the source
uses (Cambridge ``.png``, 7-Scenes ``.color.png``, NavVis ``<scan>/<id>.jpg``), else the image_id unchanged
(no extension is invented).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lsi_tools.core.io import Dataset
from lsi_tools.core.schema import column_array, pose_arrays
from lsi_tools.export.common import safe_name, source_names, split_groups

POSENET_HEADER = "Visual Landmark Dataset V1\nImageFile, Camera Position [X Y Z W P Q R]\n\n"


def write_posenet(ds: Dataset, tmp: Path, split: str | None) -> list[Path]:
    q, t = pose_arrays(ds.frames)
    q_cfw = q * np.array([1.0, -1.0, -1.0, -1.0])  # camera_from_world = conjugate of world_from_cam
    scene, groups, names = column_array(ds.frames, "scene"), split_groups(ds, split), source_names(ds)
    written = []
    for sc in dict.fromkeys(scene):
        for g in dict.fromkeys(groups[scene == sc]):
            rows = np.flatnonzero((scene == sc) & (groups == g))
            body = "".join(f"{names[r]} " + " ".join(repr(float(v)) for v in (*t[r], *q_cfw[r])) + "\n"
                           for r in rows)
            rel = Path(safe_name(sc, "scene")) / f"dataset_{safe_name(g or 'unassigned', 'split')}.txt"
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            (tmp / rel).write_text(POSENET_HEADER + body)
            written.append(rel)
    return written
