"""``lsi export OUT --format FMT DEST [--split NAME]``: write a dataset folder in another tool's format."""

from __future__ import annotations

import argparse
from pathlib import Path

from lsi_tools.cli._console import escape, out


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="write a dataset folder in another tool's format")
    p.add_argument("out", metavar="OUT", type=Path)
    p.add_argument("--format", required=True, choices=["posenet", "tum", "colmap", "kapture"],
                   help="posenet: Cambridge-style text; tum: trajectories; colmap: text model; kapture: 1.1")
    p.add_argument("dest", metavar="DEST", type=Path)
    p.add_argument("--split", help="export this named split (default: the source split where present)")
    p.add_argument("--overwrite", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from lsi_tools.core.checked import open_dataset
    from lsi_tools.export import export_dataset

    written = export_dataset(open_dataset(args.out), args.format, args.dest, split=args.split,
                             overwrite=args.overwrite)
    for path in written:
        out.print(f"wrote {escape(str(path))}")
    return 0
