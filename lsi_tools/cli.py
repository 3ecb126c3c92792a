"""The ``lsi`` command. The only module that prints, draws progress bars or picks exit codes.

Exit codes: 0 ok, 1 the data or a check failed (one clear line naming file and line), 2 bad usage.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Callable, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from rich.console import Console

from lsi_tools import __version__
from lsi_tools.errors import LsiError, ValidationError

err = Console(stderr=True, highlight=False, soft_wrap=True)
out = Console(highlight=False, soft_wrap=True)

COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {}


def command(name: str) -> Callable[[Callable[[argparse.Namespace], int]], Callable[[argparse.Namespace], int]]:
    def deco(fn: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
        COMMANDS[name] = fn
        return fn
    return deco


@contextmanager
def progress(args: argparse.Namespace, label: str, total: int | None = None):  # type: ignore[no-untyped-def]
    """A rich progress bar on stderr, or nothing when stderr is not a terminal or --quiet is set."""
    if getattr(args, "quiet", False) or not sys.stderr.isatty():
        yield lambda n=1: None
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=err, transient=True) as bar:
        task = bar.add_task(label, total=total)
        yield lambda n=1: bar.advance(task, n)


def _say(args: argparse.Namespace, msg: str) -> None:
    if not getattr(args, "quiet", False):
        err.print(msg)


# --------------------------------------------------------------------------- lsi schema
@command("schema")
def cmd_schema(args: argparse.Namespace) -> int:
    from lsi_tools.schema import FRAME_COLUMNS, SCHEMA_VERSION, schema_json

    if args.json:
        sys.stdout.write(json.dumps(schema_json(), indent=2) + "\n")
        return 0
    from rich.table import Table

    table = Table(title=f"frames.parquet (schema {SCHEMA_VERSION})")
    for col in ("column", "arrow type", "null", "unit", "meaning"):
        table.add_column(col)
    for c in FRAME_COLUMNS:
        table.add_row(c.name, str(c.type), "yes" if c.nullable else "no", c.unit, c.doc)
    out.print(table)
    return 0


# --------------------------------------------------------------------------- lsi convert
def _add_converter_options(p: argparse.ArgumentParser, cls: type) -> None:
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        meta = f.metadata
        if meta.get("positional"):
            p.add_argument(f.name, metavar=f.name.upper(), type=Path, help=meta["help"])
            continue
        flag = meta.get("flag") or "--" + f.name.replace("_", "-")
        kw: dict[str, Any] = {"dest": f.name, "help": meta["help"]}
        if meta.get("repeat"):
            kw.update(action="append", metavar="ID", default=None)
        elif isinstance(f.default, bool):
            kw.update(action="store_true", default=f.default)
        else:
            kw.update(default=f.default, type=type(f.default) if f.default is not None else str)
            if meta.get("choices"):
                kw["choices"] = list(meta["choices"])
            kw["help"] += f" (default: {f.default})"
        p.add_argument(flag, **kw)
    p.add_argument("out", metavar="OUT", type=Path, help="dataset folder to write")
    p.add_argument("--images", choices=["link", "copy", "none"], default="link",
                   help="how to bring images into OUT when the source has them (default: link)")
    p.add_argument("--overwrite", action="store_true", help="replace OUT if it exists")


@command("convert")
def cmd_convert(args: argparse.Namespace) -> int:
    from lsi_tools.converters import REGISTRY, run_conversion

    cls = REGISTRY[args.format]
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.init:
            v = getattr(args, f.name)
            kwargs[f.name] = tuple(v or ()) if f.metadata.get("repeat") else v
    conv = cls(**kwargs)
    with progress(args, f"converting {args.format}") as tick:
        ds = run_conversion(conv, args.out, images=args.images, overwrite=args.overwrite, on_chunk=tick)
    for note in ds.manifest.get("notes", []):
        _say(args, f"[yellow]{note}[/yellow]" if note.startswith("warning") else note)
    c = ds.manifest["counts"]
    imgs = ds.manifest["images"]
    img_txt = f"{imgs['count']} images ({imgs['mode']})" if imgs["count"] else "poses only"
    _say(args, f"wrote {args.out}: {c['frames']} frames, {c['locations']} locations, "
               f"{c['sequences']} sequence(s), {c['cameras']} cameras, {img_txt}")
    return 0


# --------------------------------------------------------------------------- lsi validate
@command("validate")
def cmd_validate(args: argparse.Namespace) -> int:
    from lsi_tools.validate import validate_dataset

    report = validate_dataset(args.out)
    style = {"error": "red", "warning": "yellow", "info": "cyan"}
    for f in report.findings:
        err.print(f"[{style[f.level]}]{f.level}[/]: {f.message}")
    if args.json:
        Path(args.json).write_text(json.dumps(report.to_json(), indent=2) + "\n")
    n_err = len(report.errors)
    n_warn = sum(f.level == "warning" for f in report.findings)
    verdict = "FAILED" if n_err else "ok"
    out.print(f"{args.out}: {verdict} ({n_err} error(s), {n_warn} warning(s))")
    return 1 if n_err else 0


# --------------------------------------------------------------------------- lsi split
@command("split")
def cmd_split(args: argparse.Namespace) -> int:
    from lsi_tools import split as sp
    from lsi_tools.io import read_dataset, split_path, write_split

    if split_path(args.out, args.name).exists() and not args.overwrite:
        from lsi_tools.errors import OutputExistsError
        raise OutputExistsError(split_path(args.out, args.name))
    ds = read_dataset(args.out)
    if args.mode == "official":
        res = sp.official_split(ds.frames, keep_ceiling=args.keep_ceiling)
    elif args.mode == "random":
        res = sp.random_split(ds.frames, args.test_fraction, args.seed, keep_ceiling=args.keep_ceiling)
    else:
        res = sp.spatial_split(ds.frames, args.test_fraction, args.min_gap, args.seed,
                               region_size=args.region_size, keep_ceiling=args.keep_ceiling)
    path = write_split(args.out, args.name, res.image_ids, res.labels, res.info, overwrite=args.overwrite,
                       frames=ds.frames)
    a = res.info["achieved"]
    imgs = ", ".join(f"{k} {v}" for k, v in a["images"].items())
    locs = ", ".join(f"{k} {v}" for k, v in a["locations"].items())
    dmin = a["min_train_test_distance_m"]
    out.print(f"wrote {path}")
    out.print(f"  images:    {imgs}")
    out.print(f"  locations: {locs}  (test share {a['test_fraction_locations']:.3f})")
    if dmin is not None:
        out.print(f"  smallest train-test distance {dmin:.3f} m, median test-to-train "
                  f"{a['median_test_to_train_distance_m']:.3f} m")
    if a["ceiling_images_dropped"]:
        out.print(f"  ceiling images left out: {a['ceiling_images_dropped']} (use --keep-ceiling to keep them)")
    if a.get("within_tolerance") is False:
        err.print(f"[yellow]warning[/]: test share {a['test_fraction_locations']:.3f} is more than "
                  f"{a['fraction_tolerance']} from the requested {args.test_fraction}")
    return 0


# --------------------------------------------------------------------------- lsi export
@command("export")
def cmd_export(args: argparse.Namespace) -> int:
    from lsi_tools.export import export_dataset
    from lsi_tools.io import read_dataset

    written = export_dataset(read_dataset(args.out), args.format, args.dest, split=args.split,
                             overwrite=args.overwrite)
    for path in written:
        out.print(f"wrote {path}")
    return 0


# --------------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    from lsi_tools.converters import REGISTRY

    parser = argparse.ArgumentParser(prog="lsi", description="Visual-localization datasets: convert, split, "
                                     "validate. Exit codes: 0 ok, 1 data or check failed, 2 bad usage.")
    parser.add_argument("--version", action="version", version=f"lsi_tools {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("schema", help="show the frame-table schema")
    p.add_argument("--json", action="store_true", help="print the schema as JSON (as in schemas/)")

    p = sub.add_parser("convert", help="convert a source dataset into an lsi dataset folder")
    fmt = p.add_subparsers(dest="format", required=True, metavar="FORMAT")
    for name, cls in REGISTRY.items():
        fp = fmt.add_parser(name, help=(cls.__doc__ or "").strip().splitlines()[0])
        _add_converter_options(fp, cls)
        fp.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")

    p = sub.add_parser("validate", help="check a dataset folder (exit 1 on errors)")
    p.add_argument("out", metavar="OUT", type=Path)
    p.add_argument("--split", help="also check this named split")
    p.add_argument("--json", metavar="FILE", help="write the report as JSON")
    p.add_argument("--html", metavar="FILE", help="write the report as a self-contained HTML page")

    p = sub.add_parser("export", help="write a dataset folder in another tool's format")
    p.add_argument("out", metavar="OUT", type=Path)
    p.add_argument("--format", required=True, choices=["posenet", "tum"])
    p.add_argument("dest", metavar="DEST", type=Path)
    p.add_argument("--split", help="export this named split (default: the source split where present)")
    p.add_argument("--overwrite", action="store_true")

    p = sub.add_parser("split", help="make a named train/test split by capture location")
    p.add_argument("out", metavar="OUT", type=Path)
    p.add_argument("--name", required=True, help="split name (file splits/NAME.parquet)")
    p.add_argument("--mode", required=True, choices=["official", "random", "spatial"])
    p.add_argument("--test-fraction", type=float, default=0.2, help="share of locations in test (default 0.2)")
    p.add_argument("--min-gap", type=float, default=2.0,
                   help="spatial: metres between any train and any test location (default 2)")
    p.add_argument("--region-size", type=float, default=None,
                   help="spatial: side of the square test regions in metres (default max(10, 5*min-gap))")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--keep-ceiling", action="store_true", help="keep ceiling cameras in the split")
    p.add_argument("--overwrite", action="store_true", help="replace an existing split of that name")
    p.add_argument("-q", "--quiet", action="store_true")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except ValidationError as e:
        for p in e.problems:
            err.print(f"[red]error[/red]: {p}")
        return 1
    except LsiError as e:
        err.print(f"[red]error[/red]: {e}")
        return 1
    except KeyboardInterrupt:
        err.print("interrupted")
        return 130


if __name__ == "__main__":
    sys.exit(main())
