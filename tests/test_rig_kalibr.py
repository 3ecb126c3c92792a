"""Kalibr camchains in every form: cam chain or top-level T_camN_camM (4Seasons), T_cam_imu, any camera as the
rig frame, the time base of timeshift_cam_imu, and non-finite values refused at their line."""

from __future__ import annotations

import numpy as np
import pytest
from kit import assert_refused, convert, snapshot
from rig_fakes import S, camera, kalibr_cam, kalibr_camchain, write_image_list, write_lsi_rig, write_tum

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.core.io import read_dataset
from lsi_tools.core.schema import pose_arrays
from lsi_tools.ingest.readers.rigs import read_rig

IDENT = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
RZ90 = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]


def rigid(r, t):
    return [r[0] + [t[0]], r[1] + [t[1]], r[2] + [t[2]], [0.0, 0.0, 0.0, 1.0]]


def rz(deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return [[float(c), float(-s), 0.0], [float(s), float(c), 0.0], [0.0, 0.0, 1.0]]


def same_rotation(q, expected) -> bool:
    q, e = np.asarray(q, float), np.asarray(expected, float)
    return bool(np.allclose(q, e, atol=1e-12) or np.allclose(q, -e, atol=1e-12))


def line_of_text(path, text, nth=0):
    return [i for i, s in enumerate(path.read_bytes().splitlines(), 1) if text.encode() in s][nth]


@pytest.mark.parametrize("form", ["T_cn_cnm1", "top-level"])
def test_both_chain_forms_give_the_same_rig(tmp_path, form):
    # cam1_from_cam0 = [Rz(90) | (0.1, 0, 0)]: cam1's centre in cam0 = -Rz(90)^T (0.1, 0, 0) = (0, 0.1, 0),
    # rig_from_cam1 = Rz(-90) = (S, 0, 0, -S).
    m = rigid(RZ90, [0.1, 0.0, 0.0])
    doc = ({"cam0": kalibr_cam(), "cam1": kalibr_cam(t_cn_cnm1=m)} if form == "T_cn_cnm1"
           else {"cam0": kalibr_cam(), "cam1": kalibr_cam(), "T_cam1_cam0": m})
    rig = read_rig(kalibr_camchain(tmp_path / "camchain.yaml", doc))
    assert rig.rig_frame == "cam0" and not rig.notes
    assert same_rotation(rig.cameras[1].q_rig_from_cam, [S, 0, 0, -S])
    np.testing.assert_allclose(rig.cameras[1].t_rig_from_cam, [0.0, 0.1, 0.0], atol=1e-15)


def test_top_level_pair_may_point_either_way(tmp_path):
    # T_cam0_cam1 = cam0_from_cam1 = [I | (0.3, 0, 0)]: cam1's centre in cam0 is (0.3, 0, 0).
    doc = {"cam0": kalibr_cam(), "cam1": kalibr_cam(), "T_cam0_cam1": rigid(IDENT, [0.3, 0.0, 0.0])}
    rig = read_rig(kalibr_camchain(tmp_path / "camchain.yaml", doc))
    np.testing.assert_allclose(rig.cameras[1].t_rig_from_cam, [0.3, 0.0, 0.0], atol=1e-15)


def four_seasons_like(tmp_path, chain_t=-0.3005, chain_r=IDENT, imu_t1=-0.3005, shift=-5e-6):
    """cam0 = the IMU (identity T_cam_imu), cam1 0.30 m to the right, and the top-level T_cam1_cam0."""
    doc = {"cam0": kalibr_cam(t_cam_imu=rigid(IDENT, [0.0, 0.0, 0.0]), shift=shift, dist="equidistant",
                              coeffs=[0.01, 0.02, 0.03, 0.04]),
           "cam1": kalibr_cam(t_cam_imu=rigid(IDENT, [imu_t1, 0.0, 0.0]), shift=shift, dist="equidistant",
                              coeffs=[0.01, 0.02, 0.03, 0.04]),
           "T_cam1_cam0": rigid(chain_r, [chain_t, 0.0, 0.0])}
    return kalibr_camchain(tmp_path / "camchain.yaml", doc)


def test_top_level_chain_is_compared_with_t_cam_imu(tmp_path):
    # The chain puts cam1's centre at x = 0.3005 in cam0, T_cam_imu at 0.3045: 4 mm apart, same rotation.
    path = four_seasons_like(tmp_path, imu_t1=-0.3045)
    rig = read_rig(path)
    assert rig.rig_frame == "imu"
    assert [n for n in rig.notes if "disagree" in n] == [
        "warning: cam1: the camera chain and T_cam_imu disagree by 4.000 mm / 0.0000 deg; T_cam_imu used"]
    np.testing.assert_allclose(rig.cameras[1].t_rig_from_cam, [0.3045, 0, 0], atol=1e-15)
    rig0 = read_rig(path, rig_frame="cam0")
    assert any("disagree by 4.000 mm" in n and "the camera chain used" in n for n in rig0.notes)
    np.testing.assert_allclose(rig0.cameras[1].t_rig_from_cam, [0.3005, 0, 0], atol=1e-15)


def test_rotation_only_disagreement_is_noted(tmp_path):
    # cam1_from_cam0 = Rz(0.03 deg) by the chain, identity by T_cam_imu; both centres at the origin.
    rig = read_rig(four_seasons_like(tmp_path, chain_t=0.0, chain_r=rz(0.03), imu_t1=0.0))
    assert any("disagree by 0.000 mm / 0.0300 deg" in n for n in rig.notes)
    rig = read_rig(four_seasons_like(tmp_path, chain_t=0.0, chain_r=rz(0.005), imu_t1=0.0))
    assert not [n for n in rig.notes if "disagree" in n]      # below 0.01 deg: no word


def test_any_camera_as_the_rig_frame(tmp_path):
    # cam1_from_cam0 = [Rz(90) | (0.1, 0, 0)], cam2_from_cam1 = [I | (0, 0, 0.2)]. Rig frame cam1:
    # rig_from_cam0 = cam1_from_cam0 itself: rotation Rz(90), centre (0.1, 0, 0); rig_from_cam1 = identity;
    # rig_from_cam2 = inv(cam2_from_cam1): centre (0, 0, -0.2).
    doc = {"cam0": kalibr_cam(), "cam1": kalibr_cam(t_cn_cnm1=rigid(RZ90, [0.1, 0.0, 0.0])),
           "cam2": kalibr_cam(t_cn_cnm1=rigid(IDENT, [0.0, 0.0, 0.2]))}
    rig = read_rig(kalibr_camchain(tmp_path / "camchain.yaml", doc), rig_frame="cam1")
    assert rig.rig_frame == "cam1"
    c0, c1, c2 = rig.cameras
    assert same_rotation(c0.q_rig_from_cam, [S, 0, 0, S])
    np.testing.assert_allclose(c0.t_rig_from_cam, [0.1, 0.0, 0.0], atol=1e-15)
    assert same_rotation(c1.q_rig_from_cam, [1, 0, 0, 0]) and np.allclose(c1.t_rig_from_cam, 0, atol=1e-15)
    np.testing.assert_allclose(c2.t_rig_from_cam, [0.0, 0.0, -0.2], atol=1e-15)


def test_camera_frame_from_t_cam_imu_when_there_is_no_chain(tmp_path):
    # cam0_from_imu = [I | (0, 0, -0.05)], cam1_from_imu = [I | (0.1, 0, -0.05)]:
    # cam1_from_cam0 = [I | (0.1, 0, 0)], so in rig frame cam0 cam1's centre is (-0.1, 0, 0).
    doc = {"cam0": kalibr_cam(t_cam_imu=rigid(IDENT, [0.0, 0.0, -0.05])),
           "cam1": kalibr_cam(t_cam_imu=rigid(IDENT, [0.1, 0.0, -0.05]))}
    rig = read_rig(kalibr_camchain(tmp_path / "camchain-imucam.yaml", doc), rig_frame="cam0")
    np.testing.assert_allclose(rig.cameras[1].t_rig_from_cam, [-0.1, 0.0, 0.0], atol=1e-15)


def test_redundant_chain_transform_that_disagrees_is_noted(tmp_path):
    doc = {"cam0": kalibr_cam(), "cam1": kalibr_cam(t_cn_cnm1=rigid(IDENT, [0.1, 0.0, 0.0])),
           "T_cam1_cam0": rigid(IDENT, [0.105, 0.0, 0.0])}
    rig = read_rig(kalibr_camchain(tmp_path / "camchain.yaml", doc))
    assert any(n.startswith("warning: T_cam1_cam0 disagrees") and "5.000 mm" in n for n in rig.notes)


@pytest.mark.parametrize("case, where, needle", [
    ("nan-matrix", ("- [.nan", 0), "a 4x4 matrix of finite numbers"),
    ("inf-top-level", ("- [.inf", 0), "'T_cam1_cam0': a 4x4 matrix of finite numbers"),
    ("nan-intrinsics", ("intrinsics", 1), "'intrinsics': finite numbers"),
    ("inf-coeffs", ("distortion_coeffs", 0), "'distortion_coeffs': finite numbers"),
    ("nan-shift", ("timeshift_cam_imu", 0), "'timeshift_cam_imu': a finite number"),
    ("nan-imu", ("- [.nan", 0), "'T_cam_imu': a 4x4 matrix of finite numbers"),
    ("frame-missing", ("cam0:", 0), "camera cam3 (--rig-frame cam3)"),
    ("pair-unknown", ("T_cam2_cam0", 0), "T_camN_camM between two cameras"),
    ("no-chain", ("cam1:", 0), "cam1.T_cn_cnm1 (camN_from_camN-1), a top-level T_cam1_camM or T_cam_imu"),
    ("imu-missing", ("cam1:", 0), "cam1.T_cam_imu (rig frame imu)"),
    ("not-utf8", ("rostopic", 0), "UTF-8"),
])
def test_bad_kalibr_files_are_refused_at_their_line(tmp_path, case, where, needle):
    m = rigid(IDENT, [0.1, 0.0, 0.0])
    doc = {"cam0": kalibr_cam(t_cam_imu=rigid(IDENT, [0.0, 0.0, 0.0])),
           "cam1": kalibr_cam(t_cn_cnm1=m, t_cam_imu=rigid(IDENT, [0.1, 0.0, 0.0]))}
    frame = "auto"
    if case == "nan-matrix":
        doc["cam1"]["T_cn_cnm1"] = rigid(IDENT, [0.1, 0.0, 0.0])
        doc["cam1"]["T_cn_cnm1"][1][0] = float("nan")
        frame = "cam0"
    elif case == "inf-top-level":
        del doc["cam1"]["T_cn_cnm1"]
        doc["T_cam1_cam0"] = rigid(IDENT, [0.1, 0.0, 0.0])
        doc["T_cam1_cam0"][2][0] = float("inf")
    elif case == "nan-intrinsics":
        doc["cam1"]["intrinsics"] = [460.0, float("nan"), 367.0, 248.0]
    elif case == "inf-coeffs":
        doc["cam0"]["distortion_coeffs"] = [float("inf"), 0.0, 0.0, 0.0]
    elif case == "nan-shift":
        doc["cam0"]["timeshift_cam_imu"] = float("nan")
    elif case == "nan-imu":
        doc["cam0"]["T_cam_imu"][0][0] = float("nan")
    elif case == "frame-missing":
        frame = "cam3"
    elif case == "pair-unknown":
        doc["T_cam2_cam0"] = m
    elif case == "no-chain":
        del doc["cam1"]["T_cn_cnm1"]
        del doc["cam0"]["T_cam_imu"]
        frame = "cam0"
    elif case == "imu-missing":
        del doc["cam1"]["T_cam_imu"]
        frame = "imu"
    path = kalibr_camchain(tmp_path / "camchain.yaml", doc)
    if case == "not-utf8":
        path.write_bytes(path.read_bytes().replace(b"/cam/image_raw", b"/cam/\xe9", 1))
    line = line_of_text(path, where[0], where[1]) if case != "frame-missing" else 1
    with pytest.raises(SourceLayoutError) as e:
        read_rig(path, rig_frame=frame)
    assert needle in str(e.value) and e.value.path == str(path) and e.value.line == line, str(e.value)


# --------------------------------------------------------------------------- lsi convert rig: the time base
def capture(tmp_path, rig_path):
    """Trajectory: identity at the origin at t = 0 s and at (2, 0, 0) at t = 1 s; one cam0 image at 0.25 s."""
    src = rig_path.parent
    traj = write_tum(src / "trajectory.txt", [(0.0, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)),
                                             (1.0, (2.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))])
    images = write_image_list(src / "images.txt", [(0.25, "cam0", "cam0/a.png")])
    return {"rig": rig_path, "trajectory": traj, "images": images}


def run(tmp_path, paths, out, *extra):
    return convert("rig", "--rig", paths["rig"], "--trajectory", paths["trajectory"], "--images", paths["images"],
                   tmp_path / out, "--max-gap-ms", "5000", *extra)


@pytest.mark.parametrize("extra, centre_x, base", [
    ((), 1.0, "imu"),                                       # rig frame imu: t_imu = 0.25 + 0.25 -> x = 1.0
    (("--rig-frame", "cam0"), 0.5, "camera"),               # a camera's poses: keyed by camera time -> 0.5
    (("--rig-frame", "cam0", "--time-base", "imu"), 1.0, "imu"),
    (("--time-base", "camera"), 0.5, "camera"),
])
def test_time_shift_is_applied_once_by_the_time_base(tmp_path, extra, centre_x, base):
    # cam0 = the IMU (identity T_cam_imu) with timeshift_cam_imu = 0.25 s (t_imu = t_cam + 0.25).
    src = tmp_path / "src"
    doc = {"cam0": kalibr_cam(t_cam_imu=rigid(IDENT, [0.0, 0.0, 0.0]), shift=0.25)}
    paths = capture(tmp_path, kalibr_camchain(src / "camchain-imucam.yaml", doc))
    res = run(tmp_path, paths, "out", *extra)
    assert res.code == 0, res.err
    ds = read_dataset(tmp_path / "out")
    _, t = pose_arrays(ds.frames)
    np.testing.assert_allclose(t[0], [centre_x, 0.0, 0.0], atol=1e-12)
    assert ds.manifest["sequences"]["camchain-imucam"]["time_base"] == base
    applied = ds.manifest["rigs"]["camchain-imucam"]["cameras"]["cam0"]["time_offset_ms"]
    assert applied == (250.0 if base == "imu" else 0.0)
    assert any("timeshift_cam_imu not applied (cam0 +250 ms)" in n for n in ds.manifest["notes"]) == (base == "camera")


def test_four_seasons_camchain_with_camera_keyed_poses(tmp_path):
    # 4Seasons: poses are world_from_cam0 keyed by camera time. With --rig-frame cam0 the top-level
    # T_cam1_cam0 places cam1 0.3005 m to the right (x) of cam0 and the -5 us shift is not applied: an
    # image at 0.25 s gets the pose at exactly 0.25 s (cam0 at x = 0.5, cam1 at x = 0.5 + 0.3005).
    src = tmp_path / "src"
    src.mkdir()
    paths = capture(tmp_path, four_seasons_like(src, imu_t1=-0.3045))
    write_image_list(paths["images"], [(0.25, "cam0", "cam0/a.png"), (0.25, "cam1", "cam1/a.png")])
    res = run(tmp_path, paths, "out", "--rig-frame", "cam0")
    assert res.code == 0, res.err
    ds = read_dataset(tmp_path / "out")
    _, t = pose_arrays(ds.frames)
    np.testing.assert_allclose(t, [[0.5, 0.0, 0.0], [0.8005, 0.0, 0.0]], atol=1e-12)
    assert any("disagree by 4.000 mm" in n for n in ds.manifest["notes"])
    assert len(set(ds.frames.column("location_id").to_pylist())) == 1


@pytest.mark.parametrize("extra", [("--rig-frame", "cam0"), ("--time-base", "camera")])
def test_kalibr_only_options_on_other_rigs_are_bad_usage(tmp_path, extra):
    paths = capture(tmp_path, write_lsi_rig(tmp_path / "src" / "rig.yaml", [camera("cam0")]))
    before = snapshot(tmp_path / "src")
    assert_refused(run(tmp_path, paths, "out", *extra), "--rig-frame and --time-base apply to Kalibr camchains "
                   "only", "is a rig file of format lsi", code=2)
    assert not (tmp_path / "out").exists() and snapshot(tmp_path / "src") == before


def test_rig_frame_spelling_is_checked_by_argparse(tmp_path):
    paths = capture(tmp_path, write_lsi_rig(tmp_path / "src" / "rig.yaml", [camera("cam0")]))
    res = run(tmp_path, paths, "out", "--rig-frame", "left")
    assert res.code == 2 and "argument --rig-frame: must be auto, imu or camN" in res.err
    assert not (tmp_path / "out").exists()


def test_nan_in_kalibr_file_exits_1_in_one_line(tmp_path):
    doc = {"cam0": kalibr_cam(t_cam_imu=rigid(IDENT, [0.0, 0.0, float("nan")]))}
    paths = capture(tmp_path, kalibr_camchain(tmp_path / "src" / "camchain-imucam.yaml", doc))
    line = line_of_text(paths["rig"], ".nan")
    assert_refused(run(tmp_path, paths, "out"), f"{paths['rig']}:{line}", "finite")
    assert not (tmp_path / "out").exists()
