"""Checks of a dataset folder -> a Report (findings plus numbers). Nothing here prints.

Integrity: the table checks of ``core.checks`` (manifest keys and schema version; frame schema, finite
poses, unit and canonical quaternions, unique ids, lat/lon ranges); image files (inside the folder, present,
header readable, size as in the table; only the header is read); depth files (inside, present, header
readable); and, in ``validate.cameras``, intrinsics (COLMAP model, param count, focal > 0, principal point
inside the image) and one model and size per camera_id within a sequence. With a split,
``validate.split_checks`` adds the split's checks and the leakage analysis (``split.leakage``);
``validate.report`` turns the Report into JSON and HTML.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from lsi_tools.core.checks import Finding, check_frames, check_manifest, path_escapes, rows_finding
from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.core.imagesize import image_size
from lsi_tools.core.io import read_dataset
from lsi_tools.core.limits import limit
from lsi_tools.validate.cameras import check_cameras, check_intrinsics
from lsi_tools.validate.findings import Report
from lsi_tools.validate.split_checks import map_plot, overview_section, split_and_leakage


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
        "missing": ("missing-image", "image file missing"),
        "unreadable": ("unreadable-image", "image header unreadable"),
        "size": ("image-size-mismatch", "image size differs from width/height")})
    cap = limit("pixels")
    big = np.array(sorted(r for r, (iw, ih) in sizes.items() if iw * ih > cap), dtype=np.int64)
    if len(big):  # lsi prepare/train refuse to decode them; the data itself may be fine
        out.append(rows_finding("warning", "image-over-pixel-limit",
                                f"image over the pixel limit of {cap:,} (set LSI_LIMIT_PIXELS to decode it)",
                                big, ids, [f"{vals[r]} is {sizes[r][0]}x{sizes[r][1]}" for r in big]))
    if paths.null_count:
        out.append(Finding("warning", "some-without-image", f"{paths.null_count} frame(s) have no image_path"))
    return out


def check_depth(frames: pa.Table, root: Path) -> list[Finding]:
    """Depth maps named in depth_path must stay inside the folder, exist and have a readable header."""
    bad, _ = _file_problems(frames.column("depth_path").to_numpy(zero_copy_only=False), root)
    return _file_findings(bad, frames.column("image_id").to_numpy(zero_copy_only=False), {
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
        if path_escapes(p):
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
    return [rows_finding("error", code, text, np.array([r for r, _ in bad[k]]), ids, [d for _, d in bad[k]])
            for k, (code, text) in what.items() if bad[k]]


def validate_dataset(root: str | Path, split: str | None = None) -> Report:
    """Integrity checks of a dataset folder; with ``split``, also that split's checks and its leakage."""
    ds = read_dataset(root)
    report = Report(str(root), split=split)
    report.findings += check_manifest(ds.manifest)
    if any(f.code in ("manifest-type", "manifest-value") for f in report.findings):
        return report  # the overview and the checks below read these keys
    report.findings += check_frames(ds.frames)
    if any(f.code in ("missing-column", "column-type") for f in report.findings):
        return report  # nothing below can trust the columns
    report.findings += check_images(ds.frames, ds.manifest, ds.root)
    report.findings += check_depth(ds.frames, ds.root)
    report.findings += check_intrinsics(ds.frames)
    per_image = bool((ds.manifest.get("intrinsics") or {}).get("per_image", False))
    report.findings += check_cameras(ds.frames, per_image_intrinsics=per_image)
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
