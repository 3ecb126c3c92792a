"""``tum``: one trajectory per scene, sequence and camera, ``DEST/<scene>/<sequence>[.<camera>][.<split>].txt``
(the camera part only when the sequence has several cameras: a trajectory tool reading all six cameras of a
rig from one file would see one sensor jumping between them), in the TUM RGB-D format ``timestamp tx ty tz
qx qy qz qw`` of world_from_cam (w LAST), sorted by time. Beside each, ``<same name>.ids.txt`` lists the
image_id of every line in the same order. Rows without a timestamp get their index within the file as the
time, which a comment line says.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lsi_tools.core.io import Dataset
from lsi_tools.core.schema import column_array, pose_arrays
from lsi_tools.export.common import safe_name, split_groups


def write_tum(ds: Dataset, tmp: Path, split: str | None) -> list[Path]:
    q, t = pose_arrays(ds.frames)
    f = ds.frames
    scene, seq, cam = column_array(f, "scene"), column_array(f, "sequence"), column_array(f, "camera_id")
    ids = column_array(f, "image_id")
    stamps = f.column("timestamp_us").to_numpy(zero_copy_only=False)
    groups = split_groups(ds, split) if split is not None else np.full(f.num_rows, None, dtype=object)
    n_cams = {k: len(set(cam[(scene == k[0]) & (seq == k[1])])) for k in dict.fromkeys(zip(scene, seq, strict=True))}
    written = []
    for sc, sq, c, g in dict.fromkeys(zip(scene, seq, cam, groups, strict=True)):
        rows = np.flatnonzero((scene == sc) & (seq == sq) & (cam == c) & (groups == g))
        st = stamps[rows].astype(float)
        head = "# timestamp tx ty tz qx qy qz qw (world_from_cam)\n"
        if np.isnan(st).any():
            st = np.arange(len(rows), dtype=float)
            head += "# the source has no timestamps: the time is the frame's index\n"
        else:
            order = np.argsort(st, kind="stable")
            rows, st = rows[order], st[order] / 1e6
        lines = [" ".join(repr(float(v)) for v in (s, *t[r], *q[r, 1:], q[r, 0]))
                 for s, r in zip(st, rows, strict=True)]
        name = safe_name(sq or "sequence", "sequence")
        if n_cams[(sc, sq)] > 1:
            name += "." + safe_name(c, "camera")
        if g:
            name += "." + safe_name(g, "split")
        rel = Path(safe_name(sc, "scene")) / f"{name}.txt"
        (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp / rel).write_text(head + "\n".join(lines) + "\n")
        (tmp / rel.with_suffix(".ids.txt")).write_text("".join(f"{ids[r]}\n" for r in rows))
        written += [rel, rel.with_suffix(".ids.txt")]
    return written
