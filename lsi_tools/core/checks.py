"""Pure checks of the tables a dataset folder holds: frame schema and values, manifest keys, split tables.

They live below ``io`` so that writing (and reading) a dataset checks it without importing the report
layer; ``lsi validate`` runs the same checks and adds file, camera and split checks on top
(``lsi_tools.validate``). A check returns ``Finding``s ('error' = the data is wrong, 'warning', 'info');
messages name the row and the image_id so a user can find the culprit.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from lsi_tools.core.columns import StringColumn
from lsi_tools.core.schema import (
    COLUMNS_BY_NAME,
    FRAME_COLUMNS,
    MANIFEST_FIELDS,
    SCHEMA_VERSION,
    SPLIT_NAMES,
)

UNIT_TOL = 1e-6  # |norm(q) - 1| above this is not a unit quaternion
MAX_LISTED = 20  # per check, list this many rows by name and count the rest


@dataclass(frozen=True)
class Finding:
    level: str   # error | warning | info
    code: str    # short stable key, e.g. 'non-unit-quaternion'
    message: str
    rows: tuple[int, ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {"level": self.level, "code": self.code, "message": self.message, "rows": list(self.rows)}


def rows_finding(level: str, code: str, what: str, rows: np.ndarray, ids: np.ndarray | StringColumn,
                  detail: list[str] | None = None) -> Finding:
    rows = np.flatnonzero(rows) if rows.dtype == bool else rows
    parts = []
    for k, r in enumerate(rows[:MAX_LISTED]):
        extra = f" ({detail[k]})" if detail else ""
        parts.append(f"row {int(r)} image_id {ids[r]!r}{extra}")
    more = f"; and {len(rows) - MAX_LISTED} more" if len(rows) > MAX_LISTED else ""
    msg = f"frames.parquet: {what} in {len(rows)} row(s): " + "; ".join(parts) + more
    return Finding(level, code, msg, tuple(int(r) for r in rows[:MAX_LISTED]))


def check_schema(frames: pa.Table, columns: Sequence[str] | None = None) -> list[Finding]:
    """Every schema column present with its type and (if required) no nulls; with ``columns``, only those
    (a table read with ``read_dataset(columns=...)``), and then other columns are not reported."""
    out = []
    names = set(frames.column_names)
    wanted = FRAME_COLUMNS if columns is None else [c for c in FRAME_COLUMNS if c.name in set(columns)]
    for c in wanted:
        if c.name not in names:
            out.append(Finding("error", "missing-column", f"frames.parquet: column {c.name!r} is missing"))
        elif not frames.schema.field(c.name).type.equals(c.type):
            out.append(Finding("error", "column-type",
                               f"frames.parquet: column {c.name!r} has type {frames.schema.field(c.name).type}, "
                               f"expected {c.type}"))
        elif not c.nullable and frames.column(c.name).null_count:
            out.append(Finding("error", "null-in-required",
                               f"frames.parquet: column {c.name!r} has {frames.column(c.name).null_count} "
                               "null value(s); it is required"))
    for extra in sorted(names - set(COLUMNS_BY_NAME)) if columns is None else ():
        out.append(Finding("warning", "unknown-column", f"frames.parquet: column {extra!r} is not in the schema"))
    return out


def check_frames(frames: pa.Table, columns: Sequence[str] | None = None) -> list[Finding]:
    """Schema, finite poses, unit and canonical quaternions, unique ids, sane geo and sizes.

    With ``columns`` (which must include image_id, the name every message gives), only those columns are
    expected and only their values are checked: a partial read is checked as far as it goes.
    """
    out = check_schema(frames, columns)
    if any(f.level == "error" for f in out):
        return out  # the value checks below assume the schema holds
    have = set(frames.column_names) if columns is None else set(columns) & set(frames.column_names)
    ids = StringColumn(frames.column("image_id"))  # strings made only for the rows a message names
    out += _pose_findings(frames, have, ids)
    if len(pc.unique(frames.column("image_id"))) != frames.num_rows:  # unique: twice as fast as count_distinct
        counts = pc.value_counts(frames.column("image_id"))
        dup_vals = [v["values"].as_py() for v in counts if v["counts"].as_py() > 1]
        dup_rows = np.flatnonzero(pc.is_in(frames.column("image_id"), value_set=pa.array(dup_vals, pa.string()))
                                  .to_numpy(zero_copy_only=False))
        out.append(rows_finding("error", "duplicate-image-id", "duplicate image_id", dup_rows, ids))
    for name, lo, hi in (("lat", -90.0, 90.0), ("lon", -180.0, 180.0), ("geo_height", -np.inf, np.inf)):
        if name not in have:
            continue
        col = frames.column(name)
        v = col.to_numpy(zero_copy_only=False).astype(float)
        ok = ~col.is_null().to_numpy(zero_copy_only=False)  # null = not geo-referenced; NaN = broken
        bad = ok & ~((v >= lo) & (v <= hi))
        if bad.any():
            out.append(rows_finding("error", f"bad-{name}", f"{name} not finite or outside [{lo}, {hi}]", bad,
                                    ids))
    out += _name_findings(frames, ids, have)
    for name in ("image_path", "depth_path"):
        if name not in have:
            continue
        bad = paths_escaping(frames.column(name))
        if bad.any():
            out.append(rows_finding("error", f"{name.replace('_', '-')}-outside",
                                    f"{name} not a relative path inside the dataset folder", bad, ids))
    for name in ("width", "height"):
        if name not in have:
            continue
        v = frames.column(name).to_numpy(zero_copy_only=False).astype(float)
        bad = ~np.isnan(v) & (v <= 0)
        if bad.any():
            out.append(rows_finding("error", f"bad-{name}", f"non-positive image {name}", bad, ids))
    if "upright_quarter_turns" in have:
        turns = frames.column("upright_quarter_turns").to_numpy(zero_copy_only=False).astype(float)
        bad = ~np.isnan(turns) & ((turns < 0) | (turns > 3))  # np.rot90 k: 0..3 (null for ceiling cameras)
        if bad.any():
            out.append(rows_finding("error", "bad-upright-quarter-turns", "upright_quarter_turns outside 0..3", bad,
                                    ids))
    return out


def _pose_findings(frames: pa.Table, have: set[str], ids: StringColumn) -> list[Finding]:
    """Finite values in the pose columns present; unit, canonical quaternions."""
    out = []
    q = t = None
    if "world_from_cam_q" in have:
        q = frames.column("world_from_cam_q").combine_chunks().flatten().to_numpy(zero_copy_only=False).reshape(-1, 4)
    if "world_from_cam_t" in have:
        t = frames.column("world_from_cam_t").combine_chunks().flatten().to_numpy(zero_copy_only=False).reshape(-1, 3)
    finite = np.ones(frames.num_rows, dtype=bool)
    for arr in (q, t):
        if arr is not None:
            finite &= np.isfinite(arr).all(1)
    if not finite.all():
        out.append(rows_finding("error", "non-finite-pose", "NaN or infinite pose values", ~finite, ids))
    if q is None:
        return out
    norm = np.linalg.norm(q, axis=1)
    bad = finite & (np.abs(norm - 1.0) > UNIT_TOL)
    if bad.any():
        detail = [f"norm {norm[r]:.9g}, expected 1 within {UNIT_TOL:g}" for r in np.flatnonzero(bad)]
        out.append(rows_finding("error", "non-unit-quaternion", "non-unit quaternion", bad, ids, detail))
    neg = finite & (q[:, 0] < 0)
    if neg.any():
        out.append(rows_finding("error", "non-canonical-quaternion", "quaternion with w < 0 (not canonical)",
                                 neg, ids))
    return out


# Names that become parts of paths and ids in every export. scene, camera_id and sequence are one path
# component each (sequence may be '' for a single-camera source); image_id and location_id are '/'-joined
# components. None may be '.' or '..', be empty (but sequence), hold a control character or a backslash.
# Simple regexes only: a bounded repetition such as {1,200} makes RE2 build a large automaton, slow on 1M ids.
_BAD_CHARS = r"[\x00-\x1f\\]"
_BAD_PARTS = r"(^|/)\.\.?(/|$)|^/|/$|//"
MAX_NAME_BYTES = 200
MAX_ID_BYTES = 4000


def _bad_names(col: pa.ChunkedArray, component: bool, may_be_empty: bool) -> np.ndarray:
    enc = pc.dictionary_encode(col).combine_chunks() if component else None  # few distinct values: once each
    vals = enc.dictionary if enc is not None else col.combine_chunks()
    bad = pc.or_(pc.match_substring_regex(vals, _BAD_CHARS), pc.match_substring_regex(vals, _BAD_PARTS))
    size = pc.binary_length(vals)
    bad = pc.or_(bad, pc.greater(size, MAX_NAME_BYTES if component else MAX_ID_BYTES))
    if component:
        bad = pc.or_(bad, pc.match_substring(vals, "/"))
    if not may_be_empty:
        bad = pc.or_(bad, pc.equal(size, 0))
    out = bad.to_numpy(zero_copy_only=False)
    return out[enc.indices.to_numpy(zero_copy_only=False)] if enc is not None else out


def _name_findings(frames: pa.Table, ids: StringColumn, have: set[str]) -> list[Finding]:
    out = []
    same = "location_id" in have and frames.column("location_id").equals(frames.column("image_id"))
    for name, component, empty in (("scene", True, False), ("camera_id", True, False), ("sequence", True, True),
                                   ("image_id", False, False), ("location_id", False, False)):
        if name not in have or (name == "location_id" and same):  # one image per location: checked once
            continue
        bad = _bad_names(frames.column(name), component, empty)
        if bad.any():
            out.append(rows_finding("error", f"bad-{name.replace('_', '-')}", f"{name} that is not a safe name "
                                    "(empty, '..', '/' at an end, control characters or too long)", bad, ids))
    if "source_split" not in have:
        return out
    src = frames.column("source_split")
    odd = pc.and_kleene(pc.invert(pc.is_in(src, value_set=pa.array(list(SPLIT_NAMES)))), pc.is_valid(src))
    if pc.any(odd).as_py():
        out.append(rows_finding("error", "bad-source-split", f"source_split other than {', '.join(SPLIT_NAMES)}",
                                odd.to_numpy(zero_copy_only=False).astype(bool), ids))
    return out


def paths_escaping(col: pa.ChunkedArray | pa.Array) -> np.ndarray:
    """``path_escapes`` of every non-null value, as a bool array. Only values that could escape are looked at
    one by one: empty, starting with '.' or '/', holding '/.' (a '.' or '..' component) or a NUL."""
    if not len(col):
        return np.zeros(0, dtype=bool)
    suspect = pc.equal(pc.binary_length(col), 0)
    for test in (pc.starts_with(col, "."), pc.starts_with(col, "/"), pc.match_substring(col, "/."),
                 pc.match_substring(col, "\x00")):
        suspect = pc.or_(suspect, test)
    rows = np.flatnonzero(pc.fill_null(suspect, False).to_numpy(zero_copy_only=False))
    out = np.zeros(len(col), dtype=bool)
    if len(rows):
        vals = pc.take(col, pa.array(rows)).to_pylist()
        out[rows] = [path_escapes(v) for v in vals]
    return out


def path_escapes(rel: str) -> bool:
    """Lexical test (links into a source tree are allowed, so no resolve()): absolute, climbing out, or NUL."""
    norm = os.path.normpath(rel)
    return (not rel or "\x00" in rel or os.path.isabs(rel) or norm == ".." or norm.startswith(".." + os.sep)
            or norm == ".")


_JSON_TYPES: dict[str, type] = {"string": str, "object": dict, "array": list, "null": type(None)}


def check_manifest(manifest: Any) -> list[Finding]:
    """Required keys present, each value of its JSON type, the schema's major version."""
    if not isinstance(manifest, dict):
        return [Finding("error", "manifest-type", f"dataset.json: expected a JSON object, found "
                                                  f"{type(manifest).__name__}")]
    out = []
    for key, typ, required, _doc in MANIFEST_FIELDS:
        if key not in manifest:
            if required:
                out.append(Finding("error", "manifest-key", f"dataset.json: required key {key!r} is missing"))
            continue
        kinds = tuple(_JSON_TYPES[k] for k in typ.split("|"))
        if not isinstance(manifest[key], kinds):
            out.append(Finding("error", "manifest-value", f"dataset.json: {key!r} should be {typ}, found "
                                                          f"{type(manifest[key]).__name__}"))
    version = manifest.get("schema_version")
    if isinstance(version, str) and version.split(".")[0] != SCHEMA_VERSION.split(".")[0]:
        out.append(Finding("error", "schema-version",
                           f"dataset.json: schema_version {version!r}, this tool reads {SCHEMA_VERSION}"))
    return out


def check_split_info(info: Any) -> list[str]:
    """The split's lsi_split metadata, as far as readers use it: an object whose 'params', 'achieved' and
    'dataset' are objects, with finite numbers in 'params' (a hand-edited or foreign file crashed readers)."""
    if not isinstance(info, dict):
        return [f"metadata lsi_split should be a JSON object, found {type(info).__name__}"]
    out = [f"metadata lsi_split: {k!r} should be an object, found {type(info[k]).__name__}"
           for k in ("params", "achieved", "dataset") if info.get(k) is not None and not isinstance(info[k], dict)]
    params = info["params"] if isinstance(info.get("params"), dict) else {}
    out += [f"metadata lsi_split: params.{k} = {v!r} is not a finite number" for k, v in params.items()
            if isinstance(v, float) and not np.isfinite(v)]
    return out


def check_split_table(table: pa.Table, frames: pa.Table | None) -> list[str]:
    """A split table: string columns image_id and split, unique ids, known labels, ids that are frames."""
    return split_rows(table, frames)[0]


def split_rows(table: pa.Table, frames: pa.Table | None) -> tuple[list[str], np.ndarray | None]:
    """``check_split_table``'s problems and, when there are none and ``frames`` is given, the row in ``frames``
    of every split row (one hash lookup serves both: with every id found, a repeated id is a repeated row)."""
    for col in ("image_id", "split"):
        if col not in table.column_names:
            return [f"no column {col!r} (columns: {', '.join(table.column_names) or 'none'}): not an lsi split"], None
        if not pa.types.is_string(table.schema.field(col).type) and not pa.types.is_large_string(
                table.schema.field(col).type):
            return [f"column {col!r} has type {table.schema.field(col).type}, expected string"], None
        if table.column(col).null_count:
            return [f"column {col!r} has {table.column(col).null_count} null value(s)"], None
    problems = []
    ids = table.column("image_id")
    if not len(ids):
        problems.append("no rows: the split names no image")
    rows = missing = None
    if frames is not None:
        at = pc.index_in(ids, value_set=frames.column("image_id"))
        missing = at.null_count
        if not missing:
            rows = at.to_numpy(zero_copy_only=False).astype(np.int64)
    if rows is not None:
        repeated = len(rows) > 0 and int(np.bincount(rows).max()) > 1
    else:
        repeated = len(pc.unique(ids)) != len(ids)
    if repeated:
        problems.append("an image_id appears more than once")
    values = set(pc.unique(table.column("split")).to_pylist())
    bad = values - set(SPLIT_NAMES)
    if bad:
        problems.append(f"unknown split values {sorted(bad)} (expected {', '.join(SPLIT_NAMES)})")
    if missing:
        problems.append(f"{missing} image_id(s) are not in frames.parquet")
    return problems, rows if not problems else None
