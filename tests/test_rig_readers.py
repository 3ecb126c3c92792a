"""Rig calibration and trajectory readers against values worked out by hand in each test."""

from __future__ import annotations

import json

import numpy as np
import pytest
from rig_fakes import S, camera, kalibr_cam, kalibr_camchain, write_lsi_rig, write_tum

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.ingest.readers.image_list import read_image_list
from lsi_tools.ingest.readers.rigs import read_rig
from lsi_tools.ingest.readers.trajectories import read_trajectory

# Rz(90 deg) as a matrix; its transpose is Rz(-90 deg).
RZ90 = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]


def rigid(r: list[list[float]], t: list[float]) -> list[list[float]]:
    return [r[0] + [t[0]], r[1] + [t[1]], r[2] + [t[2]], [0.0, 0.0, 0.0, 1.0]]


IDENT = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]


def same_rotation(q, expected) -> bool:
    q, e = np.asarray(q, float), np.asarray(expected, float)
    return bool(np.allclose(q, e, atol=1e-12) or np.allclose(q, -e, atol=1e-12))


# --------------------------------------------------------------------------- rig files
@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_lsi_rig_file(tmp_path, suffix):
    cams = [camera("cam0"), camera("cam1", q=(S, 0.0, 0.0, S), t=(0.1, 0.2, 1.5), time_offset_ms=-2.5,
                                    is_ceiling=True, model="OPENCV", params=[1, 2, 3, 4, 5, 6, 7, 8])]
    rig = read_rig(write_lsi_rig(tmp_path / f"rig{suffix}", cams))
    assert rig.format == "lsi" and rig.rig_id == "trolley" and rig.camera_ids() == ["cam0", "cam1"]
    c1 = rig.cameras[1]
    assert same_rotation(c1.q_rig_from_cam, [S, 0, 0, S])
    assert c1.t_rig_from_cam.tolist() == [0.1, 0.2, 1.5]
    assert c1.time_offset_ms == -2.5 and c1.is_ceiling is True
    assert c1.model == "OPENCV" and c1.params == (1, 2, 3, 4, 5, 6, 7, 8) and (c1.width, c1.height) == (640, 480)
    assert rig.cameras[0].time_offset_ms == 0.0 and rig.cameras[0].is_ceiling is None


def test_kalibr_chain_of_three_cameras_cam0_frame(tmp_path):
    # cam1_from_cam0 = [Rz(90) | (0.1, 0, 0)], cam2_from_cam1 = [I | (0, 0, 0.2)].
    # By hand: cam1's centre in cam0 = -Rz(90)^T (0.1, 0, 0) = (0, 0.1, 0), rotation rig_from_cam1 = Rz(-90).
    # cam2's centre in cam1 is (0, 0, -0.2); in cam0: Rz(90)^T ((0, 0, -0.2) - (0.1, 0, 0)) = (0, 0.1, -0.2).
    chain = {"cam0": kalibr_cam(),
             "cam1": kalibr_cam(t_cn_cnm1=rigid(RZ90, [0.1, 0.0, 0.0]), dist="equidistant",
                                coeffs=[0.1, 0.2, 0.3, 0.4]),
             "cam2": kalibr_cam(t_cn_cnm1=rigid(IDENT, [0.0, 0.0, 0.2]), dist="none")}
    rig = read_rig(kalibr_camchain(tmp_path / "camchain.yaml", chain))
    assert rig.format == "kalibr" and rig.rig_frame == "cam0"
    c0, c1, c2 = rig.cameras
    assert same_rotation(c0.q_rig_from_cam, [1, 0, 0, 0]) and np.allclose(c0.t_rig_from_cam, 0)
    assert same_rotation(c1.q_rig_from_cam, [S, 0, 0, -S])
    assert np.allclose(c1.t_rig_from_cam, [0.0, 0.1, 0.0], atol=1e-15)
    assert same_rotation(c2.q_rig_from_cam, [S, 0, 0, -S])
    assert np.allclose(c2.t_rig_from_cam, [0.0, 0.1, -0.2], atol=1e-15)
    # Kalibr pinhole-radtan [fu fv pu pv] + [k1 k2 r1 r2] is COLMAP OPENCV in the same order.
    assert c0.model == "OPENCV" and c0.params == (460.0, 458.0, 367.0, 248.0, -0.28, 0.07, 0.0002, 0.00002)
    assert c1.model == "OPENCV_FISHEYE" and c1.params[4:] == (0.1, 0.2, 0.3, 0.4)
    assert c2.model == "PINHOLE" and c2.params == (460.0, 458.0, 367.0, 248.0)
    assert (c0.width, c0.height) == (752, 480)


def test_kalibr_imu_frame_and_timeshift(tmp_path):
    # cam0_from_imu = [I | (0, 0, -0.05)] -> cam0 centre in the imu frame (0, 0, 0.05).
    # cam1_from_imu = cam1_from_cam0 * cam0_from_imu = [Rz(90) | Rz(90)(0, 0, -0.05) + (0.1, 0, 0)]
    #              = [Rz(90) | (0.1, 0, -0.05)] -> centre -Rz(-90)(0.1, 0, -0.05) = (0, 0.1, 0.05).
    chain = {"cam0": kalibr_cam(t_cam_imu=rigid(IDENT, [0.0, 0.0, -0.05]), shift=0.0042),
             "cam1": kalibr_cam(t_cn_cnm1=rigid(RZ90, [0.1, 0.0, 0.0]),
                                t_cam_imu=rigid(RZ90, [0.1, 0.0, -0.05]), shift=-0.001)}
    rig = read_rig(kalibr_camchain(tmp_path / "camchain-imucam.yaml", chain))
    assert rig.rig_frame == "imu" and not rig.notes
    c0, c1 = rig.cameras
    assert np.allclose(c0.t_rig_from_cam, [0, 0, 0.05], atol=1e-15)
    assert np.allclose(c1.t_rig_from_cam, [0.0, 0.1, 0.05], atol=1e-15)
    assert same_rotation(c1.q_rig_from_cam, [S, 0, 0, -S])
    # t_imu = t_cam + shift: looked up at t_image + 4.2 ms.
    assert c0.time_offset_ms == pytest.approx(4.2, abs=1e-12) and c1.time_offset_ms == pytest.approx(-1.0)
    # Forcing cam0 as the rig frame uses the chain instead.
    rig0 = read_rig(tmp_path / "camchain-imucam.yaml", rig_frame="cam0")
    assert np.allclose(rig0.cameras[1].t_rig_from_cam, [0, 0.1, 0], atol=1e-15)


def test_kalibr_inconsistent_chain_is_noted_and_omni_has_no_colmap_model(tmp_path):
    chain = {"cam0": kalibr_cam(t_cam_imu=rigid(IDENT, [0.0, 0.0, 0.0]), model="omni",
                                intr=[0.9, 460.0, 458.0, 367.0, 248.0]),
             "cam1": kalibr_cam(t_cn_cnm1=rigid(IDENT, [0.1, 0.0, 0.0]), t_cam_imu=rigid(IDENT, [0.2, 0.0, 0.0]))}
    rig = read_rig(kalibr_camchain(tmp_path / "camchain.yaml", chain))
    assert rig.cameras[0].model is None and rig.cameras[0].params is None
    assert any("omni" in n for n in rig.notes)
    assert any("disagree by 100.000 mm" in n for n in rig.notes)


def test_kalibr_matrix_that_is_not_a_rotation(tmp_path):
    chain = {"cam0": kalibr_cam(), "cam1": kalibr_cam(t_cn_cnm1=rigid([[2.0, 0, 0], [0, 1, 0], [0, 0, 1]], [0, 0, 0]))}
    path = kalibr_camchain(tmp_path / "camchain.yaml", chain)
    with pytest.raises(SourceLayoutError, match="a rotation") as e:
        read_rig(path)
    assert e.value.path == str(path) and e.value.line == path.read_text().splitlines().index("  T_cn_cnm1:") + 1


def test_colmap_rig_config(tmp_path):
    # camera2: cam_from_rig = [Ry(90) | (0, 0, 1)]. By hand: rig_from_cam = Ry(-90) = (S, 0, -S, 0) and the
    # centre -Ry(90)^T (0, 0, 1) = -(-1, 0, 0) = (1, 0, 0).
    doc = [{"cameras": [{"image_prefix": "rig1/camera1/", "ref_sensor": True},
                        {"image_prefix": "rig1/camera2/", "cam_from_rig_rotation": [S, 0.0, S, 0.0],
                         "cam_from_rig_translation": [0, 0, 1], "camera_model_name": "SIMPLE_PINHOLE",
                         "camera_params": [500, 320, 240]}]}]
    p = tmp_path / "rig_config.json"
    p.write_text(json.dumps(doc, indent=2))
    rig = read_rig(p)
    assert rig.format == "colmap" and rig.camera_ids() == ["camera1", "camera2"] and rig.rig_frame == "camera1"
    c2 = rig.cameras[1]
    assert same_rotation(c2.q_rig_from_cam, [S, 0, -S, 0])
    assert np.allclose(c2.t_rig_from_cam, [1, 0, 0], atol=1e-15)
    assert c2.model == "SIMPLE_PINHOLE" and c2.params == (500, 320, 240) and c2.width is None


def test_malformed_yaml_names_the_line(tmp_path):
    p = tmp_path / "rig.yaml"
    p.write_text("lsi_rig: 1\nrig_id: r\ncameras:\n  - id: cam0\n    params: [1, 2\n  - id: cam1\n")
    with pytest.raises(SourceLayoutError, match="valid YAML") as e:
        read_rig(p)
    assert e.value.line == 6


def test_lsi_rig_quaternion_that_is_not_a_rotation(tmp_path):
    p = write_lsi_rig(tmp_path / "rig.yaml", [camera("cam0"), camera("cam1", q=(1.0, 1.0, 0.0, 0.0))])
    with pytest.raises(SourceLayoutError, match="rotation quaternion") as e:
        read_rig(p)
    lines = p.read_text().splitlines()
    assert e.value.line == [i for i, s in enumerate(lines, 1) if "q_wxyz" in s][1]


# --------------------------------------------------------------------------- trajectories
def test_tum_reader_puts_w_first(tmp_path):
    p = tmp_path / "t.txt"
    p.write_text("# t tx ty tz qx qy qz qw\n10.0 1 2 3 0 0 0.7071067811865476 0.7071067811865476\n"
                 "10.5 4 5 6 0 0 0 1\n")
    tr = read_trajectory(p)
    assert tr.format == "tum" and tr.times_ns.tolist() == [10_000_000_000, 10_500_000_000]
    assert np.allclose(tr.q_world_from_device, [[S, 0, 0, S], [1, 0, 0, 0]], atol=1e-15)
    assert tr.centre_world.tolist() == [[1, 2, 3], [4, 5, 6]]


def test_tum_reader_slow_path_accepts_tabs_and_several_spaces(tmp_path):
    p = tmp_path / "t.txt"
    p.write_text("10.0\t1 2 3  0 0 0 1\n\n11.0 1 2 3 0 0 0 1   \n")
    assert read_trajectory(p).times_s.tolist() == [10.0, 11.0]


def test_euroc_reader_ns_and_w_first(tmp_path):
    p = tmp_path / "data.csv"
    p.write_text("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], "
                 "q_RS_z [], v_x, v_y, v_z, bw_x, bw_y, bw_z, ba_x, ba_y, ba_z\n"
                 "1403636579758555392,4.68,-1.78,0.78,0.0,1.0,0.0,0.0," + ",".join(["0.1"] * 9) + "\n"
                 "1403636579763555584,4.69,-1.79,0.79,1.0,0.0,0.0,0.0," + ",".join(["0.1"] * 9) + "\n")
    tr = read_trajectory(p)
    assert tr.format == "euroc"
    assert tr.times_ns.tolist() == [1403636579758555392, 1403636579763555584]
    assert tr.q_world_from_device.tolist() == [[0, 1, 0, 0], [1, 0, 0, 0]]
    assert tr.centre_world[0].tolist() == [4.68, -1.78, 0.78]


def test_kapture_and_lamar_files_of_the_same_poses_agree(tmp_path):
    # The device's pose: world_from_device = [Rz(90) | (1, 2, 3)] at t=1000 us and identity at (0, 0, 0)
    # at t=2000 us. kapture stores device_from_world: rotation Rz(-90), translation -Rz(-90)(1, 2, 3) =
    # -(2, -1, 3) = (-2, 1, -3). LaMAR stores world_from_device as is.
    kap = tmp_path / "kapture" / "trajectories.txt"
    kap.parent.mkdir()
    kap.write_text("# kapture format: 1.1\n# timestamp, device_id, qw, qx, qy, qz, tx, ty, tz\n"
                   f"1000, rig, {S!r}, 0.0, 0.0, {-S!r}, -2.0, 1.0, -3.0\n2000, rig, 1, 0, 0, 0, 0, 0, 0\n")
    lam = tmp_path / "lamar" / "trajectories.txt"
    lam.parent.mkdir()
    lam.write_text("# timestamp, device_id, qw, qx, qy, qz, tx, ty, tz\n"
                   f"1000, rig, {S!r}, 0.0, 0.0, {S!r}, 1.0, 2.0, 3.0\n2000, rig, 1, 0, 0, 0, 0, 0, 0\n")
    a = read_trajectory(kap)                                  # detected from its header line
    b = read_trajectory(lam, fmt="lamar")
    for tr in (a, b):
        assert tr.times_s.tolist() == [1000e-6, 2000e-6] and tr.device_id == "rig"
        assert np.allclose(tr.q_world_from_device[0], [S, 0, 0, S], atol=1e-15)
        assert np.allclose(tr.centre_world[0], [1, 2, 3], atol=1e-15)
    with pytest.raises(SourceLayoutError, match="does not say which"):
        read_trajectory(lam)                                 # no header: kapture or LaMAR is ambiguous


def test_kapture_several_devices_needs_device(tmp_path):
    p = tmp_path / "trajectories.txt"
    p.write_text("# kapture format: 1.1\n1, a, 1, 0, 0, 0, 0, 0, 0\n1, b, 1, 0, 0, 0, 0, 0, 0\n"
                 "2, b, 1, 0, 0, 0, 1, 0, 0\n1, a, 1, 0, 0, 0, 0, 0, 0\n")
    with pytest.raises(SourceLayoutError, match="--device"):
        read_trajectory(p)
    assert read_trajectory(p, device="b", unit="s").centre_world[:, 0].tolist() == [0, -1]
    with pytest.raises(SourceLayoutError, match="strictly increasing") as e:
        read_trajectory(p, device="a")
    assert e.value.line == 5


def test_non_monotonic_and_non_unit_trajectory_name_the_line(tmp_path):
    rows = [(0.0, (0, 0, 0), (1, 0, 0, 0)), (1.0, (0, 0, 0), (1, 0, 0, 0)), (0.5, (0, 0, 0), (1, 0, 0, 0))]
    with pytest.raises(SourceLayoutError, match="strictly increasing") as e:
        read_trajectory(write_tum(tmp_path / "a.txt", rows))
    assert e.value.line == 4  # header + 3rd row
    assert e.value.found == "0.5 s after 1.0 s"  # plain numbers, no numpy reprs
    rows[2] = (2.0, (0, 0, 0), (0.5, 0.5, 0, 0))
    with pytest.raises(SourceLayoutError, match="a rotation") as e:
        read_trajectory(write_tum(tmp_path / "b.txt", rows))
    assert e.value.line == 4
    p = tmp_path / "c.txt"
    p.write_text("0 0 0 0 0 0 0 1\n1 0 0 zero 0 0 0 1\n")
    with pytest.raises(SourceLayoutError) as e:
        read_trajectory(p)
    assert e.value.line == 2


# --------------------------------------------------------------------------- image lists
def test_text_image_list_path_is_the_rest_of_the_line(tmp_path):
    p = tmp_path / "images.txt"
    p.write_text("# t cam path\n1.5 cam0 a/x.jpg\n\n2.25 cam1 b/with space.jpg\n")
    il = read_image_list(p)
    assert il.times_s.tolist() == [1.5, 2.25] and il.camera.tolist() == ["cam0", "cam1"]
    assert il.rel_path.tolist() == ["a/x.jpg", "b/with space.jpg"] and il.root == tmp_path
    assert il.line_of(1) == (p, 4)


def test_euroc_image_lists(tmp_path):
    for cam in ("cam0", "cam1"):
        d = tmp_path / "mav0" / cam
        d.mkdir(parents=True)
        (d / "data.csv").write_text("#timestamp [ns],filename\n1403636579763555584,1403636579763555584.png\n")
    il = read_image_list(tmp_path / "mav0")
    assert il.camera.tolist() == ["cam0", "cam1"]
    assert il.rel_path.tolist() == ["cam0/data/1403636579763555584.png", "cam1/data/1403636579763555584.png"]
    assert il.times_ns[0] == 1403636579763555584 and il.root == tmp_path / "mav0"
    one = read_image_list(tmp_path / "mav0" / "cam1" / "data.csv")
    assert one.camera.tolist() == ["cam1"] and one.root == tmp_path / "mav0"


@pytest.mark.parametrize("sep", [" ", "  "])  # one space: pyarrow path; two: the line-by-line path
def test_decimal_timestamps_are_exact_nanoseconds(tmp_path, sep):
    p = tmp_path / "images.txt"
    p.write_text(f"1700000000.123456789{sep}cam0 a.jpg\n1700000000.5{sep}cam0 b.jpg\n"
                 f"1700000001{sep}cam0 c.jpg\n1700000001.0000000004{sep}cam0 d.jpg\n")
    il = read_image_list(p)
    assert il.times_ns.tolist() == [1_700_000_000_123_456_789, 1_700_000_000_500_000_000,
                                    1_700_000_001_000_000_000, 1_700_000_001_000_000_000]


def test_fast_and_line_by_line_readers_agree(tmp_path):
    from lsi_tools.ingest.readers.text_table import _fast_table, _slow_table

    rng = np.random.default_rng(1)
    rows = [f"{100 + i * 0.005:.3f}\t{x!r}  {y!r} {z!r} 0 0 0 1 \r" for i, (x, y, z) in
            enumerate(rng.normal(size=(50, 3)).tolist())]
    data = ("# header\n" + "\n".join(rows) + "\n").encode()
    fast = _fast_table(data, "tfffffff", " ")
    assert fast is not None   # tabs, double and trailing blanks and CRLF are normalised, not refused
    slow = _slow_table(tmp_path / "t.txt", data, "tfffffff", " ", "x", extra_ok=False)
    for a, b in zip(fast, slow, strict=True):
        assert a.dtype == b.dtype and a.tolist() == b.tolist()
    assert fast[0][1] == 100_005_000_000
