"""Write a dataset folder back out in other tools' pose formats.

``posenet``: per scene, ``DEST/<scene>/dataset_<split>.txt`` in the Cambridge Landmarks layout (3 header
lines, then ``IMAGE X Y Z W P Q R`` with X Y Z the camera centre and W P Q R the camera_from_world
quaternion, w first). Splits come from a named split of the dataset or else from ``source_split``; rows with
neither go to ``dataset_unassigned.txt``. Numbers are written with ``repr`` (the shortest text that reads
back as the same float), so a converted Cambridge scene exported again reproduces its numbers; only the
quaternion may differ: it was normalised on import (faulty lines) and its sign made canonical (w >= 0).

``tum``: per scene and sequence, ``DEST/<scene>/<sequence>.txt`` (``.<split>.txt`` with ``split``) in the
TUM RGB-D trajectory format ``timestamp tx ty tz qx qy qz qw`` of world_from_cam (w LAST). Rows without a
timestamp get their index within the file as the time, which a comment line says.

The whole DEST is written to a temporary sibling and renamed into place; nothing is replaced unless
``overwrite``.
"""

from __future__ import annotations

import os
import shutil
import uuid
from pathlib import Path

import numpy as np

from lsi_tools.errors import LsiError, OutputExistsError
from lsi_tools.io import Dataset, read_split
from lsi_tools.schema import column_array, pose_arrays

FORMATS = ("posenet", "tum")
POSENET_HEADER = "Visual Landmark Dataset V1\nImageFile, Camera Position [X Y Z W P Q R]\n\n"
# What a frame's image file is called in its source when the dataset carries no image_path.
IMAGE_SUFFIX = {"cambridge": ".png", "7scenes": ".color.png"}


def _safe_name(name: str, what: str) -> str:
    if not name or name in (".", "..") or "/" in name or "\\" in name:
        raise LsiError(f"cannot export: {what} {name!r} is not usable as a file or folder name")
    return name


def _groups(ds: Dataset, split: str | None) -> np.ndarray:
    """Per row, the split it is exported under (None where there is none)."""
    ids = column_array(ds.frames, "image_id")
    if split is None:
        return column_array(ds.frames, "source_split")
    table, _ = read_split(ds.root, split)
    lookup = dict(zip(table.column("image_id").to_pylist(), table.column("split").to_pylist(), strict=True))
    return np.array([lookup.get(i) for i in ids], dtype=object)


def _source_names(ds: Dataset) -> list[str]:
    """Each row's image name relative to its scene folder, as the source lists it."""
    f = ds.frames
    scene, ids = column_array(f, "scene"), column_array(f, "image_id")
    paths, dataset = column_array(f, "image_path"), column_array(f, "dataset")
    out = []
    for s, i, p, d in zip(scene, ids, paths, dataset, strict=True):
        if p is not None and p.startswith(f"images/{s}/"):
            out.append(p[len(f"images/{s}/"):])
        else:
            stem = i[len(s) + 1:] if i.startswith(f"{s}/") else i
            out.append(stem + IMAGE_SUFFIX.get(d, ".png"))
    return out


def _posenet(ds: Dataset, tmp: Path, split: str | None) -> list[Path]:
    q, t = pose_arrays(ds.frames)
    q_cfw = q * np.array([1.0, -1.0, -1.0, -1.0])  # camera_from_world = conjugate of world_from_cam
    scene, groups, names = column_array(ds.frames, "scene"), _groups(ds, split), _source_names(ds)
    written = []
    for sc in dict.fromkeys(scene):
        for g in dict.fromkeys(groups[scene == sc]):
            rows = np.flatnonzero((scene == sc) & (groups == g))
            body = "".join(f"{names[r]} " + " ".join(repr(float(v)) for v in (*t[r], *q_cfw[r])) + "\n"
                           for r in rows)
            rel = Path(_safe_name(sc, "scene")) / f"dataset_{_safe_name(g or 'unassigned', 'split')}.txt"
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            (tmp / rel).write_text(POSENET_HEADER + body)
            written.append(rel)
    return written


def _tum(ds: Dataset, tmp: Path, split: str | None) -> list[Path]:
    q, t = pose_arrays(ds.frames)
    f = ds.frames
    scene, seq = column_array(f, "scene"), column_array(f, "sequence")
    stamps = f.column("timestamp_us").to_numpy(zero_copy_only=False)
    groups = _groups(ds, split) if split is not None else np.full(f.num_rows, None, dtype=object)
    written = []
    keys = dict.fromkeys(zip(scene, seq, groups, strict=True))
    for sc, sq, g in keys:
        rows = np.flatnonzero((scene == sc) & (seq == sq) & (groups == g))
        st = stamps[rows].astype(float)
        head = "# timestamp tx ty tz qx qy qz qw (world_from_cam)\n"
        if np.isnan(st).any():
            st = np.arange(len(rows), dtype=float)
            head += "# the source has no timestamps: the time is the frame's index\n"
        else:
            st = st / 1e6
        lines = [" ".join(repr(float(v)) for v in (s, *t[r], *q[r, 1:], q[r, 0])) for s, r in zip(st, rows,
                                                                                                  strict=True)]
        name = _safe_name(sq or "sequence", "sequence") + (f".{_safe_name(g, 'split')}" if g else "") + ".txt"
        rel = Path(_safe_name(sc, "scene")) / name
        (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp / rel).write_text(head + "\n".join(lines) + "\n")
        written.append(rel)
    return written


def export_dataset(ds: Dataset, fmt: str, dest: str | Path, split: str | None = None,
                   overwrite: bool = False) -> list[Path]:
    """Write ``ds`` in format ``fmt`` under ``dest``; returns the files written (their final paths)."""
    if fmt not in FORMATS:
        raise LsiError(f"unknown export format {fmt!r} (expected one of {', '.join(FORMATS)})")
    dest = Path(dest)
    if (dest.exists() or dest.is_symlink()) and not overwrite:
        raise OutputExistsError(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.parent / f".{dest.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    try:
        rels = _posenet(ds, tmp, split) if fmt == "posenet" else _tum(ds, tmp, split)
        if dest.exists() or dest.is_symlink():
            trash = dest.parent / f".{dest.name}.old-{uuid.uuid4().hex[:8]}"
            os.replace(dest, trash)
            os.replace(tmp, dest)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.replace(tmp, dest)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return [dest / r for r in rels]
