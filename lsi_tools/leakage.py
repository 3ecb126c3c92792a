"""How much of a split's test set a training set already gives away, without looking at a single pixel.

Sattler et al. (CVPR 2019) showed that absolute pose regressors behave like image retrieval, so the numbers
a regressor must beat are those of trivial baselines that only use the training poses:

- **pose oracle**: every test image gets the pose of the training image of the *same camera* at the
  *nearest training location* (locations compared by their centres, the mean of their camera centres);
- **mean pose**: every test image gets the mean training centre and the mean training rotation of its
  camera (chordal L2 mean of the quaternions).

Per test image we also find its nearest training image (by camera centre) and, among training images
within ``reach`` metres, the smallest rotation angle; a pair closer than ``dup_m`` and ``dup_deg`` is a
near-duplicate. Errors follow the evaluation conventions of FORMATS.md: position error is the distance of
the camera centres in metres, rotation error ``2*acos(|<q1, q2>|)`` in degrees, summarised as medians and
the share of images within each of ``THRESHOLDS``.

``pose_errors`` and ``summarise_errors`` are the shared metric functions (the regressor evaluation uses
them too). Everything is vectorised: k-nearest queries on a scipy cKDTree, no Python object per pose.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lsi_tools.geometry import position_error, quat_canonical, rotation_error_deg

# (position m, rotation deg) pairs of the evaluation conventions; an image counts when BOTH hold.
THRESHOLDS: tuple[tuple[float, float], ...] = ((0.05, 5.0), (0.25, 2.0), (0.5, 5.0), (5.0, 10.0))
DUP_M = 0.05      # near-duplicate: a training image closer than this ...
DUP_DEG = 2.0     # ... and rotated less than this
REACH_M = 2.0     # "closest view" looks for the most similar rotation among training images this close
K_NEIGHBOURS = 32  # training images examined per test image for the closest view and near-duplicates


# --------------------------------------------------------------------------- metrics (shared with issue 8)
def pose_errors(q_est: np.ndarray, t_est: np.ndarray, q_gt: np.ndarray, t_gt: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """(position error in m, rotation error in deg) per row; poses are world_from_cam (q wxyz, centre)."""
    q_est, q_gt = np.asarray(q_est, np.float64).reshape(-1, 4), np.asarray(q_gt, np.float64).reshape(-1, 4)
    t_est, t_gt = np.asarray(t_est, np.float64).reshape(-1, 3), np.asarray(t_gt, np.float64).reshape(-1, 3)
    if not (len(q_est) == len(q_gt) == len(t_est) == len(t_gt)):
        raise ValueError(f"pose_errors: row counts differ ({len(q_est)}, {len(t_est)}, {len(q_gt)}, {len(t_gt)})")
    if len(q_est) == 0:
        return np.zeros(0), np.zeros(0)
    return position_error(t_est, t_gt), rotation_error_deg(q_est, q_gt)


def summarise_errors(pos_m: np.ndarray, rot_deg: np.ndarray) -> dict[str, Any]:
    """Medians, means and the share within each threshold pair.

    Returns ``{"n", "median_position_m", "median_rotation_deg", "mean_position_m", "mean_rotation_deg",
    "within": [{"position_m", "rotation_deg", "share"}, ...]}`` (one entry per ``THRESHOLDS`` pair, same
    order); statistics are None when there are no rows.
    """
    pos_m, rot_deg = np.asarray(pos_m, np.float64).ravel(), np.asarray(rot_deg, np.float64).ravel()
    if len(pos_m) != len(rot_deg):
        raise ValueError(f"summarise_errors: {len(pos_m)} position but {len(rot_deg)} rotation errors")
    n = len(pos_m)

    def stat(fn: Any, v: np.ndarray) -> float | None:
        return float(fn(v)) if n else None

    return {
        "n": n,
        "median_position_m": stat(np.median, pos_m),
        "median_rotation_deg": stat(np.median, rot_deg),
        "mean_position_m": stat(np.mean, pos_m),
        "mean_rotation_deg": stat(np.mean, rot_deg),
        "within": [{"position_m": p, "rotation_deg": r,
                    "share": float(np.mean((pos_m <= p) & (rot_deg <= r))) if n else None}
                   for p, r in THRESHOLDS],
    }


def mean_rotation(q: np.ndarray) -> np.ndarray:
    """Chordal L2 mean of unit quaternions (sign-independent): the top eigenvector of sum(q q^T)."""
    q = np.asarray(q, np.float64).reshape(-1, 4)
    _, vecs = np.linalg.eigh(q.T @ q)
    return quat_canonical(vecs[:, -1])[0]
