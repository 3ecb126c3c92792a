"""What the export formats share: the split group of each row, image names as the source has them, safe names
under DEST, intrinsics a format can describe, and image links."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from lsi_tools.core.checked import open_split
from lsi_tools.core.checks import path_escapes
from lsi_tools.core.errors import LsiError
from lsi_tools.core.io import Dataset
from lsi_tools.core.schema import column_array

# What a frame's image file is called in its source when the dataset carries no image_path.
IMAGE_SUFFIX = {"cambridge": ".png", "7scenes": ".color.png", "navvis-indoor": ".jpg"}


def safe_name(name: str, what: str) -> str:
    if not name or name in (".", "..") or "/" in name or "\\" in name:
        raise LsiError(f"cannot export: {what} {name!r} is not usable as a file or folder name")
    return name


def split_groups(ds: Dataset, split: str | None) -> np.ndarray:
    """Per row, the split it is exported under (None where there is none)."""
    ids = column_array(ds.frames, "image_id")
    if split is None:
        return column_array(ds.frames, "source_split")
    table, _ = open_split(ds, split)
    lookup = dict(zip(table.column("image_id").to_pylist(), table.column("split").to_pylist(), strict=True))
    return np.array([lookup.get(i) for i in ids], dtype=object)


def source_names(ds: Dataset) -> list[str]:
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


def safe_relative(name: str) -> str:
    """Image names become paths under DEST: never absolute, never climbing out."""
    if path_escapes(name):
        raise LsiError(f"cannot export: image name {name!r} would leave the export folder")
    return name


def num(v: float) -> str:
    return repr(float(v))


def intrinsics(ds: Dataset, rows: np.ndarray, fmt: str, need_params: bool) -> list[tuple]:
    """(model, width, height, params tuple) per row; refuses rows the format cannot describe."""
    f = ds.frames
    model, w, h, params = (f.column(c).to_pylist() for c in ("camera_model", "width", "height", "params"))
    out = []
    for r in rows:
        if w[r] is None or h[r] is None or (need_params and (model[r] is None or params[r] is None)):
            what = "camera model, parameters and image size" if need_params else "image size"
            ids = column_array(f, "image_id")
            raise LsiError(f"cannot export to {fmt}: image {ids[r]!r} has no {what} (this dataset's source "
                           "publishes none); export posenet or tum instead")
        out.append((model[r] or "UNKNOWN_CAMERA", int(w[r]), int(h[r]), tuple(params[r] or ())))
    return out


def link_image(ds: Dataset, rel: str | None, dest: Path) -> None:
    """Link the dataset's image (following its own link) to dest, when the dataset has it."""
    if rel is None:
        return
    src = (ds.root / rel).resolve()
    if src.is_file():
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.symlink(src, dest)


def export_names(ds: Dataset) -> list[str]:
    """Image names under DEST: ``source_names``, prefixed by the scene when the dataset has several (two
    Cambridge scenes both have ``seq1/frame00001.png``); refuses names that would leave DEST or repeat."""
    names = source_names(ds)
    scene = column_array(ds.frames, "scene")
    if len(set(scene)) > 1:
        names = [f"{s}/{n}" for s, n in zip(scene, names, strict=True)]
    names = [safe_relative(n) for n in names]
    if len(set(names)) < len(names):
        seen: set[str] = set()
        dup = next(n for n in names if n in seen or seen.add(n))  # type: ignore[func-returns-value]
        raise LsiError(f"cannot export: two images would both be called {dup!r}")
    return names
