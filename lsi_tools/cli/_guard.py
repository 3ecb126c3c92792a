"""Checks the CLI makes before a command does any work: destinations apart from inputs, optional extras present,
and command or format names read case-insensitively with a "did you mean"."""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import importlib.util
import os
from collections.abc import Sequence
from pathlib import Path

from lsi_tools.core.atomic import refuse_overlap
from lsi_tools.core.errors import LsiError, MissingExtraError, UsageError
from lsi_tools.core.inventory import MARKER, owner, transient_name
from lsi_tools.core.limits import check_file_size, load_json

DATASET_FILES = ("dataset.json", "frames.parquet", "splits", "images", "cache")
DESTINATIONS = {"convert": ("out",), "export": ("dest",), "synth": ("dest",), "demo": ("dir",),
                "validate": ("json", "html"), "train": ("model",), "evaluate": ("json", "report", "html")}
# command -> modules it needs and the extra that brings them (checked before any work)
EXTRAS = {"synth": [("open3d", "3d"), ("trimesh", "3d")], "demo": [("open3d", "3d"), ("trimesh", "3d")],
          "train": [("torch", "torch"), ("cv2", "torch")], "evaluate": [("torch", "torch"), ("cv2", "torch")],
          "prepare": [("torch", "torch"), ("cv2", "torch")]}


def pick_name(given: str, known: Sequence[str], what: str) -> str:
    """``given`` as one of ``known``, ignoring case; else a UsageError with the closest names."""
    if given in known:
        return given
    by_lower = {k.lower(): k for k in known}
    if given.lower() in by_lower:
        return by_lower[given.lower()]
    close = difflib.get_close_matches(given.lower(), list(by_lower), n=2, cutoff=0.6)
    hint = f"; did you mean {' or '.join(repr(by_lower[c]) for c in close)}?" if close else ""
    raise UsageError(f"unknown {what} {given!r} (expected one of {', '.join(known)}){hint}")


def normalise_argv(argv: list[str], commands: Sequence[str]) -> list[str]:
    """Command, converter and export-format names are case-insensitive; a near miss gets a suggestion."""
    argv = list(argv)
    if not argv or argv[0].startswith("-"):
        return argv
    argv[0] = pick_name(argv[0], commands, "command")
    if argv[0] == "convert" and len(argv) > 1 and not argv[1].startswith("-"):
        from lsi_tools.ingest import REGISTRY

        argv[1] = pick_name(argv[1], list(REGISTRY), "format")
    if argv[0] == "export":
        for i, a in enumerate(argv[:-1]):
            if a == "--format":
                argv[i + 1] = argv[i + 1].lower()
    return argv


def require_extras(args: argparse.Namespace) -> None:
    needs = list(EXTRAS.get(args.command, []))
    if args.command == "validate" and getattr(args, "html", None) is not None:
        needs.append(("matplotlib", "report"))
    if args.command == "prepare" and getattr(args, "engine", "local") == "ray":
        needs.append(("ray", "ray"))
    for module, extra in needs:
        if importlib.util.find_spec(module) is None:
            raise MissingExtraError(module, extra)


def _dataset_inputs(root: Path) -> list[Path]:
    """The dataset's files, and the source it was converted from: its images may be links into that source,
    so writing there could destroy what the dataset points at."""
    out = [root / f for f in DATASET_FILES]
    try:
        check_file_size(root / "dataset.json", "json_bytes", "a dataset manifest")
        src = load_json((root / "dataset.json").read_bytes(), root / "dataset.json")["source"]["root"]
    except (OSError, LsiError, KeyError, TypeError):
        return out  # an unreadable manifest is refused later, by the command's own reader
    if isinstance(src, str) and src:
        out.append(Path(src))
    return out


def _distinct(paths: list[Path | None], what: str) -> None:
    real = [Path(os.path.realpath(p)) for p in paths if p is not None]
    if len(set(real)) < len(real):
        raise UsageError(f"{what} name the same file; give each its own")


def _convert_inputs(args: argparse.Namespace) -> list[Path]:
    from lsi_tools.ingest import REGISTRY

    out = []
    for f in dataclasses.fields(REGISTRY[args.format]):
        v = getattr(args, f.name, None) if f.init else None
        if isinstance(v, Path):
            out.append(v)
            if f.name in ("src", "images") and v.is_file():  # images are found relative to its folder
                out.append(v.parent)
    return out


def _own_folders(args: argparse.Namespace) -> list[Path]:
    """The lsi folders a command may write into: the dataset it works on (its reports, models, exports)."""
    if args.command in ("validate", "train", "evaluate", "export"):
        return [Path(os.path.realpath(args.out))]
    return []


def refuse_foreign_places(args: argparse.Namespace) -> None:
    """No destination names lsi's inventory (or a lock or temporary of lsi's), and none lies inside a folder lsi
    wrote other than the dataset the command works on: a file planted there would be taken for lsi's by a later
    --overwrite, or a folder lsi owns would be changed behind its inventory."""
    own = _own_folders(args)
    for name in DESTINATIONS.get(args.command, ()):
        dest = getattr(args, name, None)
        if dest is None or str(dest) in ("", "."):
            continue
        flag = name.upper() if name in ("out", "dest", "dir") else "--" + name
        real = Path(os.path.realpath(dest))
        for n in {Path(dest).name, real.name}:
            if n == MARKER or transient_name(n):
                raise UsageError(f"{flag} {dest}: that name is lsi's own bookkeeping ({n}); choose another name")
        root = owner(real)
        if root is not None and root not in own:
            raise LsiError(f"{dest}: {flag} lies inside {root}, a folder lsi wrote (it holds {MARKER}); write "
                           "outside it (nothing was written)")


def check_destinations(args: argparse.Namespace) -> None:
    """Refuse, before any work, a destination that would overwrite, contain or sit inside what is read."""
    cmd = args.command
    refuse_foreign_places(args)
    if cmd == "convert":
        refuse_overlap(args.out, _convert_inputs(args), what="OUT")
    elif cmd == "export":
        refuse_overlap(args.dest, _dataset_inputs(args.out), roots=[args.out], what="DEST")
    elif cmd == "validate":
        targets = [p for p in (args.json, args.html) if p is not None]
        for p in targets:
            refuse_overlap(p, _dataset_inputs(args.out), roots=[args.out], what="the report file")
        _distinct(targets, "--json and --html")
    elif cmd == "train" and args.model is not None:
        refuse_overlap(args.model, _dataset_inputs(args.out), roots=[args.out], what="--model")
    elif cmd == "evaluate":
        if args.html is not None and args.report is None:
            raise UsageError("--html re-renders the report given with --report: give --report too")
        inputs = [*_dataset_inputs(args.out), args.model]
        json_out = args.json or args.model.with_suffix(".eval.json")
        _distinct([json_out, args.report, args.html], "--json (or its default), --report and --html")
        for p in (json_out, args.report, args.html):
            if p is not None:
                refuse_overlap(p, inputs, roots=[args.out], what="the output file")
    for name in DESTINATIONS.get(cmd, ()):  # an empty path means the current folder: never a destination
        if getattr(args, name, None) is not None and str(getattr(args, name)) in ("", "."):
            flag = name.upper() if name in ("out", "dest", "dir") else "--" + name
            raise UsageError(f"{flag}: give a folder or file to write, not the current folder")
