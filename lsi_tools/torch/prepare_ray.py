"""The Ray Data engine of ``lsi prepare`` (``--engine ray``, the [ray] extra).

Ray Data reads frames.parquet (only ``prepare_work.WORK_COLUMNS``), cuts it into small blocks and runs
:func:`_work_batch` on them as Ray tasks; each task turns its rows into the local engine's jobs
(``prepare_work.jobs_of``) and runs the same ``prepare_work.write_one``, so both engines write the same bytes. The
checks and the cache index stay with the caller (``prepare.prepare``), before and after the Ray work.

Where Ray runs: ``address`` (``--ray-address``), else ``RAY_ADDRESS``, else a Ray started for this run on this
machine (``num_cpus`` = ``workers`` or all cores, no dashboard; a new one, never a cluster that ``ray start``
left running here) and shut down at the end; a Ray already
initialised in this process is used as it is and left running. On a cluster every node must see the
dataset folder at the same path (a shared file system) and have the same lsi-tools installed.

Errors: a task never raises for bad data; it returns the first problem of its block (an LsiError's text,
or an OSError's errno, text and file), and the driver raises it again as the same exception, so the CLI
prints the one line the local engine would, never a Ray traceback.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from lsi_tools.core.errors import LsiError, MissingExtraError
from lsi_tools.core.io import FRAMES

MAX_ROWS_PER_BLOCK = 256


def require_ray() -> None:
    """MissingExtraError naming the [ray] extra unless Ray Data imports."""
    try:
        import ray  # noqa: F401
        import ray.data  # noqa: F401
    except ImportError:
        raise MissingExtraError("ray", "ray") from None


@contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None) -> Iterator[None]:
    """Ray for the duration of the block (see the module doc for which one)."""
    import ray

    if ray.is_initialized():
        yield
        return
    address = address or os.environ.get("RAY_ADDRESS") or None
    kwargs: dict[str, Any] = {"logging_level": logging.ERROR, "log_to_driver": False}
    try:
        if address:
            ray.init(address=address, **kwargs)
        else:
            ray.init(address="local", num_cpus=num_cpus or os.cpu_count() or 1, include_dashboard=False, **kwargs)
    except (ConnectionError, RuntimeError, ValueError) as e:
        where = f"the Ray cluster at {address}" if address else "a local Ray"
        raise LsiError(f"could not start or join {where}: {' '.join(str(e).split())}") from None
    try:
        yield
    finally:
        ray.shutdown()


def _work_batch(batch: pa.Table, root: str, size: int, undistort: bool) -> dict[str, np.ndarray]:
    """One block of rows -> counts and the first problem (never raises for bad data)."""
    from lsi_tools.torch.prepare_work import jobs_of, write_one

    written, err, errno_, errfile = 0, "", 0, ""
    try:
        for job in jobs_of(Path(root), batch, size, undistort):
            written += int(write_one(job))
    except LsiError as e:
        err = str(e)
    except OSError as e:
        err, errno_ = e.strerror or str(e), e.errno or 0
        errfile = str(e.filename2 or e.filename or "")
    n = batch.num_rows - batch.column("image_path").null_count
    return {"images": np.array([n]), "written": np.array([written]), "error": np.array([err]),
            "errno": np.array([errno_]), "errfile": np.array([errfile])}


def _collect(out: dict[str, np.ndarray], on_done: Callable[[int], None] | None) -> int:
    """Count one result block; its first problem raised as the exception it was in the task."""
    written = 0
    for n, w, err, errno_, errfile in zip(out["images"], out["written"], out["error"], out["errno"],
                                          out["errfile"], strict=True):
        if err and errno_:
            raise OSError(int(errno_), str(err), str(errfile) or None)
        if err:
            raise LsiError(str(err))
        written += int(w)
        if on_done is not None and n:
            on_done(int(n))
    return written


def prepare_with_ray(root: Path, size: int, undistort: bool, address: str | None, workers: int | None,
                     n_rows: int, on_done: Callable[[int], None] | None = None) -> int:
    """Run the per-image work of ``prepare`` on Ray (``n_rows``: rows of frames.parquet); returns how many
    files were written."""
    from lsi_tools.torch.prepare_work import WORK_COLUMNS

    with ray_session(address, workers):
        import ray
        import ray.data

        ctx = ray.data.DataContext.get_current()
        ctx.enable_progress_bars = False  # the caller draws the progress (on_done)
        ctx.enable_auto_log_stats = False
        ctx.print_on_execution_start = False
        table = ray.data.read_parquet(str(root / FRAMES)).select_columns(WORK_COLUMNS)
        cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        per_block = max(1, min(MAX_ROWS_PER_BLOCK, math.ceil(n_rows / (4 * cpus))))
        task = partial(_work_batch, root=str(root), size=size, undistort=undistort)
        work = table.repartition(target_num_rows_per_block=per_block).map_batches(
            task, batch_size=None, batch_format="pyarrow")
        written = 0
        try:
            for out in work.iter_batches(batch_size=None, batch_format="numpy"):
                written += _collect(out, on_done)
        except ray.exceptions.RayError as e:  # not bad data (that comes back as rows): Ray itself failed
            lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
            raise LsiError(f"the Ray work failed: {lines[-1] if lines else type(e).__name__} (on a cluster, "
                           "every node needs lsi-tools and the dataset folder at the same path)") from None
    return written


__all__ = ["prepare_with_ray", "ray_session", "require_ray"]
