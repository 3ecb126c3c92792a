"""How much of a split's test set a training set already gives away, without looking at a single pixel.

Sattler et al. (CVPR 2019) showed that absolute pose regressors behave like image retrieval, so the numbers
a regressor must beat are those of trivial baselines that only use the training poses:

- **pose oracle**: every test image gets the pose of the training image of the *same camera* at the
  *nearest training location* (locations compared by their centres, the mean of their camera centres);
- **mean pose**: every test image gets the mean training centre and the mean training rotation of its
  camera (chordal L2 mean of the quaternions).

Per test image we also find its nearest training image (by camera centre) and, among ALL training
images within ``reach`` metres, the smallest rotation angle; a pair closer than ``dup_m`` and rotated
less than ``dup_deg`` is a near-duplicate. Errors follow the evaluation conventions of FORMATS.md:
position error is the distance of the camera centres in metres, rotation error ``2*acos(|<q1, q2>|)``
in degrees, summarised as medians and the share of images within each of ``THRESHOLDS``.

The metrics (``pose_errors``, ``summarise_errors``) live in ``core.metrics``; the regressor evaluation uses them
too. Everything is vectorised: scipy cKDTree queries and pair searches, no Python object per pose.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from lsi_tools.core.geometry import quat_canonical, rotation_error_deg
from lsi_tools.core.metrics import THRESHOLDS, pose_errors, summarise_errors
from lsi_tools.split.locations import nearest_same_floor

DUP_M = 0.05      # near-duplicate: a training image closer than this ...
DUP_DEG = 2.0     # ... and rotated less than this
REACH_M = 2.0     # "closest view" looks for the most similar rotation among training images this close


def mean_rotation(q: np.ndarray) -> np.ndarray:
    """Chordal L2 mean of unit quaternions (sign-independent): the top eigenvector of sum(q q^T)."""
    q = np.asarray(q, np.float64).reshape(-1, 4)
    _, vecs = np.linalg.eigh(q.T @ q)
    return quat_canonical(vecs[:, -1])[0]


# --------------------------------------------------------------------------- nearest training images
@dataclass(frozen=True)
class Nearest:
    """Per test image (arrays of length n_test; indices are into the TRAINING arrays passed in)."""

    index: np.ndarray      # nearest training image by camera centre
    dist_m: np.ndarray     # its distance
    view_index: np.ndarray  # training image within reach with the smallest rotation angle (-1: none)
    view_deg: np.ndarray   # that angle (inf: none within reach)
    view_m: np.ndarray     # that image's distance (inf: none)
    dup_index: np.ndarray  # closest training image that is a near-duplicate (-1: none)
    dup_m: np.ndarray      # its distance and angle (inf: none)
    dup_deg: np.ndarray


def nearest_train(train_q: np.ndarray, train_t: np.ndarray, test_q: np.ndarray, test_t: np.ndarray,
                  reach: float = REACH_M, dup_m: float = DUP_M, dup_deg: float = DUP_DEG) -> Nearest:
    """Nearest training image of each test image, its most similar view within ``reach``, near-duplicates.

    Exact: every (test, training) pair closer than ``reach`` is examined. Pairs are gathered for blocks
    of test images so that memory stays bounded on dense captures (video frames a few cm apart).
    """
    n = len(test_t)
    none_i, none_d = np.full(n, -1, dtype=np.int64), np.full(n, np.inf)
    if len(train_t) == 0 or n == 0:
        return Nearest(none_i, none_d, none_i, none_d, none_d, none_i, none_d, none_d)
    tree = cKDTree(train_t)
    dist, index = tree.query(test_t, k=1)
    view_i, view_deg, view_m = none_i.copy(), none_d.copy(), none_d.copy()
    dup_i, dup_d, dup_a = none_i.copy(), none_d.copy(), none_d.copy()
    radius = max(reach, dup_m)
    block = _block_size(tree, test_t, radius)
    for lo in range(0, n, block):
        hi = min(lo + block, n)
        pairs = cKDTree(test_t[lo:hi]).sparse_distance_matrix(tree, radius, output_type="ndarray")
        i, j, d = pairs["i"] + lo, pairs["j"], pairs["v"]
        ang = rotation_error_deg(test_q[i], train_q[j])
        _first_per_row(i, j, d, ang, d <= reach, (ang, d), view_i, view_m, view_deg)
        _first_per_row(i, j, d, ang, (d < dup_m) & (ang < dup_deg), (d, ang), dup_i, dup_d, dup_a)
    return Nearest(index.astype(np.int64), dist, view_i, view_deg, view_m, dup_i, dup_d, dup_a)


PAIR_BUDGET = 4_000_000  # (test, training) pairs held at once by the pair search (~300 MB with angles)


def _block_size(tree: cKDTree, test_t: np.ndarray, radius: float) -> int:
    """Test images per block so that a block holds about PAIR_BUDGET pairs (estimated on a sample)."""
    sample = test_t[:: max(1, len(test_t) // 256)]
    per_image = float(np.mean(tree.query_ball_point(sample, radius, return_length=True)))
    return int(np.clip(PAIR_BUDGET / max(per_image, 1.0), 1, len(test_t)))


def _first_per_row(i: np.ndarray, j: np.ndarray, d: np.ndarray, ang: np.ndarray, keep: np.ndarray,
                   order: tuple[np.ndarray, np.ndarray], out_j: np.ndarray, out_d: np.ndarray,
                   out_a: np.ndarray) -> None:
    """For each test row i, the kept pair that sorts first by ``order`` (primary, then secondary key)."""
    i, j, d, ang = i[keep], j[keep], d[keep], ang[keep]
    if len(i) == 0:
        return
    srt = np.lexsort((j, order[1][keep], order[0][keep], i))  # j last: ties resolve the same way each run
    first = srt[np.r_[True, i[srt][1:] != i[srt][:-1]]]
    out_j[i[first]], out_d[i[first]], out_a[i[first]] = j[first], d[first], ang[first]


# --------------------------------------------------------------------------- baselines
def pose_oracle(train_cam: np.ndarray, train_loc_centre: np.ndarray, test_cam: np.ndarray,
                test_loc_centre: np.ndarray) -> np.ndarray:
    """Per test image: index of the training image of the same camera at the nearest training location.

    Location centres are given per image (the centre of the image's location). -1 where no training image
    has that camera.
    """
    out = np.full(len(test_cam), -1, dtype=np.int64)
    for cam in np.unique(test_cam):
        tr = np.flatnonzero(train_cam == cam)
        te = np.flatnonzero(test_cam == cam)
        if len(tr):
            _, j = cKDTree(train_loc_centre[tr]).query(test_loc_centre[te], k=1)
            out[te] = tr[j]
    return out


def mean_pose(train_q: np.ndarray, train_t: np.ndarray, train_cam: np.ndarray, test_cam: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per test image: the mean training rotation and centre of its camera, and whether it has any."""
    q = np.tile([1.0, 0.0, 0.0, 0.0], (len(test_cam), 1))
    t = np.zeros((len(test_cam), 3))
    ok = np.zeros(len(test_cam), bool)
    for cam in np.unique(test_cam):
        tr = train_cam == cam
        te = test_cam == cam
        if tr.any():
            q[te], t[te], ok[te] = mean_rotation(train_q[tr]), train_t[tr].mean(axis=0), True
    return q, t, ok


# --------------------------------------------------------------------------- the whole analysis
INTERLEAVED = 2.0  # test locations count as interleaved when their median distance to training is < this
#                    many times the median spacing of training locations: test then asks for interpolation


@dataclass(frozen=True)
class Leakage:
    test_rows: np.ndarray       # frame rows of the test images
    train_rows: np.ndarray      # frame rows of the training images
    nearest: Nearest            # indices in it are into train_rows
    oracle_index: np.ndarray    # per test image, into train_rows (-1: no training image of its camera)
    oracle_pos_m: np.ndarray    # per test image (NaN where no oracle)
    oracle_rot_deg: np.ndarray
    oracle: dict[str, Any]      # summarise_errors of the oracle (test images that have one)
    mean_pose: dict[str, Any]   # summarise_errors of the mean-pose baseline
    loc_test_to_train_m: np.ndarray  # per test location: to the nearest training location on its floor
    train_spacing_m: float | None    # median distance of a training location to its nearest neighbour
    verdict: dict[str, Any]


def analyse(q: np.ndarray, t: np.ndarray, camera: np.ndarray, row_loc: np.ndarray, loc_centre: np.ndarray,
            labels: np.ndarray, reach: float = REACH_M, dup_m: float = DUP_M, dup_deg: float = DUP_DEG
            ) -> Leakage:
    """Leakage of one split. Per frame row: pose (world_from_cam), camera_id, location index into
    ``loc_centre`` and split label ('' for rows outside the split)."""
    te, tr = np.flatnonzero(labels == "test"), np.flatnonzero(labels == "train")
    near = nearest_train(q[tr], t[tr], q[te], t[te], reach, dup_m, dup_deg)
    o_idx = pose_oracle(camera[tr], loc_centre[row_loc[tr]], camera[te], loc_centre[row_loc[te]])
    has = o_idx >= 0
    o_pos, o_rot = np.full(len(te), np.nan), np.full(len(te), np.nan)
    o_pos[has], o_rot[has] = pose_errors(q[tr[o_idx[has]]], t[tr[o_idx[has]]], q[te[has]], t[te[has]])
    mq, mt, mok = mean_pose(q[tr], t[tr], camera[tr], camera[te])
    m_pos, m_rot = pose_errors(mq[mok], mt[mok], q[te[mok]], t[te[mok]])
    loc_te, loc_tr = np.unique(row_loc[te]), np.unique(row_loc[tr])
    loc_d = nearest_same_floor(loc_centre[loc_tr], loc_centre[loc_te])  # as the splitter measures its gap
    spacing = None
    if len(loc_tr) > 1:
        dd, _ = cKDTree(loc_centre[loc_tr]).query(loc_centre[loc_tr], k=2)
        spacing = float(np.median(dd[:, 1]))
    oracle = summarise_errors(o_pos[has], o_rot[has])
    verdict = make_verdict(int(np.sum(near.dup_index >= 0)), len(te), loc_d, spacing, oracle, dup_m, dup_deg)
    return Leakage(te, tr, near, o_idx, o_pos, o_rot, oracle, summarise_errors(m_pos, m_rot), loc_d, spacing,
                   verdict)


def make_verdict(n_dup: int, n_test: int, loc_test_to_train_m: np.ndarray, train_spacing_m: float | None,
                 oracle: dict[str, Any], dup_m: float = DUP_M, dup_deg: float = DUP_DEG) -> dict[str, Any]:
    """One line naming the leakage risk: 'high' (near-duplicates), 'medium' (test interleaved with
    training), 'low' (neither), or 'unknown' (no test or no training images)."""
    if n_test == 0 or oracle["n"] == 0:
        return {"level": "unknown", "line": "no test images with a training counterpart: leakage not assessed"}
    med = float(np.median(loc_test_to_train_m))
    interleaved = train_spacing_m is not None and med < INTERLEAVED * train_spacing_m
    base = (f"pose oracle (same camera at the nearest training location, no images) reaches median "
            f"{oracle['median_position_m']:.2f} m / {oracle['median_rotation_deg']:.2f} deg, from the training "
            "poses alone: a regressor that does not beat it has learnt no more than where training cameras stood")
    gap = (f"median test-to-train location distance {med:.2f} m vs training spacing "
           f"{train_spacing_m:.2f} m" if train_spacing_m is not None else f"median test-to-train {med:.2f} m")
    if n_dup:
        level, risk = "high", (f"{n_dup} of {n_test} test images have a near-duplicate training image "
                               f"(< {dup_m * 100:g} cm and < {dup_deg:g} deg)")
        if interleaved:
            risk += f", and test locations are interleaved with training ones ({gap})"
    elif interleaved:
        level, risk = "medium", f"test locations are interleaved with training ones ({gap})"
    else:
        level, risk = "low", f"test locations are set apart from training ones ({gap})"
    return {"level": level, "line": f"leakage risk {level.upper()}: {risk}; {base}",
            "interleaved": bool(interleaved), "near_duplicates": n_dup}


# --------------------------------------------------------------------------- report section
MAX_PAIRS = 200  # near-duplicate pairs listed by name (the count is always complete)


def _r(v: float | None, nd: int) -> float | None:
    """Round for display; the report's tables hold exactly the numbers the HTML shows."""
    return None if v is None or not np.isfinite(v) else round(float(v), nd)


def baseline_rows(name: str, s: dict[str, Any]) -> list[list[Any]]:
    return [[name, s["n"], _r(s["median_position_m"], 4), _r(s["median_rotation_deg"], 3),
             *[_r(w["share"], 4) for w in s["within"]]]]


BASELINE_COLUMNS = ["baseline", "images", "median position (m)", "median rotation (deg)",
                    *[f"share within {p:g} m, {r:g} deg" for p, r in THRESHOLDS]]


def to_section(lk: Leakage, image_ids: np.ndarray, reach: float = REACH_M, dup_m: float = DUP_M,
               dup_deg: float = DUP_DEG) -> dict[str, Any]:
    """The 'leakage' report section (format: lsi_tools.validate.report)."""
    nr = lk.nearest
    d = nr.dist_m[np.isfinite(nr.dist_m)]
    q = {f"p{p}": _r(np.percentile(d, p), 4) if len(d) else None for p in (0, 5, 50, 95, 100)}
    in_reach = float(np.mean(np.isfinite(nr.view_deg))) if len(nr.view_deg) else None
    views = nr.view_deg[np.isfinite(nr.view_deg)]
    med_view = _r(np.median(views), 3) if len(views) else None
    dup = np.flatnonzero(nr.dup_index >= 0)
    dup = dup[np.argsort(nr.dup_m[dup], kind="stable")]
    pairs = [[str(image_ids[lk.test_rows[i]]), str(image_ids[lk.train_rows[nr.dup_index[i]]]),
              _r(nr.dup_m[i], 4), _r(nr.dup_deg[i], 3)] for i in dup[:MAX_PAIRS]]
    nearest_rows = [["smallest", q["p0"]], ["5th percentile", q["p5"]], ["median", q["p50"]],
                    ["95th percentile", q["p95"]], ["largest", q["p100"]],
                    [f"share with a training image within {reach:g} m", _r(in_reach, 4)],
                    [f"median smallest rotation to a training image within {reach:g} m (deg)", med_view]]
    text = [lk.verdict["line"],
            "Pose oracle: each test image takes the pose of the training image of the same camera at the "
            "nearest training location. Mean pose: each test image takes the mean training centre and "
            "rotation of its camera. Neither looks at an image.",
            f"{len(dup)} near-duplicate test image(s): a training image closer than {dup_m:g} m and rotated "
            f"less than {dup_deg:g} deg." + (f" The {MAX_PAIRS} closest are listed." if len(dup) > MAX_PAIRS
                                              else "")]
    return {
        "id": "leakage", "title": "Leakage: what the training poses give away",
        "text": text,
        "tables": [
            {"title": "Baselines without images (test images)", "columns": BASELINE_COLUMNS,
             "rows": baseline_rows("pose oracle", lk.oracle) + baseline_rows("mean pose", lk.mean_pose)},
            {"title": "Distance from a test image to the nearest training image (m)",
             "columns": ["statistic", "value"], "rows": nearest_rows},
            {"title": "Near-duplicates", "columns": ["test image", "training image", "distance (m)",
                                                     "rotation (deg)"], "rows": pairs},
        ],
        "figures": [],
        "data": {"verdict": lk.verdict, "oracle": lk.oracle, "mean_pose": lk.mean_pose,
                 "nearest_train_m": q, "share_with_view_in_reach": in_reach, "median_view_deg": med_view,
                 "near_duplicates": {"count": int(len(dup)), "pairs": pairs},
                 "train_spacing_m": lk.train_spacing_m,
                 "median_test_to_train_location_m": _r(np.median(lk.loc_test_to_train_m), 4)
                 if len(lk.loc_test_to_train_m) else None,
                 "params": {"reach_m": reach, "near_duplicate_m": dup_m, "near_duplicate_deg": dup_deg,
                            "interleaved_ratio": INTERLEAVED}},
    }
