"""Leakage analysis and the shared metrics, against values worked out by hand in each test."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lsi_tools import leakage as lk


def yaw_q(deg: float) -> list[float]:
    """world_from_cam quaternion (w, x, y, z) of a rotation about world z by ``deg`` degrees."""
    h = math.radians(deg) / 2
    return [math.cos(h), 0.0, 0.0, math.sin(h)]


# --------------------------------------------------------------------------- pose_errors / summarise_errors
def test_pose_errors_hand_values():
    q_gt = np.array([[1.0, 0, 0, 0], yaw_q(30.0), [1.0, 0, 0, 0]])
    q_est = np.array([yaw_q(10.0), yaw_q(-60.0), [-1.0, 0, 0, 0]])  # last: same rotation, other sign
    t_gt = np.zeros((3, 3))
    t_est = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, -2.0], [1.0, 2.0, 2.0]])
    pos, rot = lk.pose_errors(q_est, t_est, q_gt, t_gt)
    np.testing.assert_allclose(pos, [5.0, 2.0, 3.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(rot, [10.0, 90.0, 0.0], rtol=0, atol=1e-12)
    assert pos.dtype == np.float64 and rot.dtype == np.float64


def test_pose_errors_rotation_about_other_axes():
    # 2*acos(|<q1, q2>|) between identity and a 120 deg turn about (1,1,1)/sqrt(3): 120 deg.
    s = math.sin(math.radians(60)) / math.sqrt(3)
    _, rot = lk.pose_errors([[0.5, s, s, s]], [[0, 0, 0]], [[1.0, 0, 0, 0]], [[0, 0, 0]])
    assert rot[0] == pytest.approx(120.0, abs=1e-12)


def test_pose_errors_rejects_mismatched_rows():
    with pytest.raises(ValueError, match="row counts"):
        lk.pose_errors(np.zeros((2, 4)), np.zeros((2, 3)), np.zeros((3, 4)), np.zeros((3, 3)))


def test_summarise_errors_hand_values():
    pos = np.array([0.01, 0.2, 0.4, 1.0, 10.0])
    rot = np.array([1.0, 3.0, 1.0, 20.0, 1.0])
    s = lk.summarise_errors(pos, rot)
    assert s["n"] == 5
    assert s["median_position_m"] == 0.4 and s["median_rotation_deg"] == 1.0
    assert s["mean_position_m"] == pytest.approx(11.61 / 5) and s["mean_rotation_deg"] == pytest.approx(26 / 5)
    # (0.05, 5): only row 0. (0.25, 2): row 0 (row 1 has 3 deg). (0.5, 5): rows 0, 1, 2. (5, 10): rows 0-2.
    got = [(w["position_m"], w["rotation_deg"], w["share"]) for w in s["within"]]
    assert got == [(0.05, 5.0, 0.2), (0.25, 2.0, 0.2), (0.5, 5.0, 0.6), (5.0, 10.0, 0.6)]


def test_summarise_errors_empty():
    s = lk.summarise_errors([], [])
    assert s["n"] == 0 and s["median_position_m"] is None and all(w["share"] is None for w in s["within"])


def test_mean_rotation_ignores_quaternion_sign():
    q = np.array([yaw_q(10.0), np.negative(yaw_q(-10.0))])
    np.testing.assert_allclose(lk.mean_rotation(q), [1.0, 0, 0, 0], atol=1e-15)
