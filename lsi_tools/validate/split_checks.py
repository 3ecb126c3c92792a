"""Checks of one named split against its frame table, and the counts and map data the report shows
(also the dataset-wide overview section).

A split is sound when every image id it names is a frame, every capture location sits in exactly one
split, ceiling cameras are left out (or knowingly kept), and a spatial split keeps its promised gap.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from lsi_tools.core.checked import made_for_other_frames
from lsi_tools.core.checks import MAX_LISTED, Finding, check_split_info, check_split_table
from lsi_tools.core.geometry import optical_axis
from lsi_tools.core.io import read_split
from lsi_tools.core.schema import SPLIT_NAMES, pose_arrays
from lsi_tools.split import leakage, locations, nearest_same_floor
from lsi_tools.validate.findings import Report
from lsi_tools.validate.pictures import pictures_plot

NO_SPLIT = "(none)"  # column label of frames that are in no split


def split_labels(frames: pa.Table, table: pa.Table) -> np.ndarray:
    """The split label of every frame row ('' where the split does not name the image)."""
    pos = pc.index_in(frames.column("image_id"), value_set=table.column("image_id"))
    pos = pos.to_numpy(zero_copy_only=False)
    labels = np.full(frames.num_rows, "", dtype=object)
    have = ~np.isnan(pos.astype(float))
    labels[have] = table.column("split").to_numpy(zero_copy_only=False)[pos[have].astype(np.int64)]
    return labels


def crosstab(keys: np.ndarray, labels: np.ndarray) -> tuple[list[str], list[str], np.ndarray]:
    """Counts of (key, label) pairs: sorted keys, labels in SPLIT_NAMES order (then NO_SPLIT), matrix."""
    lab = np.where(labels == "", NO_SPLIT, labels).astype(str)
    cols = [s for s in (*SPLIT_NAMES, NO_SPLIT) if np.any(lab == s)]
    k_u, k_i = np.unique(keys.astype(str), return_inverse=True)
    k_i = k_i.ravel()
    m = np.zeros((len(k_u), len(cols)), dtype=np.int64)
    for j, c in enumerate(cols):  # a handful of split names
        m[:, j] = np.bincount(k_i[lab == c], minlength=len(k_u))
    return [str(k) for k in k_u], cols, m


def count_table(title: str, key_name: str, keys: np.ndarray, labels: np.ndarray) -> dict[str, Any]:
    rows, cols, m = crosstab(keys, labels)
    return {"title": title, "columns": [key_name, *cols, "all"],
            "rows": [[r, *map(int, m[i]), int(m[i].sum())] for i, r in enumerate(rows)]}


def map_plot(section: str, frames: pa.Table, labels: np.ndarray) -> dict[str, Any]:
    """Inputs of the top-down map: camera centres and viewing directions (x, y) with their labels."""
    q, t = pose_arrays(frames)
    out = {"section": section, "kind": "map", "xy": t[:, :2], "dir": optical_axis(q)[:, :2],
           "labels": np.where(labels == "", NO_SPLIT, labels).astype(str)}
    if frames.column("lat").null_count < frames.num_rows:  # geo-referenced: the map gets a lat/lon graticule
        out["latlon"] = np.stack([frames.column(c).to_numpy(zero_copy_only=False).astype(float)
                                  for c in ("lat", "lon")], 1)
    return out


def _location_findings(frames: pa.Table, labels: np.ndarray, row_loc: np.ndarray, loc_ids: np.ndarray,
                       name: str) -> list[Finding]:
    out = []
    n_splits = sum((np.bincount(row_loc[labels == s], minlength=len(loc_ids)) > 0).astype(int)
                   for s in SPLIT_NAMES)
    two = np.flatnonzero(n_splits > 1)
    if len(two):
        listed = ", ".join(str(loc_ids[i]) for i in two[:MAX_LISTED])
        out.append(Finding("error", "location-in-two-splits",
                           f"split {name!r}: {len(two)} location(s) have images in more than one split: {listed}"))
    ceiling = frames.column("is_ceiling").to_numpy(zero_copy_only=False).astype(bool)
    n_ceil_in = int(np.sum(ceiling & (labels != "")))
    if n_ceil_in:
        out.append(Finding("warning", "ceiling-in-split",
                           f"split {name!r}: {n_ceil_in} ceiling image(s) are in the split (kept on purpose?)"))
    elif ceiling.any():
        out.append(Finding("info", "ceiling-excluded",
                           f"split {name!r}: {int(ceiling.sum())} ceiling image(s) left out of the split"))
    loose = np.flatnonzero(~ceiling & (labels == ""))
    if len(loose):
        ids = frames.column("image_id").to_numpy(zero_copy_only=False)
        listed = ", ".join(repr(ids[r]) for r in loose[:MAX_LISTED])
        out.append(Finding("warning", "not-in-split",
                           f"split {name!r}: {len(loose)} non-ceiling image(s) are in no split: {listed}"))
    for s in ("train", "test"):
        if not np.any(labels == s):
            out.append(Finding("error", f"no-{s}", f"split {name!r}: no {s} images"))
    return out


def check_split(frames: pa.Table, table: pa.Table, info: dict[str, Any], name: str
                ) -> tuple[list[Finding], dict[str, Any], list[dict[str, Any]], np.ndarray]:
    """Findings, the 'split' report section, its plot inputs, and the label of every frame row."""
    info_problems = check_split_info(info) if info is not None else []
    problems = check_split_table(table, frames) + info_problems
    findings = [Finding("error", "split-table", f"splits/{name}.parquet: {p}") for p in problems]
    if info_problems or not isinstance(info, dict):
        info = {}  # refused above; the checks below read only well-formed metadata
    labels = split_labels(frames, table)
    loc = locations(frames)
    findings += _location_findings(frames, labels, loc.row_loc, loc.ids, name)
    loc_label = np.full(len(loc.ids), "", dtype=object)
    loc_label[loc.row_loc[labels != ""]] = labels[labels != ""]
    d = nearest_same_floor(loc.centre[loc_label == "train"], loc.centre[loc_label == "test"])
    d = d[np.isfinite(d)]
    dmin = float(d.min()) if len(d) else None
    gap = (info.get("params") or {}).get("min_gap_m")
    if gap is not None and dmin is not None and dmin < gap:
        findings.append(Finding("error", "min-gap-violated",
                                f"split {name!r}: a test location is {dmin:.3f} m from a training location; "
                                f"the split promises at least {gap:g} m"))
    cam = frames.column("camera_id").to_numpy(zero_copy_only=False)
    seq = frames.column("sequence").to_numpy(zero_copy_only=False)
    dist = {"smallest_train_test_location_m": None if dmin is None else round(dmin, 4),
            "median_test_to_train_location_m": round(float(np.median(d)), 4) if len(d) else None}
    section = {
        "id": "split", "title": f"Split {name!r}",
        "text": [f"parameters: {info.get('params', {})}",
                 "Distances between locations use their centres (mean camera centre), on the same floor."],
        "tables": [
            count_table("Images per camera and split", "camera", cam, labels),
            count_table("Images per sequence and split", "sequence", seq, labels),
            count_table("Locations per split", "", np.full(len(loc.ids), "locations"), loc_label),
            {"title": "Train-test distance (locations)", "columns": ["statistic", "value (m)"],
             "rows": [["smallest", dist["smallest_train_test_location_m"]],
                      ["median, test location to nearest training location",
                       dist["median_test_to_train_location_m"]]]},
        ],
        "figures": [],
        "data": {"name": name, "info": info, **dist},
    }
    plots = [map_plot("split", frames, labels),
             {"section": "split", "kind": "bars", "table": 0, "title": "Images per camera"},
             {"section": "split", "kind": "bars", "table": 1, "title": "Images per sequence"}]
    return findings, section, plots, labels


def overview_section(frames: pa.Table, manifest: dict[str, Any]) -> dict[str, Any]:
    """Dataset-wide counts (the 'overview' section)."""
    n = {c: len(pc.unique(frames.column(c))) for c in ("location_id", "sequence", "camera_id", "scene")}
    ceiling = int(pc.sum(frames.column("is_ceiling")).as_py() or 0)
    with_img = frames.num_rows - frames.column("image_path").null_count
    rows = [["frames", frames.num_rows], ["locations", n["location_id"]], ["sequences", n["sequence"]],
            ["cameras", n["camera_id"]], ["scenes", n["scene"]], ["ceiling images", ceiling],
            ["frames with an image", with_img]]
    georef = manifest.get("georef")
    text = [f"source format: {(manifest.get('source') or {}).get('format')}; "
            f"geo-referenced: {'yes, ' + str(georef.get('crs')) if georef else 'no'}"]
    if georef:
        text.append(f"vertical datum: {georef.get('vertical_datum', 'unknown')}. {georef.get('doc', '')}".strip())
    tables = [{"title": "Counts", "columns": ["what", "count"], "rows": rows}]
    rigs = _rig_rows(manifest)
    if rigs:
        tables.append({"title": "Rigs (rig_from_cam recovered or given per sequence)",
                       "columns": ["rig", "cameras", "largest deviation from rigidity (m)",
                                   "largest deviation from rigidity (deg)"], "rows": rigs})
    return {"id": "overview", "title": f"Dataset {manifest.get('name', '')!r}".strip(), "text": text,
            "tables": tables, "figures": [], "data": {**{r[0]: r[1] for r in rows}, "rigs": rigs}}


def _rig_rows(manifest: dict[str, Any]) -> list[list[Any]]:
    """One row per rig of the manifest; deviations only where the converter measured them (NavVis)."""
    out = []
    for name, rig in (manifest.get("rigs") or {}).items():
        if not isinstance(rig, dict):
            continue
        out.append([name, len(rig.get("cameras") or {}), rig.get("max_deviation_m", "given, not measured"),
                    rig.get("max_deviation_deg", "given, not measured")])
    return out


def split_and_leakage(report: Report, frames: pa.Table, root: Path, name: str) -> None:
    """Add the split's findings and section, then (if nothing is broken) the leakage section and verdict."""
    table, info = read_split(root, name)
    unusable = [p for p in check_split_table(table, None) if "column" in p]
    if unusable:  # not a split table at all: nothing below can read it
        report.findings.append(Finding("error", "split-table", f"splits/{name}.parquet: {unusable[0]}"))
        return
    if not isinstance(info, dict):
        info = {}
    found, section, plots, labels = check_split(frames, table, info, name)
    if made_for_other_frames(root, info):  # as every other command refuses it (core.checked.open_split)
        found.append(Finding("error", "split-stale", f"splits/{name}.parquet was made for another frames.parquet "
                             f"than the one in {root} (converted again since?); make the split again with "
                             f"'lsi split {root} --name {name} ...'"))
    report.findings += found
    report.sections.append(section)
    report.plots += plots
    if any(f.level == "error" for f in report.findings):
        # Leakage numbers on broken poses or a broken split would mislead.
        report.findings.append(Finding("info", "leakage-skipped", "leakage not assessed: fix the errors first"))
        return
    q, t = pose_arrays(frames)
    loc = locations(frames)
    cam = frames.column("camera_id").to_numpy(zero_copy_only=False).astype(str)
    lk = leakage.analyse(q, t, cam, loc.row_loc, loc.centre, labels)
    ids = frames.column("image_id").to_numpy(zero_copy_only=False)
    report.sections.append(leakage.to_section(lk, ids))
    report.sections.append({"id": "pictures", "title": "Pictures", "text": [], "tables": [], "figures": []})
    report.plots.append(pictures_plot(frames, root, labels, lk.test_rows, lk.train_rows[lk.nearest.index],
                                      lk.nearest.dist_m))
    report.verdict = lk.verdict
    report.plots.append({"section": "leakage", "kind": "hist", "values": lk.nearest.dist_m,
                         "title": "Test image to nearest training image", "xlabel": "distance (m)",
                         "mark": leakage.DUP_M})
    level = "warning" if lk.verdict["level"] in ("high", "medium") else "info"
    report.findings.append(Finding(level, f"leakage-{lk.verdict['level']}", lk.verdict["line"]))
