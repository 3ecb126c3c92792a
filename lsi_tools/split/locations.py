"""Capture locations of a frame table and same-floor nearest-neighbour distances between them.

A location is every camera of one rig shot (one ``location_id``); its centre is the mean of its camera
centres. Locations whose heights differ by more than ``FLOOR_DZ`` are on different floors and never count as
near one another.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from scipy.spatial import cKDTree

from lsi_tools.core.schema import centre_array

FLOOR_DZ = 2.0        # m: beyond this height difference two locations are on different floors
_K = 16               # neighbours examined per point at first (more only where other floors crowd them out)


@dataclass(frozen=True)
class Locations:
    """Per-location view of a frame table."""

    ids: np.ndarray        # (L,) location_id strings
    row_loc: np.ndarray    # (N,) index into ids for every frame row
    centre: np.ndarray     # (L, 3) mean camera centre


def locations(frames: pa.Table) -> Locations:
    enc = pc.dictionary_encode(frames.column("location_id")).combine_chunks()
    ids = enc.dictionary.to_numpy(zero_copy_only=False)
    row_loc = enc.indices.to_numpy(zero_copy_only=False).astype(np.int64)
    t = centre_array(frames)
    counts = np.bincount(row_loc, minlength=len(ids)).astype(float)
    centre = np.stack([np.bincount(row_loc, weights=t[:, k], minlength=len(ids)) for k in range(3)], 1)
    return Locations(ids, row_loc, centre / counts[:, None])


def nearest_same_floor(tree_pts: np.ndarray, query: np.ndarray, upper: float = np.inf) -> np.ndarray:
    """Distance from each query point to the nearest tree point on the same floor (inf if none <= upper).

    Exact. Heights are cut into bands of FLOOR_DZ; every same-floor candidate of a query lies in its own band
    or the two beside it, so each band is searched in a KD-tree of just those three bands (floors of a
    building are usually further apart, so other floors rarely get in the way).
    """
    best = np.full(len(query), np.inf)
    if len(tree_pts) == 0 or len(query) == 0:
        return best
    t_band = np.floor(tree_pts[:, 2] / FLOOR_DZ).astype(np.int64)
    q_band = np.floor(query[:, 2] / FLOOR_DZ).astype(np.int64)
    t_order = np.argsort(t_band, kind="stable")
    t_sorted = t_band[t_order]
    for band in np.unique(q_band):
        qi = np.flatnonzero(q_band == band)
        lo, hi = np.searchsorted(t_sorted, [band - 1, band + 2])
        if hi > lo:
            best[qi] = _nearest_dz(tree_pts[t_order[lo:hi]], query[qi], upper)
    return best


def _nearest_dz(tree_pts: np.ndarray, query: np.ndarray, upper: float) -> np.ndarray:
    """k-nearest search keeping |dz| <= FLOOR_DZ; points whose k nearest are all on other floors are asked
    again with 4x the k (in chunks, to bound memory) until found or every tree point has been seen."""
    tree = cKDTree(tree_pts)
    best = np.full(len(query), np.inf)
    todo = np.arange(len(query))
    k = min(_K, len(tree_pts))
    while len(todo):
        chunk = max(1, (1 << 22) // k)
        still = []
        for s in range(0, len(todo), chunk):
            idx = todo[s:s + chunk]
            d, i = tree.query(query[idx], k=k, distance_upper_bound=upper)
            d, i = d.reshape(len(idx), k), i.reshape(len(idx), k)
            found = np.isfinite(d)
            dz = np.abs(tree_pts[np.where(found, i, 0), 2] - query[idx, 2:3])
            ok = found & (dz <= FLOOR_DZ)
            best[idx] = np.where(ok, d, np.inf).min(axis=1)
            still.append(idx[~ok.any(axis=1) & found.all(axis=1)])  # all k seen were other floors
        todo = np.concatenate(still)
        if k == len(tree_pts):
            break
        k = min(4 * k, len(tree_pts))
    return best
