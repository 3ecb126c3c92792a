"""Leakage analysis and the shared metrics, against values worked out by hand in each test."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lsi_tools.split import leakage as lk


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


# --------------------------------------------------------------------------- nearest training images
def test_nearest_train_hand_layout():
    # Training images at x = 0, 1, 2 with yaw 0, 80, 180 deg.
    train_t = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    train_q = np.array([yaw_q(0), yaw_q(80), yaw_q(180)])
    # Test: (a) 2 cm from #0, 1 deg off -> near-duplicate of #0; (b) x = 0.4, yaw 90: nearest #0 (0.4 m),
    # most similar view within 2 m is #1 (10 deg, 0.6 m); (c) x = 10: nearest #2 at 8 m, nothing within
    # reach; (d) 1 cm from #1 but 3 deg off -> close, yet no near-duplicate (angle >= 2 deg).
    test_t = np.array([[0.02, 0, 0], [0.4, 0, 0], [10.0, 0, 0], [1.0, 0.01, 0]])
    test_q = np.array([yaw_q(1), yaw_q(90), yaw_q(0), yaw_q(83)])
    n = lk.nearest_train(train_q, train_t, test_q, test_t)
    np.testing.assert_array_equal(n.index, [0, 0, 2, 1])
    np.testing.assert_allclose(n.dist_m, [0.02, 0.4, 8.0, 0.01], atol=1e-12)
    np.testing.assert_array_equal(n.view_index, [0, 1, -1, 1])
    np.testing.assert_allclose(n.view_deg[[0, 1, 3]], [1.0, 10.0, 3.0], atol=1e-9)
    assert n.view_deg[2] == np.inf
    np.testing.assert_allclose(n.view_m[1], 0.6, atol=1e-12)
    np.testing.assert_array_equal(n.dup_index, [0, -1, -1, -1])
    np.testing.assert_allclose([n.dup_m[0], n.dup_deg[0]], [0.02, 1.0], atol=1e-9)


def test_nearest_train_without_training_images():
    n = lk.nearest_train(np.zeros((0, 4)), np.zeros((0, 3)), np.array([yaw_q(0)]), np.zeros((1, 3)))
    assert n.index[0] == -1 and n.dist_m[0] == np.inf and n.dup_index[0] == -1


def test_pose_oracle_uses_same_camera_at_nearest_location():
    train_cam = np.array(["a", "b", "a"])
    train_c = np.array([[0.0, 0, 0], [5.0, 0, 0], [10.0, 0, 0]])
    test_cam = np.array(["a", "b", "c"])
    test_c = np.array([[6.0, 0, 0], [6.0, 0, 0], [0.0, 0, 0]])
    # camera a: training locations at 0 and 10, 6 is nearer to 10 -> row 2; b: only row 1; c: none.
    np.testing.assert_array_equal(lk.pose_oracle(train_cam, train_c, test_cam, test_c), [2, 1, -1])


def test_mean_pose_per_camera():
    train_cam = np.array(["a", "a", "b"])
    train_q = np.array([yaw_q(10), np.negative(yaw_q(-10)), yaw_q(50)])
    train_t = np.array([[0.0, 0, 0], [2.0, 4.0, 0], [1.0, 1.0, 1.0]])
    q, t, ok = lk.mean_pose(train_q, train_t, train_cam, np.array(["a", "b", "c"]))
    np.testing.assert_allclose(q[:2], [[1.0, 0, 0, 0], yaw_q(50)], atol=1e-12)
    np.testing.assert_allclose(t[:2], [[1.0, 2.0, 0.0], [1.0, 1.0, 1.0]], atol=1e-15)
    np.testing.assert_array_equal(ok, [True, True, False])


# --------------------------------------------------------------------------- the whole analysis
def grid_case(x_loc, test_locs):
    """Locations at x_loc, two cameras each (cam0 yaw 0, cam1 yaw 90) at the location point."""
    n_loc = len(x_loc)
    row_loc = np.repeat(np.arange(n_loc), 2)
    t = np.zeros((2 * n_loc, 3))
    t[:, 0] = np.asarray(x_loc, float)[row_loc]
    q = np.array([yaw_q(0), yaw_q(90)] * n_loc)
    cam = np.array(["cam0", "cam1"] * n_loc)
    centre = np.zeros((n_loc, 3))
    centre[:, 0] = x_loc
    labels = np.where(np.isin(row_loc, test_locs), "test", "train").astype(object)
    return q, t, cam, row_loc, centre, labels


def test_analyse_interleaved_split_is_medium_risk():
    # Train at x = 0, 2, 4, 5; test at x = 1, 3.
    res = lk.analyse(*grid_case([0, 1, 2, 3, 4, 5], [1, 3]))
    # Oracle: nearest training location is 1 m away, same camera, same rotation -> 1 m, 0 deg.
    assert res.oracle["n"] == 4 and res.oracle["median_position_m"] == 1.0
    assert res.oracle["median_rotation_deg"] == 0.0
    assert [w["share"] for w in res.oracle["within"]] == [0.0, 0.0, 0.0, 1.0]
    # Mean pose: training centres average to x = 11/4 = 2.75 -> errors 1.75, 1.75, 0.25, 0.25.
    np.testing.assert_allclose(res.mean_pose["median_position_m"], 1.0)
    assert [w["share"] for w in res.mean_pose["within"]] == [0.0, 0.5, 0.5, 1.0]
    # Training spacing: nearest-neighbour distances 2, 2, 1, 1 -> median 1.5; test-to-train 1 < 2 * 1.5.
    assert res.train_spacing_m == 1.5
    np.testing.assert_allclose(res.loc_test_to_train_m, [1.0, 1.0])
    assert res.verdict["level"] == "medium" and res.verdict["interleaved"]
    assert "interleaved" in res.verdict["line"] and "1.00 m / 0.00 deg" in res.verdict["line"]
    assert (res.nearest.dup_index < 0).all()


def test_analyse_near_duplicate_is_high_risk():
    # Test location 3 sits 1 cm from training location 4: both its cameras are near-duplicates.
    res = lk.analyse(*grid_case([0, 1, 2, 3.99, 4, 5], [1, 3]))
    assert res.verdict["level"] == "high" and res.verdict["near_duplicates"] == 2
    assert "2 of 4 test images have a near-duplicate" in res.verdict["line"]
    dup = res.nearest.dup_index >= 0
    np.testing.assert_array_equal(dup, [False, False, True, True])
    np.testing.assert_allclose(res.nearest.dup_m[dup], [0.01, 0.01], atol=1e-12)
    np.testing.assert_allclose(res.nearest.dup_deg[dup], [0.0, 0.0], atol=1e-12)


def test_analyse_separated_split_is_low_risk():
    res = lk.analyse(*grid_case([0, 1, 2, 3, 20, 21], [4, 5]))
    # Test locations 17 and 18 m from training (x = 3); training spacing 1 m.
    np.testing.assert_allclose(res.loc_test_to_train_m, [17.0, 18.0])
    assert res.verdict["level"] == "low"
    assert res.oracle["median_position_m"] == 17.5


def test_analyse_without_test_images_is_unknown():
    res = lk.analyse(*grid_case([0, 1, 2], []))
    assert res.verdict["level"] == "unknown" and res.oracle["n"] == 0


def test_section_lists_pairs_and_baselines():
    args = grid_case([0, 1, 2, 3.99, 4, 5], [1, 3])
    res = lk.analyse(*args)
    ids = np.array([f"s/{i // 2:05d}-cam{i % 2}" for i in range(12)])
    sec = lk.to_section(res, ids)
    tables = {t["title"]: t for t in sec["tables"]}
    assert tables["Near-duplicates"]["rows"] == [["s/00003-cam0", "s/00004-cam0", 0.01, 0.0],
                                                 ["s/00003-cam1", "s/00004-cam1", 0.01, 0.0]]
    oracle = tables["Baselines without images (test images)"]["rows"][0]
    # Oracle: loc 1 -> 1 m (from 0 or 2), loc 3 -> 0.01 m (from 4): median of 1, 1, 0.01, 0.01 = 0.505.
    assert oracle[:4] == ["pose oracle", 4, 0.505, 0.0] and oracle[4:] == [0.5, 0.5, 0.5, 1.0]
    assert sec["data"]["near_duplicates"]["count"] == 2


# --------------------------------------------------------------------------- the real TUM-LSI scan
@pytest.fixture(scope="module")
def tum_lsi(navvis_root, tmp_path_factory):
    from conftest import TUM_LSI_SCAN

    from lsi_tools.cli import main

    out = tmp_path_factory.mktemp("tum") / "ds"
    assert main(["convert", "navvis-indoor", str(navvis_root), str(out), "--scan", TUM_LSI_SCAN]) == 0
    assert main(["split", str(out), "--name", "official", "--mode", "official", "-q"]) == 0
    assert main(["split", str(out), "--name", "spatial-2m", "--mode", "spatial", "--min-gap", "2", "-q"]) == 0
    return out


@pytest.fixture(scope="module")
def real_reports(tum_lsi):
    """split name -> (report JSON, its leakage data), through `lsi validate --split NAME --json FILE`."""
    import json

    from lsi_tools.cli import main

    out = {}
    for split in ("official", "spatial-2m"):
        path = tum_lsi.parent / f"{split}.json"
        assert main(["validate", str(tum_lsi), "--split", split, "--json", str(path)]) == 0
        doc = json.loads(path.read_text())
        out[split] = doc, next(s for s in doc["sections"] if s["id"] == "leakage")["data"]
    return out


def test_real_official_split_finds_00157_near_duplicate_and_oracle(real_reports):
    doc, data = real_reports["official"]
    pairs = data["near_duplicates"]["pairs"]
    # FORMATS.md: test location 00157 is 6-7 mm from training location 00158; all five cameras pair up.
    assert {(p[0][-10:], p[1][-10:]) for p in pairs} == {(f"00157-cam{k}", f"00158-cam{k}") for k in range(5)}
    assert all(0.006 <= p[2] <= 0.007 for p in pairs)
    assert data["oracle"]["n"] == 220
    assert data["oracle"]["median_position_m"] == pytest.approx(1.04, abs=0.02)
    assert data["oracle"]["median_rotation_deg"] == pytest.approx(1.7, abs=0.1)
    assert doc["verdict"]["level"] == "high" and "near-duplicate" in doc["verdict"]["line"]


def test_real_spatial_split_has_no_near_duplicates_and_a_worse_oracle(real_reports):
    _, official = real_reports["official"]
    doc, data = real_reports["spatial-2m"]
    assert data["near_duplicates"]["count"] == 0
    assert data["oracle"]["median_position_m"] > 2.0 * official["oracle"]["median_position_m"]
    assert data["oracle"]["median_rotation_deg"] > 5.0 * official["oracle"]["median_rotation_deg"]
    assert doc["verdict"]["level"] == "low"


def test_nearest_train_matches_brute_force_in_small_blocks(monkeypatch):
    rng = np.random.default_rng(3)
    train_t, test_t = rng.uniform(0, 4, (150, 3)), rng.uniform(0, 4, (60, 3))
    train_t[:3] = test_t[:3] + [0.01, 0, 0]  # three near-duplicates (same rotation below)
    train_q = np.array([yaw_q(a) for a in rng.uniform(-180, 180, 150)])
    test_q = np.array([yaw_q(a) for a in rng.uniform(-180, 180, 60)])
    train_q[:3] = test_q[:3]
    monkeypatch.setattr(lk, "PAIR_BUDGET", 50)  # a handful of test images per block
    n = lk.nearest_train(train_q, train_t, test_q, test_t)
    # Brute force: the full distance matrix and yaw differences (all rotations are about z).
    d = np.linalg.norm(test_t[:, None] - train_t[None], axis=2)
    yaw = lambda q: np.degrees(2 * np.arctan2(q[:, 3], q[:, 0]))  # noqa: E731
    diff = np.abs((yaw(test_q)[:, None] - yaw(train_q)[None] + 180) % 360 - 180)
    np.testing.assert_allclose(n.dist_m, d.min(1), atol=1e-12)
    ang = np.where(d <= 2.0, diff, np.inf)
    np.testing.assert_allclose(n.view_deg, ang.min(1), atol=1e-9)
    dup = (d < 0.05) & (diff < 2.0)
    np.testing.assert_array_equal(n.dup_index >= 0, dup.any(1))
    np.testing.assert_array_equal(n.dup_index[:3], [0, 1, 2])
