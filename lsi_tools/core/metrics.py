"""Pose-error metrics of the evaluation conventions (FORMATS.md): position error is the distance of the camera
centres in metres, rotation error ``2*acos(|<q1, q2>|)`` in degrees, summarised as medians and the share of
images within each of ``THRESHOLDS``. Shared by the leakage baselines and the regressor evaluation."""

from __future__ import annotations

from typing import Any

import numpy as np

from lsi_tools.core.geometry import position_error, rotation_error_deg

# (position m, rotation deg) pairs of the evaluation conventions; an image counts when BOTH hold.
THRESHOLDS: tuple[tuple[float, float], ...] = ((0.05, 5.0), (0.25, 2.0), (0.5, 5.0), (5.0, 10.0))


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
