"""``hloc``: what hloc's localization pipeline reads, for a dataset with a split (named, or ``source_split``):

- ``images/<NAME>``: links to the dataset's images (hloc's ``image_dir``);
- ``db_list.txt``: the database (mapping) images, the rows labelled ``train``;
- ``queries_with_intrinsics.txt``: the query images, rows labelled ``test``, as ``name MODEL width height
  params...`` (COLMAP camera model), the list ``localize_sfm`` / ``parse_image_lists`` read with intrinsics;
- ``pairs-db-poses.txt``: database pairs ``name0 name1`` from the ground-truth poses, for triangulating the
  reference model: each database image with up to ``num_matched`` nearest database images whose camera
  centre is within ``max_distance_m`` and whose optical axis is within ``max_angle_deg`` (views that overlap);
  each unordered pair once;
- ``reference/``: the database images as a COLMAP model (the ``colmap`` export of the train rows, with
  rigs), hloc's ``reference_model`` for ``triangulation.main``.

No query pairs are written. Query pairs come from image retrieval (global descriptors such as NetVLAD), which
is feature work this stage does not do; pairs chosen from the query poses would hand the localizer the answer
(which database images a test image sees follows from its test pose). Run hloc's ``pairs_from_retrieval`` on
the query list. Rows labelled otherwise (val, buffer, unassigned) are in neither list.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lsi_tools.core.errors import LsiError
from lsi_tools.core.geometry import optical_axis
from lsi_tools.core.io import Dataset
from lsi_tools.core.schema import column_array, pose_arrays
from lsi_tools.export.colmap import write_colmap
from lsi_tools.export.common import export_names, intrinsics, link_image, num, split_groups


def pose_pairs(centres: np.ndarray, axes: np.ndarray, num_matched: int = 20, max_distance_m: float = 5.0,
               max_angle_deg: float = 60.0) -> np.ndarray:
    """(P, 2) index pairs i < j: for each image, its nearest images by centre that also look the same way."""
    from scipy.spatial import cKDTree

    n = len(centres)
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    k = min(n, 4 * num_matched + 1)
    dist, nbr = cKDTree(centres).query(centres, k=k, distance_upper_bound=max_distance_m)
    dist, nbr = np.atleast_2d(dist), np.atleast_2d(nbr)
    me = np.repeat(np.arange(n)[:, None], k, axis=1)
    found = (nbr < n) & (nbr != me)
    cos = np.einsum("ij,ikj->ik", axes, axes[np.minimum(nbr, n - 1)])
    good = found & (cos >= np.cos(np.radians(max_angle_deg)))
    rank = np.cumsum(good, axis=1)  # keep the first num_matched good neighbours (query sorts by distance)
    good &= rank <= num_matched
    pairs = np.sort(np.stack([me[good], nbr[good]], axis=1), axis=1)
    return np.unique(pairs, axis=0)


def write_hloc(ds: Dataset, tmp: Path, split: str | None) -> list[Path]:
    f = ds.frames
    groups = split_groups(ds, split)
    db, queries = np.flatnonzero(groups == "train"), np.flatnonzero(groups == "test")
    if len(db) == 0 or len(queries) == 0:
        raise LsiError("cannot export to hloc: it needs database (train) and query (test) images; name a split "
                       "with --split (the dataset has no source split with both)")
    names, paths = export_names(ds), column_array(f, "image_path")
    cams = intrinsics(ds, queries, "hloc", need_params=True)
    q, t = pose_arrays(f)
    (tmp / "db_list.txt").write_text("".join(f"{names[r]}\n" for r in db))
    (tmp / "queries_with_intrinsics.txt").write_text("".join(
        f"{names[r]} {model} {w} {h} " + " ".join(num(p) for p in ps) + "\n"
        for r, (model, w, h, ps) in zip(queries, cams, strict=True)))
    pairs = db[pose_pairs(t[db], optical_axis(q[db]))]
    (tmp / "pairs-db-poses.txt").write_text("".join(f"{names[i]} {names[j]}\n" for i, j in pairs))
    ref = write_colmap(ds, tmp / "reference", db, names)
    for r in np.concatenate([db, queries]):
        link_image(ds, paths[r], tmp / "images" / names[r])
    return [Path(p) for p in ("db_list.txt", "queries_with_intrinsics.txt", "pairs-db-poses.txt")] + [
        p.relative_to(tmp) for p in ref]
