"""Write a dataset folder back out in other tools' pose formats.

``posenet``: per scene, ``DEST/<scene>/dataset_<split>.txt`` in the Cambridge Landmarks layout (3 header
lines, then ``IMAGE X Y Z W P Q R`` with X Y Z the camera centre and W P Q R the camera_from_world
quaternion, w first). Splits come from a named split of the dataset or else from ``source_split``; rows with
neither go to ``dataset_unassigned.txt``. Numbers are written with ``repr`` (the shortest text that reads
back as the same float), so a converted Cambridge scene exported again reproduces its numbers; only the
quaternion may differ: it was normalised on import (faulty lines) and its sign made canonical (w >= 0).

``tum``: one trajectory per scene, sequence and camera, ``DEST/<scene>/<sequence>[.<camera>][.<split>].txt``
(the camera part only when the sequence has several cameras: a trajectory tool reading all six cameras of a
rig from one file would see one sensor jumping between them), in the TUM RGB-D format ``timestamp tx ty tz
qx qy qz qw`` of world_from_cam (w LAST), sorted by time. Beside each, ``<same name>.ids.txt`` lists the
image_id of every line in the same order. Rows without a timestamp get their index within the file as the
time, which a comment line says.

Image names in posenet files: the image's path under ``images/<scene>/`` when the dataset has images, else
the path the source uses (Cambridge ``.png``, 7-Scenes ``.color.png``, NavVis ``<scan>/<id>.jpg``), else the
image_id unchanged (no extension is invented).

``colmap`` and ``kapture``: see ``lsi_tools.export_sfm`` (one model per split group under ``DEST/<group>/``).

The whole DEST is written to a temporary sibling and renamed into place; nothing is replaced unless
``overwrite``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from lsi_tools.errors import LsiError
from lsi_tools.io import Dataset, atomic_dir, read_split
from lsi_tools.schema import column_array, pose_arrays

FORMATS = ("posenet", "tum", "colmap", "kapture")
POSENET_HEADER = "Visual Landmark Dataset V1\nImageFile, Camera Position [X Y Z W P Q R]\n\n"
# What a frame's image file is called in its source when the dataset carries no image_path.
IMAGE_SUFFIX = {"cambridge": ".png", "7scenes": ".color.png", "navvis-indoor": ".jpg"}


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
        if p is not None:
            out.append(p[len(f"images/{s}/"):] if p.startswith(f"images/{s}/") else p)
        else:
            stem = i[len(s) + 1:] if i.startswith(f"{s}/") else i
            out.append(stem + IMAGE_SUFFIX.get(d, ""))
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
    scene, seq, cam = column_array(f, "scene"), column_array(f, "sequence"), column_array(f, "camera_id")
    ids = column_array(f, "image_id")
    stamps = f.column("timestamp_us").to_numpy(zero_copy_only=False)
    groups = _groups(ds, split) if split is not None else np.full(f.num_rows, None, dtype=object)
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
        name = _safe_name(sq or "sequence", "sequence")
        if n_cams[(sc, sq)] > 1:
            name += "." + _safe_name(c, "camera")
        if g:
            name += "." + _safe_name(g, "split")
        rel = Path(_safe_name(sc, "scene")) / f"{name}.txt"
        (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp / rel).write_text(head + "\n".join(lines) + "\n")
        (tmp / rel.with_suffix(".ids.txt")).write_text("".join(f"{ids[r]}\n" for r in rows))
        written += [rel, rel.with_suffix(".ids.txt")]
    return written


def _safe_relative(name: str) -> str:
    """Image names become paths under DEST: never absolute, never climbing out."""
    norm = os.path.normpath(name)
    if os.path.isabs(name) or norm == ".." or norm.startswith(".." + os.sep):
        raise LsiError(f"cannot export: image name {name!r} would leave the export folder")
    return name


def _sfm(ds: Dataset, tmp: Path, split: str | None, fmt: str) -> list[Path]:
    from lsi_tools.export_sfm import write_colmap, write_kapture

    writer = write_colmap if fmt == "colmap" else write_kapture
    groups, names = _groups(ds, split), [_safe_relative(n) for n in _source_names(ds)]
    none_named = all(g is None for g in groups)
    written: list[Path] = []
    for g in dict.fromkeys(groups):
        rows = np.flatnonzero(groups == g)
        label = "all" if none_named else (g or "unassigned")
        written += [p.relative_to(tmp) for p in writer(ds, tmp / _safe_name(label, "split"), rows, names)]
    return written


def export_dataset(ds: Dataset, fmt: str, dest: str | Path, split: str | None = None,
                   overwrite: bool = False) -> list[Path]:
    """Write ``ds`` in format ``fmt`` under ``dest``; returns the files written (their final paths)."""
    if fmt not in FORMATS:
        raise LsiError(f"unknown export format {fmt!r} (expected one of {', '.join(FORMATS)})")
    dest = Path(dest)
    with atomic_dir(dest, overwrite) as tmp:
        if fmt == "posenet":
            rels = _posenet(ds, tmp, split)
        elif fmt == "tum":
            rels = _tum(ds, tmp, split)
        else:
            rels = _sfm(ds, tmp, split, fmt)
    return [dest / r for r in rels]
