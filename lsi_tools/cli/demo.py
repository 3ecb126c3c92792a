"""``lsi demo [DIR]``: the main job end to end on data that needs no download.

Until the synthetic capture lands, the demo runs on the TUM-LSI poses and geo-reference shipped beside the
repository (``../shared/data/navvis-indoor``, or ``--source``): convert -> official and spatial splits ->
validate. Every stage is the same function the individual commands call.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from lsi_tools.cli._console import out

_REPO = Path(__file__).resolve().parents[2]
_DEFAULT_SOURCE = _REPO.parent / "shared" / "data" / "navvis-indoor"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="run convert -> split -> validate on data that needs no download")
    p.add_argument("dir", metavar="DIR", type=Path, nargs="?", default=Path("demo"),
                   help="working folder (default: ./demo)")
    p.add_argument("--source", type=Path, default=_DEFAULT_SOURCE,
                   help=f"NavVis Indoor release to convert (default: {_DEFAULT_SOURCE})")
    p.add_argument("--overwrite", action="store_true", help="replace results of an earlier demo in DIR")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from lsi_tools.cli import main
    from lsi_tools.errors import LsiError

    if not (args.source / "geo-reference.xml").is_file():
        raise LsiError(f"{args.source}: no NavVis Indoor release here (geo-reference.xml missing); "
                       "pass --source SRC")
    ds = args.dir / "tum-lsi"
    ow = ["--overwrite"] if args.overwrite else []
    steps = [
        ["convert", "navvis-indoor", str(args.source), str(ds), *ow],
        ["split", str(ds), "--name", "official", "--mode", "official", *ow],
        ["split", str(ds), "--name", "spatial-2m", "--mode", "spatial", "--min-gap", "2", *ow],
        ["validate", str(ds)],
    ]
    for step in steps:
        out.print(f"[bold]$ lsi {' '.join(step)}[/bold]")
        rc = main(step)
        if rc:
            return rc
    out.print(f"demo done: dataset in {ds}")
    return 0
