"""``lsi export OUT --format FMT DEST [--split NAME]``: write a dataset folder in another tool's format."""

from __future__ import annotations

import argparse
from pathlib import Path

from lsi_tools.cli._console import escape, out, progress
from lsi_tools.core.values import positive_float, safe_name

FORMAT_HELP = ("posenet: Cambridge-style text; tum: trajectories; colmap: pycolmap model with rigs, binary and "
               "database.db; kapture: 1.1 with rigs; lamar: LaMAR Capture sessions; nerfstudio: transforms.json; "
               "hloc: query list with intrinsics, database pairs, reference model; glb: cameras.glb to look at")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="write a dataset folder in another tool's format")
    p.add_argument("out", metavar="OUT", type=Path)
    p.add_argument("--format", required=True,
                   choices=["posenet", "tum", "colmap", "kapture", "lamar", "nerfstudio", "hloc", "glb"],
                   help=FORMAT_HELP)
    p.add_argument("dest", metavar="DEST", type=Path)
    p.add_argument("--split", type=safe_name, help="export this named split (default: the source split where present)")
    p.add_argument("--rig-tolerance-m", type=positive_float, default=1e-6, metavar="M",
                   help="colmap/kapture/lamar: how far (m) the rig may miss an image and still hold its location's "
                        "images in one frame; locations it misses become one frame per image (default 1e-6)")
    p.add_argument("--rig-tolerance-deg", type=positive_float, default=1e-4, metavar="DEG",
                   help="the same in degrees (default 1e-4)")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from lsi_tools.core.checked import open_dataset
    from lsi_tools.export import export_dataset

    with progress(args, f"exporting {args.format}") as tick:
        written = export_dataset(open_dataset(args.out), args.format, args.dest, split=args.split,
                                 overwrite=args.overwrite, rig_tolerance_m=args.rig_tolerance_m,
                                 rig_tolerance_deg=args.rig_tolerance_deg)
        tick()
    for path in [] if args.quiet else written:
        out.print(f"wrote {escape(str(path))}")
    return 0
