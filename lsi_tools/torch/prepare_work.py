"""The per-image work of ``lsi prepare``, shared by its engines: where cached files live, the jobs of a
block of frame rows, and the function that renders one cached PNG (see ``prepare`` for the layout)."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa

from lsi_tools.core.atomic import atomic_file
from lsi_tools.core.checks import path_escapes
from lsi_tools.core.errors import LsiError, SourceLayoutError
from lsi_tools.core.io import FRAMES

CACHE = "cache"
# the frame columns the per-image work reads (the Ray engine reads only these)
WORK_COLUMNS = ["image_id", "image_path", "upright_quarter_turns", "width", "height", "camera_model", "params"]


def cache_dir(root: str | Path, size: int, undistorted: bool = False) -> Path:
    return Path(root) / CACHE / (f"images-{int(size)}" + ("-undistorted" if undistorted else ""))


def cached_path(root: str | Path, size: int, image_path: str, undistorted: bool = False) -> Path:
    """Where the cached copy of ``image_path`` (relative to the dataset folder) lives."""
    return cache_dir(root, size, undistorted) / f"{image_path}.png"


def relative_inside(rel: str, where: Path, image_id: str) -> str:
    """``rel`` normalised, or a SourceLayoutError if it is absolute or climbs out of the dataset folder.

    The check is lexical on purpose: with ``--images link`` the files are symlinks that point outside
    the folder by design; only the *name* in frames.parquet must stay inside.
    """
    norm = os.path.normpath(rel)
    if path_escapes(rel):
        raise SourceLayoutError(where, image_id, "an image_path inside the dataset folder", repr(rel))
    return norm


# One image's work: (source, destination, size, quarter turns, stored (w, h) or None, (model, params) or None)
Job = tuple[Path, Path, int, int, "tuple[int, int] | None", "tuple[str, tuple[float, ...]] | None"]


def render(src: Path, size: int, turns: int, wh: tuple[int, int] | None,
           camera: tuple[str, tuple[float, ...]] | None) -> bytes:
    """The cached PNG's bytes: reduced decode, [undistortion,] upright rotation, exact resize."""
    from lsi_tools.torch.decode import load_upright, read_rgb, reduction_factor, resize_short, upright
    from lsi_tools.torch.undistort import undistort

    if camera is None:
        img = load_upright(src, size, turns, wh)
    else:
        w, h = wh if wh is not None else (0, 0)  # the checks make sure a camera comes with its size
        f = reduction_factor(w, h, size)
        img = read_rgb(src, size, wh)
        if abs(img.shape[1] - w / f) >= 1 or abs(img.shape[0] - h / f) >= 1:
            raise SourceLayoutError(src, None, f"a {w}x{h} image (as frames.parquet says)",
                                    f"{img.shape[1] * f}x{img.shape[0] * f}")
        img = resize_short(upright(undistort(img, camera[0], camera[1], f), turns), size)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise LsiError(f"{src}: OpenCV could not encode the cached PNG")
    return bytes(buf.tobytes())


def write_one(job: Job) -> bool:
    """Write one cached image unless it is there already; True if written."""
    src, dest, size, turns, wh, camera = job
    if dest.is_file():
        return False
    data = render(src, size, turns, wh, camera)
    with atomic_file(dest) as tmp:
        tmp.write_bytes(data)
    return True


def jobs_of(root: Path, frames: pa.Table, size: int, undistort: bool) -> list[Job]:
    """The jobs of the rows of ``frames`` (WORK_COLUMNS) that have an image; paths checked (SourceLayoutError)."""
    paths = frames.column("image_path").to_pylist()
    ids = frames.column("image_id").to_pylist()
    turns = np.nan_to_num(np.asarray(frames.column("upright_quarter_turns").to_numpy(zero_copy_only=False),
                                     float), nan=0).astype(int)
    w = np.asarray(frames.column("width").to_numpy(zero_copy_only=False), float)
    h = np.asarray(frames.column("height").to_numpy(zero_copy_only=False), float)
    models = frames.column("camera_model").to_pylist() if undistort else None
    params = frames.column("params").to_pylist() if undistort else None
    jobs: list[Job] = []
    for i, p in enumerate(paths):
        if p is None:
            continue
        rel = relative_inside(p, root / FRAMES, ids[i])
        wh = (int(w[i]), int(h[i])) if np.isfinite(w[i]) and np.isfinite(h[i]) else None
        cam = (models[i], tuple(params[i])) if models is not None and params is not None else None
        jobs.append((root / rel, cached_path(root, size, rel, undistort), size, int(turns[i]), wh, cam))
    return jobs
