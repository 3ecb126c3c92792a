"""Checks of a dataset folder -> a Report (findings plus numbers). Nothing here prints.

Integrity: manifest keys and schema version; frame schema, finite poses, unit and canonical quaternions,
unique ids, lat/lon ranges; image files (inside the folder, present, header readable, size as in the
table; only the header is read); depth files (inside, present, header readable); and, in
``validate_cameras``, intrinsics (COLMAP model, param count, focal > 0, principal point inside the image) and
one model and size per camera_id within a sequence. With a split, ``splitcheck`` adds the split's checks
and ``leakage`` the leakage analysis; ``report`` turns the Report into JSON and HTML.

Findings are 'error' (the data is wrong: exit 1), 'warning' (worth a look) or 'info' (a fact, e.g.
"poses only"). Messages name the row and the image_id so a user can find the culprit.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from lsi_tools.errors import SourceLayoutError
from lsi_tools.imagesize import image_size
from lsi_tools.schema import COLUMNS_BY_NAME, FRAME_COLUMNS, MANIFEST_FIELDS, SCHEMA_VERSION, pose_arrays

UNIT_TOL = 1e-6  # |norm(q) - 1| above this is not a unit quaternion
MAX_LISTED = 20  # per check, list this many rows by name and count the rest
REPORT_VERSION = 1


@dataclass(frozen=True)
class Finding:
    level: str   # error | warning | info
    code: str    # short stable key, e.g. 'non-unit-quaternion'
    message: str
    rows: tuple[int, ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {"level": self.level, "code": self.code, "message": self.message, "rows": list(self.rows)}


@dataclass
class Report:
    """Findings plus report sections (format: lsi_tools.report) and the inputs of their figures.

    ``plots`` holds arrays (positions, distances) that only the figures need; they stay out of the JSON.
    """

    root: str
    findings: list[Finding] = field(default_factory=list)
    sections: list[dict[str, Any]] = field(default_factory=list)
    plots: list[dict[str, Any]] = field(default_factory=list)
    split: str | None = None
    verdict: dict[str, Any] | None = None

    @property
    def errors(self) -> list[Finding]:
        return [f for f in self.findings if f.level == "error"]

    @property
    def ok(self) -> bool:
        return not self.errors

    def to_json(self) -> dict[str, Any]:
        levels = [f.level for f in self.findings]
        return {"lsi_report": REPORT_VERSION, "root": self.root, "split": self.split, "ok": self.ok,
                "counts": {k: levels.count(k) for k in ("error", "warning", "info")},
                "verdict": self.verdict, "findings": [f.to_json() for f in self.findings],
                "sections": self.sections}


def _rows_finding(level: str, code: str, what: str, rows: np.ndarray, ids: np.ndarray,
                  detail: list[str] | None = None) -> Finding:
    rows = np.flatnonzero(rows) if rows.dtype == bool else rows
    parts = []
    for k, r in enumerate(rows[:MAX_LISTED]):
        extra = f" ({detail[k]})" if detail else ""
        parts.append(f"row {int(r)} image_id {ids[r]!r}{extra}")
    more = f"; and {len(rows) - MAX_LISTED} more" if len(rows) > MAX_LISTED else ""
    msg = f"frames.parquet: {what} in {len(rows)} row(s): " + "; ".join(parts) + more
    return Finding(level, code, msg, tuple(int(r) for r in rows[:MAX_LISTED]))


def check_schema(frames: pa.Table) -> list[Finding]:
    out = []
    names = set(frames.column_names)
    for c in FRAME_COLUMNS:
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
    for extra in sorted(names - set(COLUMNS_BY_NAME)):
        out.append(Finding("warning", "unknown-column", f"frames.parquet: column {extra!r} is not in the schema"))
    return out


def check_frames(frames: pa.Table) -> list[Finding]:
    """Schema, finite poses, unit and canonical quaternions, unique ids, sane geo and sizes."""
    out = check_schema(frames)
    if any(f.level == "error" for f in out):
        return out  # the value checks below assume the schema holds
    ids = frames.column("image_id").to_numpy(zero_copy_only=False)
    q, t = pose_arrays(frames)
    finite = np.isfinite(q).all(1) & np.isfinite(t).all(1)
    if not finite.all():
        out.append(_rows_finding("error", "non-finite-pose", "NaN or infinite pose values", ~finite, ids))
    norm = np.linalg.norm(q, axis=1)
    bad = finite & (np.abs(norm - 1.0) > UNIT_TOL)
    if bad.any():
        detail = [f"norm {norm[r]:.9g}, expected 1 within {UNIT_TOL:g}" for r in np.flatnonzero(bad)]
        out.append(_rows_finding("error", "non-unit-quaternion", "non-unit quaternion", bad, ids, detail))
    neg = finite & (q[:, 0] < 0)
    if neg.any():
        out.append(_rows_finding("error", "non-canonical-quaternion", "quaternion with w < 0 (not canonical)",
                                 neg, ids))
    if pc.count_distinct(frames.column("image_id")).as_py() != frames.num_rows:
        counts = pc.value_counts(frames.column("image_id"))
        dup_vals = [v["values"].as_py() for v in counts if v["counts"].as_py() > 1]
        dup_rows = np.flatnonzero(np.isin(ids, dup_vals))
        out.append(_rows_finding("error", "duplicate-image-id", "duplicate image_id", dup_rows, ids))
    for name, lo, hi in (("lat", -90.0, 90.0), ("lon", -180.0, 180.0)):
        v = frames.column(name).to_numpy(zero_copy_only=False).astype(float)
        have = ~np.isnan(v)
        bad = have & ~((v >= lo) & (v <= hi))
        if bad.any():
            out.append(_rows_finding("error", f"bad-{name}", f"{name} outside [{lo}, {hi}]", bad, ids))
    for name in ("width", "height"):
        v = frames.column(name).to_numpy(zero_copy_only=False).astype(float)
        bad = ~np.isnan(v) & (v <= 0)
        if bad.any():
            out.append(_rows_finding("error", f"bad-{name}", f"non-positive image {name}", bad, ids))
    return out


def check_manifest(manifest: dict[str, Any]) -> list[Finding]:
    out = []
    for key, _typ, required, _doc in MANIFEST_FIELDS:
        if required and key not in manifest:
            out.append(Finding("error", "manifest-key", f"dataset.json: required key {key!r} is missing"))
    version = manifest.get("schema_version")
    if version is not None and str(version).split(".")[0] != SCHEMA_VERSION.split(".")[0]:
        out.append(Finding("error", "schema-version",
                           f"dataset.json: schema_version {version!r}, this tool reads {SCHEMA_VERSION}"))
    return out


def _escapes(rel: str) -> bool:
    """Lexical test (links into a source tree are allowed, so no resolve()): absolute or climbing out."""
    norm = os.path.normpath(rel)
    return os.path.isabs(rel) or norm == ".." or norm.startswith(".." + os.sep)


def check_images(frames: pa.Table, manifest: dict[str, Any], root: Path) -> list[Finding]:
    """Image files must exist, stay inside the folder, have a readable header and the size the table says.

    Only the header is read (JPEG SOF / PNG IHDR). A poses-only dataset is reported as such, not failed.
    """
    paths = frames.column("image_path")
    claimed = (manifest.get("images") or {}).get("mode", "none") != "none"
    if paths.null_count == len(paths):
        if claimed:
            return [Finding("error", "images-missing",
                            "dataset.json claims images but frames.parquet has no image_path")]
        return [Finding("info", "poses-only",
                        f"poses-only dataset: {frames.num_rows} frames without images (no image checks made)")]
    ids = frames.column("image_id").to_numpy(zero_copy_only=False)
    vals = paths.to_numpy(zero_copy_only=False)
    w = frames.column("width").to_numpy(zero_copy_only=False).astype(float)
    h = frames.column("height").to_numpy(zero_copy_only=False).astype(float)
    bad, sizes = _file_problems(vals, root)
    bad["size"] = [(r, f"{vals[r]} is {iw}x{ih}, frames.parquet says {w[r]:.0f}x{h[r]:.0f}")
                   for r, (iw, ih) in sizes.items()
                   if not (np.isnan(w[r]) or np.isnan(h[r])) and (iw, ih) != (w[r], h[r])]
    out = _file_findings(bad, ids, {
        "outside": ("image-path-outside", "image_path outside the dataset folder"),
        "missing": ("missing-image", "image file missing"),
        "unreadable": ("unreadable-image", "image header unreadable"),
        "size": ("image-size-mismatch", "image size differs from width/height")})
    if paths.null_count:
        out.append(Finding("warning", "some-without-image", f"{paths.null_count} frame(s) have no image_path"))
    return out


def check_depth(frames: pa.Table, root: Path) -> list[Finding]:
    """Depth maps named in depth_path must stay inside the folder, exist and have a readable header."""
    bad, _ = _file_problems(frames.column("depth_path").to_numpy(zero_copy_only=False), root)
    return _file_findings(bad, frames.column("image_id").to_numpy(zero_copy_only=False), {
        "outside": ("depth-path-outside", "depth_path outside the dataset folder"),
        "missing": ("missing-depth", "depth file missing"),
        "unreadable": ("unreadable-depth", "depth header unreadable")})


def _file_problems(vals: np.ndarray, root: Path) -> tuple[dict[str, list[tuple[int, str]]],
                                                          dict[int, tuple[int, int]]]:
    """Per row path (None skipped): outside / missing / unreadable problems, and the header size of the rest.

    File system work: one stat and one small read per file."""
    bad: dict[str, list[tuple[int, str]]] = {"outside": [], "missing": [], "unreadable": []}
    sizes: dict[int, tuple[int, int]] = {}
    for r, p in enumerate(vals):
        if p is None:
            continue
        if _escapes(p):
            bad["outside"].append((r, p))
        elif not (root / p).is_file():
            bad["missing"].append((r, p))
        else:
            try:
                sizes[r] = image_size(root / p)
            except SourceLayoutError as e:
                bad["unreadable"].append((r, f"{p}: {e.found or e.expected}"))
    return bad, sizes


def _file_findings(bad: dict[str, list[tuple[int, str]]], ids: np.ndarray,
                   what: dict[str, tuple[str, str]]) -> list[Finding]:
    """One error finding per kind of problem that occurred, naming its rows."""
    return [_rows_finding("error", code, text, np.array([r for r, _ in bad[k]]), ids, [d for _, d in bad[k]])
            for k, (code, text) in what.items() if bad[k]]


def validate_dataset(root: str | Path, split: str | None = None) -> Report:
    """Integrity checks of a dataset folder; with ``split``, also that split's checks and its leakage."""
    from lsi_tools.io import read_dataset

    ds = read_dataset(root)
    report = Report(str(root), split=split)
    report.findings += check_manifest(ds.manifest)
    report.findings += check_frames(ds.frames)
    if any(f.code in ("missing-column", "column-type") for f in report.findings):
        return report  # nothing below can trust the columns
    report.findings += check_images(ds.frames, ds.manifest, ds.root)
    report.findings += check_depth(ds.frames, ds.root)
    from lsi_tools.validate_cameras import check_cameras, check_intrinsics

    report.findings += check_intrinsics(ds.frames)
    per_image = bool((ds.manifest.get("intrinsics") or {}).get("per_image", False))
    report.findings += check_cameras(ds.frames, per_image_intrinsics=per_image)
    from lsi_tools.splitcheck import map_plot, overview_section, split_and_leakage

    report.sections.append(overview_section(ds.frames, ds.manifest))
    if split is None:
        report.plots.append(map_plot("overview", ds.frames, np.full(ds.frames.num_rows, "frames", dtype=object)))
        if ds.split_names():
            report.findings.append(Finding("info", "splits-available",
                                           f"splits: {', '.join(ds.split_names())} (check one with --split NAME)"))
        return report
    if report.errors:  # distances on NaN or non-unit poses would crash or mislead
        report.findings.append(Finding("info", "split-skipped",
                                       f"split {split!r} and leakage not assessed: fix the errors above first"))
        return report
    split_and_leakage(report, ds.frames, ds.root, split)
    return report
