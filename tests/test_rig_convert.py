"""``lsi convert rig`` end to end on hand-made captures, checked against poses worked out by hand."""

from __future__ import annotations

import json

import numpy as np
import pytest
from kit import Result, assert_refused, jpeg_bytes
from rig_fakes import S, camera, two_sample_capture, write_image_list, write_lsi_rig, write_tum

from lsi_tools.cli import main
from lsi_tools.core.geometry import rotation_error_deg
from lsi_tools.core.io import read_dataset
from lsi_tools.core.schema import column_array, pose_arrays


def convert(paths, out, *extra) -> int:
    """The fakes' trajectories have 1 s intervals: allow them unless a test sets its own bound."""
    if "--max-gap-ms" not in extra:
        extra = (*extra, "--max-gap-ms", "5000")
    return main(["convert", "rig", "--rig", str(paths["rig"]), "--trajectory", str(paths["trajectory"]),
                 "--images", str(paths["images"]), str(out), "-q", *map(str, extra)])


def frames_by_id(out):
    ds = read_dataset(out)
    q, t = pose_arrays(ds.frames)
    ids = column_array(ds.frames, "image_id").tolist()
    return ds, {i: (q[k], t[k], k) for k, i in enumerate(ids)}


def test_interpolation_at_and_between_samples(tmp_path):
    # Trajectory: t=0 identity at the origin, t=1 Rz(90) at (2, 0, 0). cam1 sits at (0, 1, 0) in the rig.
    # At t=0.5 the rig is Rz(45) at (1, 0, 0), so cam1's centre is (1, 0, 0) + Rz(45)(0, 1, 0)
    # = (1 - S, S, 0) and its rotation Rz(45) = (cos 22.5, 0, 0, sin 22.5).
    cams = [camera("cam0"), camera("cam1", t=(0.0, 1.0, 0.0))]
    imgs = [(0.0, "cam0", "cam0/a.jpg"), (0.5, "cam0", "cam0/b.jpg"), (0.5, "cam1", "cam1/b.jpg"),
            (1.0, "cam1", "cam1/c.jpg")]
    paths = two_sample_capture(tmp_path / "src", cams, imgs)
    assert convert(paths, tmp_path / "out") == 0
    ds, f = frames_by_id(tmp_path / "out")
    c, s = np.cos(np.pi / 8), np.sin(np.pi / 8)
    q, t, _ = f["trolley/cam0/a"]
    assert np.allclose(q, [1, 0, 0, 0]) and np.allclose(t, 0)
    q, t, _ = f["trolley/cam0/b"]
    assert rotation_error_deg(q, [c, 0, 0, s])[0] < 1e-9 and np.allclose(t, [1, 0, 0], atol=1e-12)
    q, t, _ = f["trolley/cam1/b"]
    assert np.allclose(t, [1 - S, S, 0], atol=1e-12)
    q, t, _ = f["trolley/cam1/c"]  # exact sample: Rz(90) at (2, 0, 0) plus Rz(90)(0, 1, 0) = (-1, 0, 0)
    assert np.allclose(t, [1, 0, 0], atol=1e-12) and rotation_error_deg(q, [S, 0, 0, S])[0] < 1e-9
    interval = column_array(ds.frames, "interp_interval_ms").tolist()
    assert interval == [0.0, 1000.0, 1000.0, 0.0]
    assert column_array(ds.frames, "timestamp_us").tolist() == [0, 500000, 500000, 1000000]
    # location_id: the two images at t=0.5 are one rig shot
    loc = column_array(ds.frames, "location_id").tolist()
    assert loc[1] == loc[2] and len(set(loc)) == 3
    assert column_array(ds.frames, "camera_model").tolist() == ["PINHOLE"] * 4
    assert ds.frames.column("params").to_pylist()[0] == [500.0, 500.0, 320.0, 240.0]
    assert ds.manifest["rigs"]["trolley"]["cameras"]["cam1"]["rig_from_cam_t"] == [0.0, 1.0, 0.0]


def test_camera_time_offset_sign_and_global_offset(tmp_path):
    # t_trajectory = t_image + offset/1000: an image at 0.25 s with +250 ms is looked up at 0.5 s.
    cams = [camera("cam0", time_offset_ms=250.0)]
    paths = two_sample_capture(tmp_path / "src", cams, [(0.25, "cam0", "x.jpg")])
    assert convert(paths, tmp_path / "a") == 0
    _, f = frames_by_id(tmp_path / "a")
    assert np.allclose(f["trolley/x"][1], [1, 0, 0], atol=1e-12)
    assert convert(paths, tmp_path / "b", "--time-offset-ms", "500") == 0   # 0.25 + 0.25 + 0.5 = 1.0
    _, f = frames_by_id(tmp_path / "b")
    assert np.allclose(f["trolley/x"][1], [2, 0, 0], atol=1e-12)


def test_refuses_to_extrapolate_or_cross_long_gaps(tmp_path, capsys):
    traj = [(0.0, (0, 0, 0), (1, 0, 0, 0)), (0.1, (0.1, 0, 0), (1, 0, 0, 0)), (0.6, (0.6, 0, 0), (1, 0, 0, 0))]
    imgs = [(-0.01, "cam0", "early.jpg"), (0.05, "cam0", "ok.jpg"), (0.3, "cam0", "gap.jpg"),
            (0.6, "cam0", "end.jpg"), (0.61, "cam0", "late.jpg")]
    paths = two_sample_capture(tmp_path / "src", [camera("cam0")], imgs, traj)
    assert main(["convert", "rig", "--rig", str(paths["rig"]), "--trajectory", str(paths["trajectory"]),
                 "--images", str(paths["images"]), str(tmp_path / "out"), "--max-gap-ms", "200"]) == 0
    ds, f = frames_by_id(tmp_path / "out")
    assert sorted(f) == ["trolley/end", "trolley/ok"]
    left = ds.manifest["left_out"]
    assert left["count"] == 3
    assert left["by_reason"] == {"before_trajectory_start": 1, "after_trajectory_end": 1,
                                 "in_gap_longer_than_max": 1}
    assert {x["image"]: x["reason"] for x in left["images"]}["gap.jpg"] == "in_gap_longer_than_max"
    err = capsys.readouterr().err
    assert "3 of 5 images left out" in err
    # a larger bound lets the 500 ms interval through
    assert convert(paths, tmp_path / "out2", "--max-gap-ms", "600") == 0
    _, f = frames_by_id(tmp_path / "out2")
    assert np.allclose(f["trolley/gap"][1], [0.3, 0, 0], atol=1e-12)


def test_all_left_out_is_an_error(tmp_path, capsys):
    paths = two_sample_capture(tmp_path / "src", [camera("cam0")], [(5.0, "cam0", "x.jpg")])
    assert convert(paths, tmp_path / "out") == 1
    assert "no image has a pose" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_georef_lat_lon_and_ceiling_by_elevation(tmp_path):
    # The identity camera's optical axis (its z) is the rig's z = world up: it looks up (ceiling).
    # cam0 = Rx(-90) = (S, -S, 0, 0): its third column is (0, -sin(-90), cos(-90)) = (0, 1, 0), horizontal.
    cams = [camera("cam0", q=(S, -S, 0, 0)), camera("cam1")]
    imgs = [(0.0, "cam0", "a.jpg"), (0.0, "cam1", "b.jpg")]
    paths = two_sample_capture(tmp_path / "src", cams, imgs)
    geo = tmp_path / "src" / "georef.yaml"
    geo.write_text('crs: "+proj=tmerc +ellps=WGS84 +lon_0=11.5 +lat_0=48.1 +k=1 +x_0=0 +y_0=0"\n'
                   "crs_from_world: {scale: 1.0, q_wxyz: [1, 0, 0, 0], t: [0.0, 0.0, 500.0]}\n")
    assert convert(paths, tmp_path / "out", "--georef", geo) == 0
    ds, f = frames_by_id(tmp_path / "out")
    assert column_array(ds.frames, "is_ceiling").tolist() == [False, True]
    # Both centres are at the world origin = the projection origin: lat 48.1, lon 11.5, height 500.
    assert np.allclose(column_array(ds.frames, "lat"), 48.1, atol=1e-9)
    assert np.allclose(column_array(ds.frames, "lon"), 11.5, atol=1e-9)
    assert column_array(ds.frames, "geo_height").tolist() == [500.0, 500.0]
    assert ds.manifest["georef"]["crs_from_world"]["t"] == [0.0, 0.0, 500.0]


def test_ceiling_from_rig_file_wins(tmp_path):
    cams = [camera("cam0", is_ceiling=True)]
    paths = two_sample_capture(tmp_path / "src", cams, [(0.0, "cam0", "a.jpg")])
    assert convert(paths, tmp_path / "out") == 0
    ds = read_dataset(tmp_path / "out")
    assert column_array(ds.frames, "is_ceiling").tolist() == [True]
    assert ds.frames.column("upright_quarter_turns").to_pylist() == [None]


def test_images_linked_when_present(tmp_path):
    src = tmp_path / "src"
    cams = [camera("cam0")]
    paths = two_sample_capture(src, cams, [])
    write_image_list(paths["images"], [(0.0, "cam0", "cam0/a.jpg"), (0.5, "cam0", "cam0/b.jpg")], make_files=True)
    (src / "cam0" / "b.jpg").unlink()
    assert convert(paths, tmp_path / "out", "--image-mode", "copy") == 0
    ds = read_dataset(tmp_path / "out")
    assert column_array(ds.frames, "image_path").tolist() == ["images/trolley/cam0/a.jpg", None]
    assert (tmp_path / "out" / "images" / "trolley" / "cam0" / "a.jpg").read_bytes() == jpeg_bytes(640, 480)


def test_an_image_that_is_not_what_the_calibration_says_is_refused(tmp_path, capsys):
    src = tmp_path / "src"
    paths = two_sample_capture(src, [camera("cam0")], [])
    write_image_list(paths["images"], [(0.0, "cam0", "cam0/a.jpg"), (0.5, "cam0", "cam0/b.jpg")], make_files=True)
    (src / "cam0" / "b.jpg").write_bytes(jpeg_bytes(320, 240))
    _expect_error(capsys, convert(paths, tmp_path / "out", "--image-mode", "copy"), "b.jpg", "640x480", "320x240")
    assert not (tmp_path / "out").exists()
    (src / "cam0" / "b.jpg").write_bytes(b"not an image")
    _expect_error(capsys, convert(paths, tmp_path / "out", "--image-mode", "link"), "b.jpg", "readable JPEG or PNG")
    assert convert(paths, tmp_path / "out", "--image-mode", "none") == 0  # nothing is read or linked


def test_location_groups_follow_trajectory_time(tmp_path):
    # cam1's clock runs 3 ms ahead: its raw timestamps differ from cam0's by 3 ms, after the offset by 0.
    cams = [camera("cam0"), camera("cam1", time_offset_ms=-3.0)]
    imgs = [(0.1, "cam0", "a0.jpg"), (0.103, "cam1", "a1.jpg"), (0.2, "cam0", "b0.jpg"), (0.2037, "cam1", "b1.jpg")]
    paths = two_sample_capture(tmp_path / "src", cams, imgs)
    assert convert(paths, tmp_path / "out") == 0
    loc = column_array(read_dataset(tmp_path / "out").frames, "location_id").tolist()
    assert loc[0] == loc[1] and loc[2] == loc[3] and loc[0] != loc[2]


# --------------------------------------------------------------------------- bad input: exit 1, file:line
def _expect_error(capsys, rc, *needles):
    assert_refused(Result(rc, "", capsys.readouterr().err), *needles)


def test_unknown_camera_names_list_and_line(tmp_path, capsys):
    paths = two_sample_capture(tmp_path / "src", [camera("cam0")], [(0.0, "cam0", "a.jpg"), (0.5, "cam7", "b.jpg")])
    _expect_error(capsys, convert(paths, tmp_path / "out"), f"{paths['images']}:3", "cam7", "cam0")


def test_non_monotonic_trajectory_names_line(tmp_path, capsys):
    traj = [(0.0, (0, 0, 0), (1, 0, 0, 0)), (1.0, (0, 0, 0), (1, 0, 0, 0)), (1.0, (0, 0, 0), (1, 0, 0, 0))]
    paths = two_sample_capture(tmp_path / "src", [camera("cam0")], [(0.5, "cam0", "a.jpg")], traj)
    _expect_error(capsys, convert(paths, tmp_path / "out"), f"{paths['trajectory']}:4", "strictly increasing")


def test_malformed_rig_yaml_names_line(tmp_path, capsys):
    paths = two_sample_capture(tmp_path / "src", [camera("cam0")], [(0.5, "cam0", "a.jpg")])
    paths["rig"].write_text("lsi_rig: 1\nrig_id: [unclosed\ncameras: []\n")
    _expect_error(capsys, convert(paths, tmp_path / "out"), f"{paths['rig']}:3", "valid YAML")


def test_rotation_not_a_rotation_names_line(tmp_path, capsys):
    paths = two_sample_capture(tmp_path / "src", [camera("cam0", q=(0.0, 0.0, 0.0, 0.0))], [(0.5, "cam0", "a.jpg")])
    line = paths["rig"].read_text().splitlines().index("    q_wxyz:") + 1
    _expect_error(capsys, convert(paths, tmp_path / "out"), f"{paths['rig']}:{line}", "rotation")
    traj = [(0.0, (0, 0, 0), (2.0, 0, 0, 0)), (1.0, (0, 0, 0), (1, 0, 0, 0))]
    write_tum(paths["trajectory"], traj)
    write_lsi_rig(paths["rig"], [camera("cam0")])
    _expect_error(capsys, convert(paths, tmp_path / "out"), f"{paths['trajectory']}:2", "rotation")


def test_path_escaping_the_list_folder(tmp_path, capsys):
    paths = two_sample_capture(tmp_path / "src", [camera("cam0")], [(0.5, "cam0", "../../etc/passwd")])
    _expect_error(capsys, convert(paths, tmp_path / "out"), f"{paths['images']}:2", "inside the source root")


def test_duplicate_image_path(tmp_path, capsys):
    paths = two_sample_capture(tmp_path / "src", [camera("cam0")], [(0.5, "cam0", "a.jpg"), (0.6, "cam0", "a.jpg")])
    _expect_error(capsys, convert(paths, tmp_path / "out"), f"{paths['images']}:3", "once")


def test_no_overwrite_without_flag(tmp_path, capsys):
    paths = two_sample_capture(tmp_path / "src", [camera("cam0")], [(0.5, "cam0", "a.jpg")])
    assert convert(paths, tmp_path / "out") == 0
    _expect_error(capsys, convert(paths, tmp_path / "out"), "already exists")
    assert convert(paths, tmp_path / "out", "--overwrite") == 0


def test_manifest_records_inputs_and_conventions(tmp_path):
    paths = two_sample_capture(tmp_path / "src", [camera("cam0")], [(0.5, "cam0", "a.jpg")])
    assert convert(paths, tmp_path / "out") == 0
    m = json.loads((tmp_path / "out" / "dataset.json").read_text())
    assert set(m["source"]["files"]) == {f"rig:{paths['rig']}", f"trajectory:{paths['trajectory']}",
                                         f"images:{paths['images']}"}
    seq = m["sequences"]["trolley"]
    assert seq["trajectory_format"] == "tum" and seq["trajectory_poses"] == 2 and seq["max_gap_ms"] == 5000.0
    assert m["georef"] is None and m["world_frame"]["name"] == "slam"


@pytest.mark.parametrize("fmt", ["kapture", "lamar"])
def test_kapture_and_lamar_trajectories_convert_the_same(tmp_path, fmt):
    # world_from_rig at 0 s: identity at the origin; at 1 s: Rz(90) at (2, 0, 0). kapture stores the
    # inverse of the second: rotation Rz(-90), translation -Rz(-90)(2, 0, 0) = (0, 2, 0).
    src = tmp_path / "src"
    second = (f"{S!r}, 0, 0, {-S!r}, 0, 2, 0" if fmt == "kapture" else f"{S!r}, 0, 0, {S!r}, 2, 0, 0")
    traj = src / "trajectories.txt"
    src.mkdir()
    traj.write_text("# timestamp, device_id, qw, qx, qy, qz, tx, ty, tz\n0, rig, 1, 0, 0, 0, 0, 0, 0\n"
                    f"1000000, rig, {second}\n")
    paths = {"rig": write_lsi_rig(src / "rig.yaml", [camera("cam0")]), "trajectory": traj,
             "images": write_image_list(src / "images.txt", [(0.5, "cam0", "a.jpg")])}
    assert convert(paths, tmp_path / "out", "--trajectory-format", fmt) == 0
    _, f = frames_by_id(tmp_path / "out")
    q, t, _ = f["trolley/a"]
    assert np.allclose(t, [1, 0, 0], atol=1e-12)
    assert rotation_error_deg(q, [np.cos(np.pi / 8), 0, 0, np.sin(np.pi / 8)])[0] < 1e-9


def test_epoch_timestamps_keep_full_precision(tmp_path):
    # 200 Hz samples at Unix-epoch times; the image sits exactly halfway. As float64 epoch seconds the
    # weight would be off by up to ~5e-5 (0.2 us of 5 ms); from integer nanoseconds it is exactly 0.5.
    traj = [(1700000000.0, (0.0, 0, 0), (1, 0, 0, 0)), (1700000000.005, (1.0, 0, 0), (1, 0, 0, 0))]
    paths = two_sample_capture(tmp_path / "src", [camera("cam0")], [(1700000000.0025, "cam0", "a.jpg")], traj)
    assert convert(paths, tmp_path / "out") == 0
    ds, f = frames_by_id(tmp_path / "out")
    assert f["trolley/a"][1].tolist() == [0.5, 0.0, 0.0]
    assert column_array(ds.frames, "timestamp_us").tolist() == [1_700_000_000_002_500]


def test_symlinked_folder_leaving_the_list_folder_is_refused(tmp_path, capsys):
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    (outside / "a.jpg").write_bytes(b"x")
    paths = two_sample_capture(tmp_path / "src", [camera("cam0")], [(0.5, "cam0", "cam0/a.jpg")])
    (tmp_path / "src" / "cam0").symlink_to(outside, target_is_directory=True)
    _expect_error(capsys, convert(paths, tmp_path / "out"), f"{paths['images']}:2", "inside the source root")


def test_euroc_capture_with_kalibr_imu_rig(tmp_path):
    # Body (IMU) trajectory: identity at the origin at T, Rz(90) at (2, 0, 0) at T + 100 ms (w first).
    # cam0_from_imu = [I | (0, 0, -0.05)]: cam0's centre is (0, 0, 0.05) in the IMU frame.
    # The image at T + 50 ms: body Rz(45) at (1, 0, 0); cam0 centre (1, 0, 0) + Rz(45)(0, 0, 0.05) = (1, 0, 0.05).
    from rig_fakes import kalibr_cam, kalibr_camchain

    t0 = 1403636579758555392
    mav = tmp_path / "mav0"
    (mav / "cam0").mkdir(parents=True)
    (mav / "cam0" / "data.csv").write_text(f"#timestamp [ns],filename\n{t0 + 50_000_000},{t0 + 50_000_000}.png\n")
    gt = mav / "state_groundtruth_estimate0" / "data.csv"
    gt.parent.mkdir()
    gt.write_text("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], "
                  f"q_RS_z []\n{t0},0,0,0,1,0,0,0\n{t0 + 100_000_000},2,0,0,{S!r},0,0,{S!r}\n")
    eye = [[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, -0.05], [0, 0, 0, 1.0]]
    rig = kalibr_camchain(tmp_path / "camchain-imucam.yaml", {"cam0": kalibr_cam(t_cam_imu=eye)})
    assert main(["convert", "rig", "--rig", str(rig), "--trajectory", str(gt), "--images", str(mav),
                 str(tmp_path / "out"), "-q"]) == 0
    ds, f = frames_by_id(tmp_path / "out")
    q, t, _ = f[f"camchain-imucam/cam0/data/{t0 + 50_000_000}"]
    assert np.allclose(t, [1, 0, 0.05], atol=1e-12)
    assert rotation_error_deg(q, [np.cos(np.pi / 8), 0, 0, np.sin(np.pi / 8)])[0] < 1e-9
    assert column_array(ds.frames, "camera_model").tolist() == ["OPENCV"]
    assert ds.manifest["rigs"]["camchain-imucam"]["rig_frame"] == "imu"
    assert column_array(ds.frames, "timestamp_us").tolist() == [(t0 + 50_000_000 + 500) // 1000]
