"""``lsi prepare OUT [--size 256] [--workers N] [--undistort] [--engine local|ray] [--ray-address A]``: cache
upright, downscaled (optionally undistorted) images for training."""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

from lsi_tools.cli._console import out, progress
from lsi_tools.core.values import int_in


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("prepare", help="cache upright, downscaled images once (parallel, resumable)",
                       description="Decode every frame image once (reduced-size JPEG decoding), turn it "
                       "upright and scale its shorter side to --size; writes OUT/cache/images-SIZE/. "
                       "A cached file already there is kept when it checks out (a whole PNG of the right "
                       "size) and made again otherwise, so an interrupted or failed run resumes. "
                       "Needs the [torch] extra.")
    p.add_argument("out", metavar="OUT", type=Path, help="dataset folder")
    p.add_argument("--size", type=int_in(4, 8192), default=256, help="shorter side of the cached images (default 256)")
    p.add_argument("--workers", type=int_in(1, 256), default=None,
                   help="parallel decoders (default: all cores); with --engine ray, the CPUs of the Ray it starts")
    p.add_argument("--undistort", action="store_true",
                   help="resample to an ideal pinhole camera first (OPENCV, FULL_OPENCV, OPENCV_FISHEYE, "
                   "SIMPLE_RADIAL, RADIAL; same size, same fx fy cx cy); writes OUT/cache/images-SIZE-undistorted/ "
                   "with intrinsics.parquet")
    p.add_argument("--engine", choices=("local", "ray"), default="local",
                   help="local: threads on this machine (default); ray: Ray Data tasks (the [ray] extra)")
    p.add_argument("--ray-address", default=None, metavar="ADDR",
                   help="with --engine ray: the cluster to join (default: RAY_ADDRESS, else a local Ray for the run)")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=run)


def _quiet_ray() -> None:
    """Ray Data gives its logger a console handler at INFO (a line per execution): raise it to ERROR, so the
    console shows our progress and our one-line errors only (its log file under /tmp/ray keeps everything)."""
    import ray.data  # noqa: F401  (configures the 'ray.data' logger on import)

    for handler in logging.getLogger("ray.data").handlers:
        if isinstance(handler, logging.StreamHandler):
            handler.setLevel(logging.ERROR)


@contextlib.contextmanager
def native_stderr_kept_apart() -> Iterator[None]:
    """libpng and libjpeg print their complaints to file descriptor 2 themselves (a damaged image is then
    refused by lsi in one line of its own): while images are decoded, descriptor 2 goes to a temporary file
    that is dropped, and Python's sys.stderr (progress, errors) to a copy of the real one."""
    try:
        saved = os.dup(2)
    except OSError:  # no stderr at all: nothing to keep apart
        yield
        return
    old_stream = sys.stderr
    with tempfile.TemporaryFile() as sink:
        try:
            sys.stderr.flush()
            sys.stderr = os.fdopen(os.dup(saved), "w", buffering=1, encoding=getattr(old_stream, "encoding", None)
                                   or "utf-8", errors="backslashreplace")
            os.dup2(sink.fileno(), 2)
            yield
        finally:
            with contextlib.suppress(OSError, ValueError):
                sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            if sys.stderr is not old_stream:
                with contextlib.suppress(OSError, ValueError):
                    sys.stderr.close()
                sys.stderr = old_stream


def run(args: argparse.Namespace) -> int:
    from lsi_tools.core.checked import open_dataset
    from lsi_tools.core.errors import UsageError
    from lsi_tools.torch.prepare import prepare

    if args.ray_address is not None and args.engine != "ray":
        raise UsageError("--ray-address needs --engine ray")
    if args.engine == "ray" and not args.verbose:
        _quiet_ray()
    frames = open_dataset(args.out).frames
    n = frames.num_rows - frames.column("image_path").null_count
    with native_stderr_kept_apart(), progress(args, "caching images", total=n) as tick:
        res = prepare(args.out, args.size, args.workers, on_done=tick, undistort=args.undistort,
                      engine=args.engine, ray_address=args.ray_address)
    if not args.quiet:
        out.print(f"wrote {res.written} image(s) to {res.directory} ({res.skipped} already there, "
                  f"{res.total} in all)")
    return 0
