"""``lsi synth DEST [--locations N] [--image-size WxH] [--seed S] [--overwrite]``: the synthetic capture."""

from __future__ import annotations

import argparse
from pathlib import Path

from lsi_tools.cli._console import escape, out, progress
from lsi_tools.core.values import int_in

DEFAULT_LOCATIONS = 80
DEFAULT_SIZE = "320x240"
MAX_SIDE = 4096


def image_size(text: str) -> tuple[int, int]:
    """argparse type for 'WxH'."""
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.isdigit() and 4 <= int(p) <= MAX_SIDE for p in parts):
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 320x240 (each 4..{MAX_SIDE}), got {text!r}")
    if int(parts[0]) <= int(parts[1]):
        raise argparse.ArgumentTypeError(f"expected a landscape WIDTHxHEIGHT (width above height: the images are "
                                         f"stored sideways), got {text!r}")
    return int(parts[0]), int(parts[1])


def add_capture_options(p: argparse.ArgumentParser, min_locations: int = 1) -> None:
    """The options shared by ``lsi synth`` and ``lsi demo`` (whose splits need at least a few locations)."""
    p.add_argument("--locations", type=int_in(min_locations, 100_000), default=DEFAULT_LOCATIONS,
                   help=f"capture locations, about 1 m apart, 6 images each (default {DEFAULT_LOCATIONS}"
                        + (f", at least {min_locations}" if min_locations > 1 else "") + ")")
    p.add_argument("--image-size", type=image_size, default=image_size(DEFAULT_SIZE), metavar="WxH",
                   help=f"stored image size, landscape: images are stored sideways (default {DEFAULT_SIZE})")
    p.add_argument("--seed", type=int_in(0, 2**32 - 1), default=0,
                   help="posters, doors and the trolley's wobble (default 0)")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("synth", help="render a synthetic TUM-LSI-style capture with exact ground truth",
                       description="Render a synthetic indoor capture (six-camera trolley rig, ray-cast "
                       "images) in the NavVis Indoor layout and as a rig capture, with ground_truth.parquet. "
                       "Needs the [3d] extra.")
    p.add_argument("dest", metavar="DEST", type=Path, help="capture folder to write")
    add_capture_options(p)
    p.add_argument("--overwrite", action="store_true", help="replace DEST if it exists")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from lsi_tools.synth import synthesize

    with progress(args, "rendering locations", total=args.locations) as tick:
        res = synthesize(args.dest, locations=args.locations, image_size=args.image_size, seed=args.seed,
                         overwrite=args.overwrite, on_location=tick)
    if not args.quiet:
        w, h = res.image_size
        out.print(f"wrote {escape(str(res.root))}: scan {escape(str(res.scan))}, {res.locations} locations, "
                  f"{res.images} images "
                  f"({w}x{h}, stored sideways)")
        out.print(f"  next: lsi convert navvis-indoor {escape(str(res.root))} OUT")
    return 0
