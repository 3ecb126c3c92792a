"""``lsi convert FORMAT ...``: one sub-command per entry of ``lsi_tools.ingest.REGISTRY``.

Options come from the converter dataclass's fields (declared with ``ingest.base.option``).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from lsi_tools.cli._console import escape, progress, say
from lsi_tools.core.values import finite_float, int_in, non_empty, path_arg, safe_name

# Fields whose values become file or folder names or ids built into paths: one safe path component each.
SAFE_NAME_FIELDS = {"scene", "sequence", "scenes", "scans", "ceiling_cameras"}


def _value_type(f: dataclasses.Field, default_type: type | None) -> Any:  # type: ignore[type-arg]
    """The argparse type of a converter option: the field's own, else a checked one from its default's type
    (finite floats, non-empty strings, safe names), so NaN, inf or an empty name exits 2 naming the option."""
    if f.metadata.get("type") is not None and f.metadata["type"] not in (str, float, int):
        return f.metadata["type"]
    kind = f.metadata.get("type") or default_type
    if kind is float:
        return finite_float
    if kind is int:
        return int_in(-(2**63), 2**63 - 1)
    if kind is str or kind is None:
        return safe_name if f.name in SAFE_NAME_FIELDS else non_empty
    return kind


def _add_converter_options(p: argparse.ArgumentParser, cls: type) -> None:
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        meta = f.metadata
        text = meta["help"].replace("%", "%%")  # argparse formats help strings with %
        if meta.get("positional"):
            p.add_argument(f.name, metavar=f.name.upper(), type=path_arg, help=text)
            continue
        flag = meta.get("flag") or "--" + f.name.replace("_", "-")
        kw: dict[str, Any] = {"dest": f.name, "help": text}
        if meta.get("repeat"):
            kw.update(action="append", metavar="ID", default=None, type=_value_type(f, str))
        elif isinstance(f.default, bool):
            kw.update(action="store_true", default=f.default)
        elif f.default is dataclasses.MISSING:
            kw.update(required=True, type=meta.get("type") or path_arg)
            if meta.get("choices"):
                kw["choices"] = list(meta["choices"])
        else:
            base = meta.get("type") or (type(f.default) if f.default is not None else str)
            kw.update(default=f.default, type=path_arg if base is Path else _value_type(f, base))
            if meta.get("choices"):
                kw["choices"] = list(meta["choices"])
            kw["help"] += f" (default: {f.default})"
        p.add_argument(flag, **kw)
    p.add_argument("out", metavar="OUT", type=Path, help="dataset folder to write")
    # A converter whose own option is called --images (rig: the image list) names this flag differently.
    p.add_argument(getattr(cls, "IMAGE_TRANSFER_FLAG", "--images"), dest="image_transfer",
                   choices=["link", "copy", "none"], default="link",
                   help="how to bring images into OUT when the source has them (default: link)")
    p.add_argument("--overwrite", action="store_true", help="replace OUT if it exists")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")


def register(sub: argparse._SubParsersAction) -> None:
    from lsi_tools.ingest import REGISTRY

    p = sub.add_parser("convert", help="convert a source dataset into an lsi dataset folder")
    fmt = p.add_subparsers(dest="format", required=True, metavar="FORMAT")
    for name, cls in REGISTRY.items():
        fp = fmt.add_parser(name, help=(cls.__doc__ or "").strip().splitlines()[0])
        _add_converter_options(fp, cls)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from lsi_tools.ingest import REGISTRY, run_conversion

    cls = REGISTRY[args.format]
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.init:
            v = getattr(args, f.name)
            kwargs[f.name] = tuple(v or ()) if f.metadata.get("repeat") else v
    conv = cls(**kwargs)
    old_splits = sorted(p.stem for p in (args.out / "splits").glob("*.parquet")) if args.overwrite else []
    with progress(args, f"converting {args.format}") as tick:
        ds = run_conversion(conv, args.out, images=args.image_transfer, overwrite=args.overwrite, on_chunk=tick)
    if old_splits:  # they described the old frame table; a replaced OUT starts without splits
        say(args, f"[yellow]warning[/yellow]: replaced {escape(str(args.out))}; its split(s) "
                  f"{escape(', '.join(old_splits))} were removed with it (make them again with lsi split)")
    for note in ds.manifest.get("notes", []):
        say(args, f"[yellow]{escape(note)}[/yellow]" if note.startswith("warning") else escape(note))
    c = ds.manifest["counts"]
    imgs = ds.manifest["images"]
    img_txt = f"{imgs['count']} images ({imgs['mode']})" if imgs["count"] else "poses only"
    say(args, f"wrote {escape(str(args.out))}: {c['frames']} frames, {c['locations']} locations, "
              f"{c['sequences']} sequence(s), {c['cameras']} cameras, {img_txt}")
    return 0
