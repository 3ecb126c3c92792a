"""``lsi prepare OUT [--size 256] [--workers N]``: cache upright, downscaled images for training."""

from __future__ import annotations

import argparse
from pathlib import Path

from lsi_tools.cli._console import out, progress
from lsi_tools.core.values import int_in


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("prepare", help="cache upright, downscaled images once (parallel, resumable)",
                       description="Decode every frame image once (reduced-size JPEG decoding), turn it "
                       "upright and scale its shorter side to --size; writes OUT/cache/images-SIZE/. "
                       "Files already there are kept, so an interrupted run resumes. Needs the [torch] extra.")
    p.add_argument("out", metavar="OUT", type=Path, help="dataset folder")
    p.add_argument("--size", type=int_in(4, 8192), default=256, help="shorter side of the cached images (default 256)")
    p.add_argument("--workers", type=int_in(1, 256), default=None, help="parallel decoders (default: all cores)")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from lsi_tools.core.checked import open_dataset
    from lsi_tools.torch.prepare import prepare

    n = open_dataset(args.out).frames.num_rows
    with progress(args, "caching images", total=n) as tick:
        res = prepare(args.out, args.size, args.workers, on_done=tick)
    if not args.quiet:
        out.print(f"wrote {res.written} image(s) to {res.directory} ({res.skipped} already there, "
                  f"{res.total} in all)")
    return 0
