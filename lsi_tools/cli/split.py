"""``lsi split OUT --name NAME --mode official|random|spatial``: a named split by capture location."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from lsi_tools.cli._console import err, escape, out, progress
from lsi_tools.core.values import MAX_NAME_BYTES, fraction, int_in, non_negative_float, positive_float, safe_name

# Names lsi derives from a split's later: SPLIT-control (a split name itself, so within MAX_NAME_BYTES), then
# SPLIT-control-lstm.pt and SPLIT-points.npz (file names, far below 255 bytes once the name fits).
LONGEST_SUFFIX = "-control"


def split_name(text: str) -> str:
    """A safe name that leaves room for every suffix lsi appends to it later (evaluate's control split)."""
    name = safe_name(text)
    room = MAX_NAME_BYTES - len(LONGEST_SUFFIX.encode())
    if len(name.encode("utf-8")) > room:
        raise argparse.ArgumentTypeError(f"expected a name of at most {room} bytes (lsi appends "
                                         f"{LONGEST_SUFFIX!r} to it for the control split), found "
                                         f"{len(name.encode('utf-8'))}")
    return name


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("split", help="make a named train/test split by capture location")
    p.add_argument("out", metavar="OUT", type=Path)
    p.add_argument("--name", required=True, type=split_name, help="split name (file splits/NAME.parquet)")
    p.add_argument("--mode", required=True, choices=["official", "random", "spatial"])
    p.add_argument("--test-fraction", type=fraction, default=0.2, help="share of locations in test (default 0.2)")
    p.add_argument("--min-gap", type=non_negative_float, default=2.0,
                   help="spatial: metres between any train and any test location (default 2)")
    p.add_argument("--region-size", type=positive_float, default=None,
                   help="spatial: side of the square test regions in metres (default max(10, 5*min-gap))")
    p.add_argument("--seed", type=int_in(0, 2**32 - 1), default=0)
    p.add_argument("--keep-ceiling", action="store_true", help="keep ceiling cameras in the split")
    p.add_argument("--overwrite", action="store_true", help="replace an existing split of that name")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from lsi_tools.core.checked import open_dataset
    from lsi_tools.core.errors import OutputExistsError
    from lsi_tools.core.io import split_path

    if split_path(args.out, args.name).exists() and not args.overwrite:
        raise OutputExistsError(split_path(args.out, args.name))
    with progress(args, f"splitting {args.out}") as tick:
        ds = open_dataset(args.out)
        res = _make(args, ds)
        tick()
    return _finish(args, ds, res)


def _make(args: argparse.Namespace, ds: Any) -> Any:
    from lsi_tools import split as sp
    from lsi_tools.core.errors import LsiError, UsageError

    try:
        if args.mode == "official":
            res = sp.official_split(ds.frames, keep_ceiling=args.keep_ceiling)
        elif args.mode == "random":
            res = sp.random_split(ds.frames, args.test_fraction, args.seed, keep_ceiling=args.keep_ceiling)
        else:
            res = sp.spatial_split(ds.frames, args.test_fraction, args.min_gap, args.seed,
                                   region_size=args.region_size, keep_ceiling=args.keep_ceiling)
    except UsageError:
        raise
    except LsiError as e:  # name the dataset the split was asked of
        raise LsiError(f"{args.out}: {e}") from None
    return res


def _finish(args: argparse.Namespace, ds: Any, res: Any) -> int:
    from lsi_tools.core.errors import LsiError
    from lsi_tools.core.io import write_split

    got = res.info["achieved"]["locations"]
    for need in ("train", "test"):
        if not got.get(need):  # a split without one side is of no use to anyone: refuse to write it
            have = ", ".join(f"{k} {v}" for k, v in got.items()) or "nothing"
            raise LsiError(f"{args.out}: this split would have no {need} locations (it gives {have}); nothing "
                           "written: lower --min-gap or change --test-fraction, or check the source lists")
    path = write_split(args.out, args.name, res.image_ids, res.labels, res.info, overwrite=args.overwrite,
                       frames=ds.frames)
    if args.quiet:
        return 0
    a = res.info["achieved"]
    imgs = ", ".join(f"{k} {v}" for k, v in a["images"].items())
    locs = ", ".join(f"{k} {v}" for k, v in a["locations"].items())
    dmin = a["min_train_test_distance_m"]
    out.print(f"wrote {escape(str(path))}")
    out.print(f"  images:    {imgs}")
    out.print(f"  locations: {locs}  (test share {a['test_fraction_locations']:.3f})")
    if dmin is not None:
        out.print(f"  smallest train-test distance {dmin:.3f} m, median test-to-train "
                  f"{a['median_test_to_train_distance_m']:.3f} m")
    if a.get("images_without_split"):
        out.print(f"  images in no split: {a['images_without_split']} (their source lists name none of them)")
    if a["ceiling_images_dropped"]:
        out.print(f"  ceiling images left out: {a['ceiling_images_dropped']} (use --keep-ceiling to keep them)")
    if a.get("within_tolerance") is False:
        err.print(f"[yellow]warning[/]: test share {a['test_fraction_locations']:.3f} is more than "
                  f"{a['fraction_tolerance']} from the requested {args.test_fraction}")
    return 0
