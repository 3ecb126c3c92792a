"""``lsi prepare``: a cache of upright, downscaled images, so training never decodes 16-megapixel files.

Layout: ``OUT/cache/images-<size>/<image_path>.png``, one lossless PNG per frame image, already turned
upright and scaled so the shorter side is ``size``, plus ``cache.json`` (size, count, what it holds). Each
file is written to a temporary name and renamed, so an interrupted run leaves only whole files and the
next run skips them (resumable). OpenCV releases the GIL while decoding, so threads give real parallelism.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from lsi_tools.core.atomic import atomic_file
from lsi_tools.core.checked import open_dataset
from lsi_tools.core.checks import path_escapes
from lsi_tools.core.errors import LsiError, SourceLayoutError
from lsi_tools.core.io import FRAMES

CACHE = "cache"
INDEX = "cache.json"


def cache_dir(root: str | Path, size: int) -> Path:
    return Path(root) / CACHE / f"images-{int(size)}"


def cached_path(root: str | Path, size: int, image_path: str) -> Path:
    """Where the cached copy of ``image_path`` (relative to the dataset folder) lives."""
    return cache_dir(root, size) / f"{image_path}.png"


def relative_inside(rel: str, where: Path, image_id: str) -> str:
    """``rel`` normalised, or a SourceLayoutError if it is absolute or climbs out of the dataset folder.

    The check is lexical on purpose: with ``--images link`` the files are symlinks that point outside
    the folder by design; only the *name* in frames.parquet must stay inside.
    """
    norm = os.path.normpath(rel)
    if path_escapes(rel):
        raise SourceLayoutError(where, image_id, "an image_path inside the dataset folder", repr(rel))
    return norm


@dataclass(frozen=True)
class PrepareResult:
    directory: Path
    written: int
    skipped: int
    total: int


def _write_one(src: Path, dest: Path, size: int, turns: int, wh: tuple[int, int] | None) -> bool:
    from lsi_tools.torch.decode import load_upright

    if dest.is_file():
        return False
    img = load_upright(src, size, turns, wh)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise LsiError(f"{src}: OpenCV could not encode the cached PNG")
    with atomic_file(dest) as tmp:
        tmp.write_bytes(buf.tobytes())
    return True


def prepare(root: str | Path, size: int = 256, workers: int | None = None,
            on_done: Callable[[int], None] | None = None) -> PrepareResult:
    """Cache every frame image of the dataset at ``root`` (see the module doc). Returns the counts."""
    if size < 1:
        raise LsiError(f"--size must be positive, got {size}")
    root = Path(root)
    frames = open_dataset(root).frames
    paths = frames.column("image_path").to_pylist()
    ids = frames.column("image_id").to_pylist()
    if all(p is None for p in paths):
        raise LsiError(f"{root / FRAMES}: no frame has an image_path (a poses-only dataset): nothing to prepare")
    turns = np.nan_to_num(np.asarray(frames.column("upright_quarter_turns").to_numpy(zero_copy_only=False),
                                     float), nan=0).astype(int)
    w = np.asarray(frames.column("width").to_numpy(zero_copy_only=False), float)
    h = np.asarray(frames.column("height").to_numpy(zero_copy_only=False), float)
    jobs = []
    for i, p in enumerate(paths):
        if p is None:
            continue
        rel = relative_inside(p, root / FRAMES, ids[i])
        wh = (int(w[i]), int(h[i])) if np.isfinite(w[i]) and np.isfinite(h[i]) else None
        jobs.append((root / rel, cached_path(root, size, rel), size, int(turns[i]), wh))
    out = cache_dir(root, size)
    out.mkdir(parents=True, exist_ok=True)
    written = 0
    n_workers = max(1, workers if workers is not None else (os.cpu_count() or 1))
    with ThreadPoolExecutor(n_workers) as pool:
        for did in pool.map(lambda job: _write_one(*job), jobs):
            written += int(did)
            if on_done is not None:
                on_done(1)
    index = {"size": size, "upright": True, "format": "png", "count": len(jobs),
             "doc": "upright images, shorter side = size; written by lsi prepare"}
    (out / INDEX).write_text(json.dumps(index, indent=2) + "\n")
    return PrepareResult(out, written, len(jobs) - written, len(jobs))


__all__ = ["PrepareResult", "cache_dir", "cached_path", "prepare", "relative_inside"]
