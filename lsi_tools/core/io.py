"""The one writer and reader of a dataset folder.

```
OUT/dataset.json          manifest (see schema.MANIFEST_FIELDS)
OUT/frames.parquet        one row per image (schema.FRAME_COLUMNS), sorted and in row groups (core.layout)
OUT/splits/<name>.parquet image_id -> split (sorted by image_id), parameters and results in the Arrow metadata
OUT/images/...            optional, linked or copied images
```
Every write validates first, goes to a temporary path next to the target and is renamed into place, so
a failure never leaves a half-written dataset. Nothing is replaced unless ``overwrite=True``.
Reads take ``columns=`` to read only those columns of the frame table (memory-mapped, nothing else decoded).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import itertools
import json
import logging
import os
import shutil
import sys
from argparse import ArgumentTypeError
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from lsi_tools.core.atomic import atomic_dir, atomic_file
from lsi_tools.core.checks import check_frames, check_manifest, check_split_table
from lsi_tools.core.errors import LsiError, OutputExistsError, SourceLayoutError, UsageError, ValidationError
from lsi_tools.core.footer import footer_rows, open_parquet
from lsi_tools.core.imagesize import image_size
from lsi_tools.core.intrinsics import check_intrinsics
from lsi_tools.core.layout import FRAME_ORDER, SPLIT_ORDER, ordered, write_table
from lsi_tools.core.limits import check_file_size, load_json
from lsi_tools.core.schema import POSE_CONVENTION, SCHEMA_VERSION, frame_schema, split_schema
from lsi_tools.core.values import safe_name
from lsi_tools.core.version import __version__

log = logging.getLogger(__name__)

MANIFEST = "dataset.json"
FRAMES = "frames.parquet"
SPLITS = "splits"
IMAGE_MODES = ("link", "copy", "none")
UNIQUE_STRINGS = ("image_id", "image_path", "depth_path")  # one value per row: written without a dictionary


@dataclass(frozen=True)
class Dataset:
    root: Path
    manifest: dict[str, Any]
    frames: pa.Table

    def split_names(self) -> list[str]:
        d = self.root / SPLITS
        return sorted(p.stem for p in d.glob("*.parquet")) if d.is_dir() else []


@dataclass(frozen=True)
class ImageTransfer:
    """Images to bring into OUT: ``sources[i]`` (absolute) goes to ``OUT/dests[i]`` (relative).

    ``extra_sources``/``extra_dests`` travel the same way (e.g. 7-Scenes depth maps) but are not counted as
    images in the manifest.
    """

    sources: Sequence[Path | str]
    dests: Sequence[str]
    mode: str = "link"
    extra_sources: Sequence[Path | str] = ()
    extra_dests: Sequence[str] = ()
    verify: Sequence[bool] = ()  # per image: read its header before writing (sizes not taken from it yet)


def _check_headers(frames: pa.Table, images: ImageTransfer) -> None:
    """Images whose size the converter took from a calibration, not the file: the header must be readable and
    say the same size (what lsi validate would otherwise find after the dataset was written)."""
    todo = [k for k, v in enumerate(images.verify) if v]
    if not todo:
        return
    cols = {c: frames.column(c).to_pylist() for c in ("image_path", "width", "height")}
    size_of = {p: (w, h) for p, w, h in zip(cols["image_path"], cols["width"], cols["height"], strict=True) if p}
    for k in todo:
        src, rel = images.sources[k], images.dests[k]
        try:
            got = image_size(src)
        except SourceLayoutError as e:
            raise SourceLayoutError(src, None, "a readable JPEG or PNG image", e.found or e.expected) from None
        want = size_of.get(rel, (None, None))
        if None not in want and got != want:
            raise SourceLayoutError(src, None, f"an image of {want[0]}x{want[1]} (the size the source's "
                                    "calibration gives)", f"{got[0]}x{got[1]}")


def command_line() -> str:
    return " ".join([Path(sys.argv[0]).name, *sys.argv[1:]])


def _transfer_images(tmp: Path, images: ImageTransfer) -> None:
    if images.mode not in IMAGE_MODES:
        raise LsiError(f"unknown image mode {images.mode!r} (expected one of {', '.join(IMAGE_MODES)})")
    if images.mode == "none":
        return
    made: set[Path] = set()
    pairs = itertools.chain(zip(images.sources, images.dests, strict=True),
                            zip(images.extra_sources, images.extra_dests, strict=True))
    for src, rel in pairs:
        dest = tmp / rel
        if dest.parent not in made:
            dest.parent.mkdir(parents=True, exist_ok=True)
            made.add(dest.parent)
        if images.mode == "link":
            os.symlink(Path(src).resolve(), dest)
        else:
            shutil.copy2(src, dest)


def complete_manifest(manifest: dict[str, Any], frames: pa.Table, images_mode: str, n_images: int,
                      command: str | None) -> dict[str, Any]:
    """Fill in what io owns: version, convention, provenance and counts."""
    out = dict(manifest)
    out["schema_version"] = SCHEMA_VERSION
    out["pose_convention"] = POSE_CONVENTION
    out["images"] = {"mode": images_mode if n_images else "none", "count": n_images}
    out["created"] = {
        "tool": "lsi_tools",
        "tool_version": __version__,
        "command": command if command is not None else command_line(),
        "time_utc": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }
    cols = {n: frames.column(n) for n in ("location_id", "sequence", "camera_id")}
    out["counts"] = {
        "frames": frames.num_rows,
        "locations": len(pc.unique(cols["location_id"])),
        "sequences": len(pc.unique(cols["sequence"])),
        "cameras": len(pc.unique(cols["camera_id"])),
    }
    out.setdefault("georef", None)
    out.setdefault("notes", [])
    return out


def write_dataset(out: str | Path, frames: pa.Table, manifest: dict[str, Any], *, overwrite: bool = False,
                  images: ImageTransfer | None = None, command: str | None = None) -> Dataset:
    """Validate and write a dataset folder atomically. Returns what a read would give: the rows in the
    order of ``layout.FRAME_ORDER`` (row numbers in a refusal are those of ``frames`` as given)."""
    out = Path(out)
    if (out.exists() or out.is_symlink()) and not overwrite:
        raise OutputExistsError(out)
    frames = frames.cast(frame_schema())
    n_images = 0 if images is None or images.mode == "none" else len(images.sources)
    manifest = complete_manifest(manifest, frames, images.mode if images else "none", n_images, command)
    problems = [f.message for f in check_frames(frames) + check_intrinsics(frames) if f.level == "error"]
    problems += [f.message for f in check_manifest(manifest) if f.level == "error"]
    if not frames.num_rows:
        problems.insert(0, "the source gave no frames at all (an empty dataset is of no use: nothing written)")
    if problems:  # the table is not written yet: say so, so "row N" is not looked for in a file
        raise ValidationError([p.replace("frames.parquet:", "converted frames (not written):", 1) for p in problems])
    if images is not None and images.mode != "none":
        _check_headers(frames, images)
    frames = ordered(frames, FRAME_ORDER)
    with atomic_dir(out, overwrite) as tmp:
        if images is not None:
            _transfer_images(tmp, images)
        write_table(frames, tmp / FRAMES, FRAME_ORDER, compression="zstd",
                    use_dictionary=dictionary_columns(frames.schema))
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=2, sort_keys=False) + "\n")
    log.info("wrote %s: %d frames, %d images (%s)", out, frames.num_rows, n_images, manifest["images"]["mode"])
    return Dataset(out, manifest, frames)


def dictionary_columns(schema: pa.Schema) -> list[str]:
    """The Parquet leaf columns lsi writes dictionary-encoded: all but the strings unique to a row. A unique
    column gains nothing from a dictionary, and a string column with one is read through it and checked for
    expansion (``core.pages``), which costs time; written plain it reads plain."""
    out = []
    for f in schema:
        if f.name in UNIQUE_STRINGS:
            continue
        t, path = f.type, f.name
        while pa.types.is_list(t) or pa.types.is_large_list(t) or pa.types.is_fixed_size_list(t):
            t, path = t.value_type, f"{path}.list.element"  # how pyarrow names a list's leaf
        out.append(path)
    return out


def read_dataset(root: str | Path, columns: Sequence[str] | None = None) -> Dataset:
    """The manifest and the frame table; with ``columns``, only those columns of it (in that order), each
    one refused with the file's name if the file lacks it."""
    root = Path(root)
    mpath, fpath = root / MANIFEST, root / FRAMES
    for p in (mpath, fpath):
        if not p.is_file():
            raise SourceLayoutError(p, None, "a dataset folder written by 'lsi convert'", "no such file")
    manifest = _read_json_object(mpath, "the manifest (a JSON object)")
    frames = _read_parquet(fpath, columns)
    return Dataset(root, manifest, frames)


def _read_json_object(path: Path, what: str) -> dict[str, Any]:
    """A UTF-8 JSON file holding one object, within the size and nesting limits, or a SourceLayoutError naming
    the line or byte."""
    check_file_size(path, "json_bytes", "a JSON file")
    data = path.read_bytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SourceLayoutError(path, data[: e.start].count(b"\n") + 1, "UTF-8 text",
                                f"byte 0x{data[e.start]:02x} at offset {e.start}") from None
    doc = load_json(text, path, "valid JSON of a reasonable size")
    if not isinstance(doc, dict):
        raise SourceLayoutError(path, None, what, f"a JSON {type(doc).__name__}")
    return doc


def _read_parquet(path: Path, columns: Sequence[str] | None = None, max_rows: int | None = None,
                  max_what: str = "") -> pa.Table:
    """A Parquet file's table (or those of its columns), its footer checked first (``core.footer``), then
    memory-mapped and fully validated (Parquet does not check that strings are UTF-8 on reading)."""
    with open_parquet(path, max_rows, max_what) as pf:
        if columns is not None:
            columns = list(dict.fromkeys(columns))
            have = set(pf.schema_arrow.names)
            missing = [c for c in columns if c not in have]
            if missing:
                raise SourceLayoutError(path, None, f"a table with column(s) {', '.join(map(repr, missing))}",
                                        f"none of that name ({len(have)} other columns)")
        table = pf.read() if columns is None else _read_columns(pf, columns)
        table.validate(full=True)
    return table


def _read_columns(pf: pq.ParquetFile, columns: list[str]) -> pa.Table:
    """The named columns, one at a time in this thread: a column's decoding buffers are freed before the next
    is read, and no reading thread keeps an allocator heap of its own (together about 90 MB less at 1M rows
    than reading them together with threads)."""
    parts = [pf.read(columns=[c], use_threads=False) for c in columns]
    schema = pa.schema([t.schema.field(0) for t in parts], metadata=pf.schema_arrow.metadata)
    return pa.Table.from_arrays([t.column(0) for t in parts], schema=schema)


# --------------------------------------------------------------------------- splits
def split_path(root: str | Path, name: str) -> Path:
    try:
        safe_name(name)
    except ArgumentTypeError as e:
        raise UsageError(f"bad split name {name!r}: {e}") from None
    return Path(root) / SPLITS / f"{name}.parquet"


def write_split(root: str | Path, name: str, image_ids: Sequence[str] | np.ndarray,
                split: Sequence[str] | np.ndarray, info: dict[str, Any], *, overwrite: bool = False,
                frames: pa.Table | None = None) -> Path:
    """Write splits/<name>.parquet atomically, its rows sorted by image_id; ``info`` (parameters and results)
    goes in its metadata."""
    path = split_path(root, name)
    if path.exists() and not overwrite:
        raise OutputExistsError(path)
    if not Path(root, FRAMES).is_file():
        raise SourceLayoutError(Path(root, FRAMES), None, "the dataset the split belongs to", "no such file")
    info = {**info, "dataset": {"frames_sha256": file_sha256(Path(root, FRAMES))}}
    table = pa.Table.from_arrays([pa.array(image_ids, pa.string()), pa.array(split, pa.string())],
                                 schema=split_schema())
    problems = check_split_table(table, frames)
    if problems:
        raise ValidationError([f"split {name!r}: {p}" for p in problems])
    meta = {"lsi_split": json.dumps({"name": name, **info}, sort_keys=False)}
    table = ordered(table, SPLIT_ORDER).replace_schema_metadata(meta)
    with atomic_file(path, overwrite=overwrite, lock=True) as tmp:
        write_table(table, tmp, SPLIT_ORDER, use_dictionary=dictionary_columns(table.schema))
    log.info("wrote %s: %d images", path, table.num_rows)
    return path


def file_sha256(path: Path) -> str:
    """Hex SHA-256 of a file (4 MiB blocks): a split records the frames.parquet it was made for."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            h.update(block)
    return h.hexdigest()


def read_split(root: str | Path, name: str) -> tuple[pa.Table, dict[str, Any]]:
    """A split table (image_id, split) and its recorded parameters (written by ``write_split``)."""
    path = split_path(root, name)
    if not path.is_file():
        raise LsiError(f"{path}: no split named {name!r} (make one with 'lsi split')")
    frames = footer_rows(Path(root, FRAMES))  # a split names each frame once: twice as many rows is no split
    cap, why = (None, "") if frames is None else (2 * frames + 1024, f"twice frames.parquet's {frames:,}, +1024")
    table = _read_parquet(path, max_rows=cap, max_what=why)
    fields = [(f.name, f.type) for f in table.schema]
    if [n for n, _ in fields] != ["image_id", "split"] or any(t not in (pa.string(), pa.large_string())
                                                                for _, t in fields):
        found = ", ".join(f"{n}: {t}" for n, t in fields) or "no columns"
        raise SourceLayoutError(path, None, "a split table of two string columns image_id, split", found)
    for col in ("image_id", "split"):
        if table.column(col).null_count:
            raise SourceLayoutError(path, col, "no missing values", f"{table.column(col).null_count} null(s)")
    raw = (table.schema.metadata or {}).get(b"lsi_split", b"{}")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SourceLayoutError(path, "metadata lsi_split", "the split's parameters as JSON (UTF-8)",
                                f"the byte at offset {e.start}") from None
    try:
        info = load_json(text, path, "the split's parameters as JSON")
    except SourceLayoutError as e:  # say where in the file: its metadata, not a line
        raise SourceLayoutError(path, "metadata lsi_split", e.expected, e.found) from None
    if not isinstance(info, dict):
        raise SourceLayoutError(path, "metadata lsi_split", "a JSON object", f"a JSON {type(info).__name__}")
    return table.replace_schema_metadata(None).cast(split_schema()), info
