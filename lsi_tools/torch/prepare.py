"""``lsi prepare``: a cache of upright, downscaled images, so training never decodes 16-megapixel files.

Layout: ``OUT/cache/images-<size>/<image_path>.png``, one lossless PNG per frame image, already turned
upright and scaled so the shorter side is ``size``, plus ``cache.json`` (size, count, what it holds). Each
file is written to a temporary name and renamed, so an interrupted or failed run leaves only whole files;
the next run keeps each file that checks out (``prepare_work.cached_ok``: every PNG chunk's CRC, IEND, the
size) and renders only the others, so it is resumable and a damaged file is redone. OpenCV releases the GIL
while decoding, so threads give real parallelism.

``undistort=True`` writes ``OUT/cache/images-<size>-undistorted/`` instead: each image is first resampled to
an ideal pinhole camera (``lsi_tools.torch.undistort``), and ``intrinsics.parquet`` there records, per
image, the PINHOLE intrinsics of the undistorted image at the stored size and orientation (``image_id``,
``camera_model``, ``width``, ``height``, ``params`` = fx, fy, cx, cy), which ``PoseDataset`` hands out.

Engines: ``local`` (threads on this machine, the default) or ``ray`` (Ray Data, ``prepare_ray``). Both run the
same checks first and the same per-image function, so they write the same bytes.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from lsi_tools.core.atomic import atomic_file, writer_alive
from lsi_tools.core.checked import open_dataset
from lsi_tools.core.errors import LsiError
from lsi_tools.core.footer import open_parquet
from lsi_tools.core.inventory import TMP_NAME
from lsi_tools.core.io import FRAMES, dictionary_columns
from lsi_tools.torch.prepare_work import (
    CACHE,
    WORK_COLUMNS,
    DecodeBudget,
    cache_dir,
    cached_path,
    jobs_of,
    relative_inside,
    write_one,
)

INDEX = "cache.json"
INTRINSICS = "intrinsics.parquet"
ENGINES = ("local", "ray")


@dataclass(frozen=True)
class PrepareResult:
    directory: Path
    written: int
    skipped: int
    total: int


def check_undistortable(frames: pa.Table, where: Path) -> None:
    """Every frame with an image has intrinsics of a model ``--undistort`` knows (LsiError otherwise)."""
    from lsi_tools.torch.undistort import MODELS

    with_image = frames.filter(pc.is_valid(frames.column("image_path")))
    model = with_image.column("camera_model")
    bad = pc.invert(pc.fill_null(pc.is_in(model, value_set=pa.array(list(MODELS))), False))
    n_bad = pc.sum(bad).as_py() or 0
    if n_bad:
        rows = with_image.filter(bad)
        found = sorted({m if m is not None else "none" for m in rows.column("camera_model").to_pylist()})
        raise LsiError(f"{where}: --undistort needs intrinsics of a known model ({', '.join(MODELS)}); "
                       f"{n_bad} frame(s) have {', '.join(found)}, e.g. {rows.column('image_id')[0].as_py()!r}")


def pinhole_table(frames: pa.Table) -> pa.Table:
    """Per image with an image_path: the PINHOLE intrinsics of its undistorted image (module doc)."""
    from lsi_tools.torch.undistort import MODELS

    rows = frames.filter(pc.is_valid(frames.column("image_path")))
    n = rows.num_rows
    pin = np.empty((n, 4))
    models = rows.column("camera_model").to_numpy(zero_copy_only=False)
    params = rows.column("params").combine_chunks()
    for name, (count, nf) in MODELS.items():
        sel = np.flatnonzero(models == name)
        if not len(sel):
            continue
        p = params.take(pa.array(sel)).flatten().to_numpy(zero_copy_only=False).reshape(len(sel), count)
        pin[sel] = np.column_stack([p[:, 0], p[:, nf - 1], p[:, nf], p[:, nf + 1]])
    return pa.table({"image_id": rows.column("image_id"), "camera_model": pa.array(["PINHOLE"] * n),
                     "width": rows.column("width"), "height": rows.column("height"),
                     "params": pa.FixedSizeListArray.from_arrays(pa.array(pin.ravel(), pa.float64()), 4)})


def prepare(root: str | Path, size: int = 256, workers: int | None = None,
            on_done: Callable[[int], None] | None = None, *, undistort: bool = False, engine: str = "local",
            ray_address: str | None = None) -> PrepareResult:
    """Cache every frame image of the dataset at ``root`` (see the module doc). Returns the counts.

    ``engine="ray"`` needs the [ray] extra (checked first, before anything is read); it joins the cluster at
    ``ray_address`` or ``RAY_ADDRESS`` if given, else starts a local Ray with ``workers`` CPUs for the run.
    """
    if engine not in ENGINES:
        raise LsiError(f"unknown engine {engine!r} (expected one of {', '.join(ENGINES)})")
    if engine == "ray":
        from lsi_tools.torch.prepare_ray import require_ray

        require_ray()
    if size < 1:
        raise LsiError(f"--size must be positive, got {size}")
    root = Path(root)
    frames = open_dataset(root).frames
    if frames.column("image_path").null_count == frames.num_rows:
        raise LsiError(f"{root / FRAMES}: no frame has an image_path (a poses-only dataset): nothing to prepare")
    if undistort:
        check_undistortable(frames, root / FRAMES)
    jobs = jobs_of(root, frames.select(WORK_COLUMNS), size, undistort)  # every path checked before any work
    out = cache_dir(root, size, undistort)
    out.mkdir(parents=True, exist_ok=True)
    remove_dead_temporaries(out)  # a run killed with -9 leaves its half-written temporaries behind
    n_workers = max(1, workers if workers is not None else (os.cpu_count() or 1))
    if engine == "ray":
        from lsi_tools.torch.prepare_ray import prepare_with_ray

        del jobs  # the workers make their own from the rows Ray Data reads
        written = prepare_with_ray(root, size, undistort, ray_address, workers, frames.num_rows, on_done)
    else:
        written = _run_local(jobs, n_workers, on_done)
    total = frames.num_rows - frames.column("image_path").null_count
    _write_index(out, frames, size, total, undistort)
    return PrepareResult(out, written, total - written, total)


def _run_local(jobs: list[Any], n_workers: int, on_done: Callable[[int], None] | None) -> int:
    """The jobs on ``n_workers`` threads sharing one DecodeBudget; on the first failure the jobs not started
    are dropped (the files written so far are whole, and a rerun keeps them)."""
    budget = DecodeBudget()
    written = 0
    pool = ThreadPoolExecutor(n_workers)
    try:
        for did in pool.map(partial(write_one, budget=budget), jobs):
            written += int(did)
            if on_done is not None:
                on_done(1)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return written


def remove_dead_temporaries(folder: Path) -> int:
    """Remove ``.NAME.tmp-PID-XXXXXXXX`` files (``core.atomic``'s temporaries) under ``folder`` whose writer
    process no longer runs; one walk of the folder. Returns how many."""
    n = 0
    for here, _dirs, files in os.walk(folder):
        for name in files:
            m = TMP_NAME.search(name)
            if m is None or not name.startswith(".") or writer_alive(int(m.group(1))):
                continue
            with contextlib.suppress(OSError):
                os.unlink(os.path.join(here, name))
                n += 1
    return n


def _write_index(out: Path, frames: pa.Table, size: int, total: int, undistort: bool) -> None:
    index: dict[str, Any] = {"size": size, "upright": True, "format": "png", "count": total,
                             "doc": "upright images, shorter side = size; written by lsi prepare"}
    if undistort:
        from lsi_tools.torch.undistort import NEW_CAMERA

        index.update(undistorted=True, intrinsics=INTRINSICS, new_camera=NEW_CAMERA)
        with atomic_file(out / INTRINSICS) as tmp:
            table = pinhole_table(frames)
            pq.write_table(table, tmp, use_dictionary=dictionary_columns(table.schema))  # image_id plain
    with atomic_file(out / INDEX) as tmp:
        tmp.write_text(json.dumps(index, indent=2) + "\n")


def cached_intrinsics(root: str | Path, size: int, image_ids: Any) -> np.ndarray:
    """(N, 3, 3) pinhole matrices of the undistorted cache at ``size`` for ``image_ids`` (stored size and
    orientation); LsiError if that cache was not prepared or lacks one of the images. ``image_ids``: a
    sequence of str, a numpy array or an Arrow array."""
    path = cache_dir(root, size, True) / INTRINSICS
    if not path.is_file():
        raise LsiError(f"{path}: no undistorted cache of size {size}; make it with "
                       f"'lsi prepare {root} --size {size} --undistort'")
    with open_parquet(path) as pf:  # checked like every Parquet file lsi reads back
        table = pf.read(columns=["image_id", "params"])
    ids = image_ids if isinstance(image_ids, pa.Array | pa.ChunkedArray) else pa.array(list(image_ids), pa.string())
    rows = pc.index_in(ids, value_set=table.column("image_id"))
    if rows.null_count:
        raise LsiError(f"{path}: holds no intrinsics for {rows.null_count} of the images (prepare it again)")
    p = table.column("params").combine_chunks().flatten().to_numpy().reshape(-1, 4)[rows.to_numpy()]
    K = np.zeros((len(p), 3, 3))
    K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2], K[:, 2, 2] = p[:, 0], p[:, 1], p[:, 2], p[:, 3], 1.0
    return K


__all__ = ["CACHE", "ENGINES", "PrepareResult", "cache_dir", "cached_intrinsics", "cached_path", "prepare",
           "relative_inside", "write_one"]
