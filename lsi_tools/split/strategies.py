"""Split strategies: pure functions from a frame table to one label per image.

All strategies work on capture locations (every camera of a rig shot shares the split). Ceiling cameras
are left out of the split unless ``keep_ceiling``. Distances between locations use their centres (mean
camera centre); locations whose heights differ by more than ``FLOOR_DZ`` are on different floors and
never count as near one another.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from lsi_tools.core.errors import LsiError, UsageError
from lsi_tools.split.locations import FLOOR_DZ, Locations, locations, nearest_same_floor

SAME_PLACE = 0.25     # m: closer locations (e.g. the trolley standing still) always share a split
FRACTION_TOL = 0.02   # spatial split: |achieved - requested| test fraction stays within this


@dataclass(frozen=True)
class SplitResult:
    image_ids: np.ndarray  # images in the split (ceiling cameras left out unless kept)
    labels: np.ndarray     # 'train' | 'test' | 'buffer' | 'val'
    info: dict[str, Any]   # parameters and what was achieved


def _groups(centre: np.ndarray) -> np.ndarray:
    """Component id per location: locations closer than SAME_PLACE (transitively) form one group."""
    n = len(centre)
    pairs = cKDTree(centre).query_pairs(SAME_PLACE, output_type="ndarray")
    if len(pairs) == 0:
        return np.arange(n)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def _summary(loc: Locations, loc_label: np.ndarray, used_rows: np.ndarray, row_labels: np.ndarray
             ) -> dict[str, Any]:
    counts_img = {s: int(np.sum(row_labels == s)) for s in ("train", "val", "test", "buffer")}
    counts_loc = {s: int(np.sum(loc_label == s)) for s in ("train", "val", "test", "buffer")}
    train, test = loc.centre[loc_label == "train"], loc.centre[loc_label == "test"]
    d = nearest_same_floor(train, test)
    n_loc = int(np.sum(loc_label != ""))
    return {
        "images": {k: v for k, v in counts_img.items() if v},
        "locations": {k: v for k, v in counts_loc.items() if v},
        "test_fraction_locations": counts_loc["test"] / n_loc if n_loc else 0.0,
        "min_train_test_distance_m": float(d.min()) if len(d) else None,
        "median_test_to_train_distance_m": float(np.median(d)) if len(d) else None,
    }


def _finish(frames: pa.Table, loc: Locations, loc_label: np.ndarray, keep_ceiling: bool,
            params: dict[str, Any], extra: dict[str, Any] | None = None) -> SplitResult:
    row_label = loc_label[loc.row_loc]
    keep = row_label != ""
    ceiling = frames.column("is_ceiling").to_numpy(zero_copy_only=False).astype(bool)
    n_ceiling = int(np.sum(keep & ceiling))
    if not keep_ceiling:
        keep &= ~ceiling
    ids = frames.column("image_id").to_numpy(zero_copy_only=False)
    achieved = _summary(loc, loc_label, keep, row_label[keep])
    achieved["ceiling_images_dropped"] = 0 if keep_ceiling else n_ceiling
    achieved["images_without_split"] = int(np.sum(row_label == ""))
    info = {"params": {**params, "keep_ceiling": keep_ceiling}, "achieved": {**achieved, **(extra or {})}}
    return SplitResult(ids[keep], row_label[keep], info)


def official_split(frames: pa.Table, keep_ceiling: bool = False) -> SplitResult:
    """The source's own lists, from the ``source_split`` column (rows without one stay out)."""
    src = frames.column("source_split")
    if src.null_count == len(src):
        raise LsiError("this dataset has no source split (its converter found no official lists)")
    loc = locations(frames)
    vals = src.to_numpy(zero_copy_only=False)
    loc_label = np.full(len(loc.ids), "", dtype=object)
    have = np.array([v is not None for v in vals])
    if not keep_ceiling:  # left out anyway: a ceiling image listed elsewhere does not make a conflict
        have &= ~frames.column("is_ceiling").to_numpy(zero_copy_only=False).astype(bool)
    rows = np.flatnonzero(have)
    loc_label[loc.row_loc[rows]] = vals[rows]
    # A location named in two lists is a broken source split: say so instead of guessing.
    both = np.zeros(len(loc.ids), bool)
    for name in ("train", "test", "val"):
        in_name = np.zeros(len(loc.ids), bool)
        in_name[loc.row_loc[rows[vals[rows] == name]]] = True
        both |= in_name & (loc_label != name)
    if both.any():
        raise LsiError(f"the source split puts location {loc.ids[np.flatnonzero(both)[0]]} in two splits")
    return _finish(frames, loc, loc_label, keep_ceiling, {"mode": "official"})


def random_split(frames: pa.Table, test_fraction: float, seed: int = 0,
                 keep_ceiling: bool = False) -> SplitResult:
    """Seeded random choice of whole locations."""
    _check_fraction(test_fraction)
    loc = locations(frames)
    rng = np.random.default_rng(seed)
    n_test = int(round(test_fraction * len(loc.ids)))
    order = rng.permutation(len(loc.ids))
    loc_label = np.full(len(loc.ids), "train", dtype=object)
    loc_label[order[:n_test]] = "test"
    return _finish(frames, loc, loc_label, keep_ceiling,
                   {"mode": "random", "test_fraction": test_fraction, "seed": seed})


def _check_fraction(f: float) -> None:
    if not 0.0 < f < 1.0:
        raise UsageError(f"--test-fraction must be between 0 and 1 (exclusive), got {f}")


def spatial_split(frames: pa.Table, test_fraction: float, min_gap: float, seed: int = 0,
                  region_size: float | None = None, keep_ceiling: bool = False) -> SplitResult:
    """Test regions of whole grid cells; non-test locations within ``min_gap`` of a test one -> buffer.

    Cells of ``region_size`` metres (default max(10, 5 * min_gap)) are visited in a seeded random order
    and taken whole into the test set until the requested share of locations is reached; the last cell is
    taken in part (a sweep along x), so the test share lands within one group of the target.
    """
    _check_fraction(test_fraction)
    if min_gap < 0:
        raise UsageError(f"--min-gap must be >= 0, got {min_gap}")
    size = region_size if region_size is not None else max(10.0, 5.0 * min_gap)
    loc = locations(frames)
    group = _groups(loc.centre)
    n_groups = group.max() + 1
    g_count = np.bincount(group, minlength=n_groups)
    g_sum = np.stack([np.bincount(group, weights=loc.centre[:, k], minlength=n_groups) for k in range(3)], 1)
    g_centre = g_sum / g_count[:, None]
    cell_xy = np.floor(g_centre[:, :2] / size).astype(np.int64)
    cell_z = np.floor(g_centre[:, 2] / FLOOR_DZ).astype(np.int64)  # floors get cells of their own
    # One integer key per (x, y, floor) cell: np.unique on rows (axis=0) is ~10x slower than on integers.
    parts = [v - v.min() for v in (cell_xy[:, 0], cell_xy[:, 1], cell_z)]
    spans = [int(v.max()) + 1 for v in parts]
    if spans[0] * spans[1] * spans[2] < 2**62:
        key = (parts[0] * spans[1] + parts[1]) * spans[2] + parts[2]
        _, cell = np.unique(key, return_inverse=True)
    else:  # coordinates too spread for one int64 key
        _, cell = np.unique(np.stack(parts, 1), axis=0, return_inverse=True)
    cell = cell.ravel()
    rng = np.random.default_rng(seed)
    cell_rank = rng.permutation(cell.max() + 1)[cell]
    # Visit groups cell by cell (random cell order), inside a cell sweeping along x.
    order = np.lexsort((g_centre[:, 0], cell_rank))
    target = int(round(test_fraction * len(loc.ids)))
    cum = np.cumsum(g_count[order])
    n_take = int(np.searchsorted(cum, target, side="left")) + 1
    if n_take > 1 and abs(cum[n_take - 2] - target) <= abs(cum[n_take - 1] - target):
        n_take -= 1
    g_test = np.zeros(n_groups, bool)
    g_test[order[:n_take]] = True
    loc_test = g_test[group]
    d = nearest_same_floor(loc.centre[loc_test], loc.centre[~loc_test], upper=min_gap)
    near = np.zeros(len(loc.ids), bool)
    near[np.flatnonzero(~loc_test)[d < min_gap]] = True
    g_buffer = np.zeros(n_groups, bool)
    g_buffer[group[near]] = True
    loc_label = np.where(loc_test, "test", np.where(g_buffer[group], "buffer", "train")).astype(object)
    result = _finish(frames, loc, loc_label, keep_ceiling,
                     {"mode": "spatial", "test_fraction": test_fraction, "min_gap_m": min_gap, "seed": seed,
                      "region_size_m": size, "floor_dz_m": FLOOR_DZ, "same_place_m": SAME_PLACE},
                     {"fraction_tolerance": FRACTION_TOL, "merged_groups": int(n_groups)})
    got = result.info["achieved"]["test_fraction_locations"]
    result.info["achieved"]["within_tolerance"] = bool(abs(got - test_fraction) <= FRACTION_TOL)
    return result
