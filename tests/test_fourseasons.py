"""``lsi convert 4seasons``: a recording in the real layout, checked by hand and against kapture's importer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from kit import assert_refused, convert, snapshot, write_png

from lsi_tools.core.geometry import Sim3, rotation_error_deg
from lsi_tools.core.io import read_dataset
from lsi_tools.core.schema import column_array, pose_arrays

C, S = float(np.cos(np.pi / 4)), float(np.sin(np.pi / 4))  # 90 deg about z: (C, 0, 0, S)
BASE = 1602074877 * 10**9
IDS = [BASE + k * 256 * 195_313 for k in range(4)]  # ~50 ms apart; multiples of 256 ns (exact in float64)
LAT0, LON0 = 48.1, 11.6
A, E2 = 6378137.0, 6.69437999014e-3  # WGS84


def ecef(lat: float, lon: float, h: float) -> np.ndarray:
    """Geodetic -> ECEF, the closed form."""
    la, lo = np.radians(lat), np.radians(lon)
    n = A / np.sqrt(1 - E2 * np.sin(la) ** 2)
    return np.array([(n + h) * np.cos(la) * np.cos(lo), (n + h) * np.cos(la) * np.sin(lo),
                     (n * (1 - E2) + h) * np.sin(la)])


def enu_quat_xyzw(lat: float, lon: float) -> list[float]:
    """ECEF_from_ENU rotation (columns east, north, up) as x, y, z, w."""
    la, lo = np.radians(lat), np.radians(lon)
    r = np.array([[-np.sin(lo), -np.sin(la) * np.cos(lo), np.cos(la) * np.cos(lo)],
                  [np.cos(lo), -np.sin(la) * np.sin(lo), np.cos(la) * np.sin(lo)],
                  [0.0, np.cos(la), np.sin(la)]])
    w = np.sqrt(1 + np.trace(r)) / 2
    return [(r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w), (r[1, 0] - r[0, 1]) / (4 * w), w]


def fmt(vals) -> str:
    return ",".join(repr(float(v)) for v in vals)


IDENT = [0, 0, 0, 0, 0, 0, 1]


def write_recording(root: Path, gnss: list[tuple[int, list[float]]], *, scale: float = 2.0,
                    e_gpsw: list[float] | None = None, w_gpsw: list[float] = IDENT, s_as: list[float] = IDENT,
                    stereo_t: tuple[float, float, float] = (-0.3005, 0, 0), images: bool = True) -> Path:
    """The fake in the real layout: REC/ and REC/../calibration/."""
    rec, cal = root / "recording_2020-10-07_14-47-51", root / "calibration"
    rec.mkdir(parents=True)
    cal.mkdir(parents=True)
    e_gpsw = e_gpsw if e_gpsw is not None else [*ecef(LAT0, LON0, 0.0), *enu_quat_xyzw(LAT0, LON0)]
    for k, (fx, cx) in enumerate([(501.4757919305817, 421.7953735163109), (501.4757919305817, 420.5)]):
        (cal / f"undistorted_calib_{k}.txt").write_text(
            f"Pinhole {fx} {fx} {cx} 167.65799492501083 0.0 0.0 0.0 0.0\n800 400\ncrop\n800 400\n")
    tx, ty, tz = stereo_t
    (cal / "undistorted_calib_stereo.txt").write_text(f"1 0 0 {tx}\n0 1 0 {ty}\n0 0 1 {tz}\n0 0 0 1\n")
    blocks = [("transform_S_AS", s_as), ("TS_cam_imu", IDENT), ("transform_w_gpsw", w_gpsw),
              ("transform_gps_imu", IDENT), ("transform_e_gpsw", e_gpsw)]
    (rec / "Transformations.txt").write_text("".join(
        f"# {name}: translation vector, rotation quaternion\n{fmt(v)}\n\n" for name, v in blocks)
        + f"# GNSS scale\n{scale!r}\n")
    (rec / "GNSSPoses.txt").write_text(
        "# timestamp_ns, tran_x, tran_y, tran_z, quat_x, quat_y, quat_z, quat_w, scale, fusion_quality, v3\n"
        + "".join(f"{i},{fmt(p)},{scale!r},1,1\n" for i, p in gnss))
    (rec / "times.txt").write_text("".join(f"{i} {i // 10**9}.{i % 10**9:09d} 2.5\n" for i in IDS))
    if images:
        for i in IDS:
            for cam in ("cam0", "cam1"):
                write_png(rec / "undistorted_images" / cam / f"{i}.png", 800, 400)
    return rec


# GNSSPoses rows: tx ty tz qx qy qz qw (world_from_cam0 in the SLAM world)
HAND = [(IDS[0], [0, 0, 0, 0, 0, 0, 1]), (IDS[2], [10, 0, 0, 0, 0, S, C])]


def test_gnss_poses_by_hand_in_enu_at_the_first_frame(tmp_path):
    rec = write_recording(tmp_path, HAND)
    assert convert("4seasons", rec, tmp_path / "out").code == 0
    ds = read_dataset(tmp_path / "out")
    q, t = pose_arrays(ds.frames)
    row = {i: r for r, i in enumerate(column_array(ds.frames, "image_id").tolist())}
    seq = "recording_2020-10-07_14-47-51"
    # e_gpsw is ENU at (LAT0, LON0) placed at the first centre, w_gpsw = S_AS = identity: the world is the SLAM
    # world scaled by the GNSS scale 2
    b0, b1 = row[f"{seq}/cam0/{IDS[2]}"], row[f"{seq}/cam1/{IDS[2]}"]
    np.testing.assert_allclose(t[b0], [20, 0, 0], atol=1e-6)
    np.testing.assert_allclose(q[b0], [C, 0, 0, S], atol=1e-12)
    # cam1 0.3005 m to the right of cam0 (cam0's x axis points along world y after the 90 deg turn)
    np.testing.assert_allclose(t[b1], [20, 0.3005, 0], atol=1e-6)
    np.testing.assert_allclose(t[row[f"{seq}/cam1/{IDS[0]}"]], [0.3005, 0, 0], atol=1e-6)
    a0 = row[f"{seq}/cam0/{IDS[0]}"]
    f = ds.frames
    assert abs(f.column("lat")[a0].as_py() - LAT0) < 1e-9 and abs(f.column("lon")[a0].as_py() - LON0) < 1e-9
    assert abs(f.column("geo_height")[a0].as_py()) < 1e-6
    geo = ds.manifest["georef"]
    assert geo["crs"] == "EPSG:4978"
    ecef_from_world = Sim3.from_json(geo["crs_from_world"])
    east = np.array([-np.sin(np.radians(LON0)), np.cos(np.radians(LON0)), 0])
    np.testing.assert_allclose(ecef_from_world.apply(t[b0:b0 + 1])[0], ecef(LAT0, LON0, 0) + 20 * east, atol=1e-6)
    assert f.column("location_id")[b0].as_py() == f.column("location_id")[b1].as_py() == f"{seq}/{IDS[2]}"
    assert f.column("params")[b1].as_py() == [501.4757919305817, 501.4757919305817, 420.5, 167.65799492501083]
    assert f.column("timestamp_us")[b0].as_py() == (IDS[2] + 500) // 1000
    assert f.column("image_path")[b1].as_py() == f"images/undistorted_images/cam1/{IDS[2]}.png"
    assert ds.manifest["left_out"]["count"] == 4 and ds.manifest["left_out"]["frames"] == [IDS[1], IDS[3]]


def test_a_gnss_header_without_hash_is_read_by_name_too(tmp_path):
    rec = write_recording(tmp_path, HAND, images=False)
    text = (rec / "GNSSPoses.txt").read_text().removeprefix("# ")
    (rec / "GNSSPoses.txt").write_text(text)
    assert convert("4seasons", rec, tmp_path / "out").code == 0
    frames = read_dataset(tmp_path / "out").frames
    _, t = pose_arrays(frames)
    row = {i: r for r, i in enumerate(column_array(frames, "image_id").tolist())}
    np.testing.assert_allclose(t[row[f"recording_2020-10-07_14-47-51/cam0/{IDS[2]}"]], [20, 0, 0], atol=1e-6)


def test_stereo_matrix_is_cam1_from_cam0(tmp_path):
    # cam1_from_cam0 t = (-0.3, -0.02, 0.01): cam1's centre in cam0 = (0.3, 0.02, -0.01)
    rec = write_recording(tmp_path, HAND[:1], stereo_t=(-0.3, -0.02, 0.01), images=False)
    assert convert("4seasons", rec, tmp_path / "out").code == 0
    ds = read_dataset(tmp_path / "out")
    _, t = pose_arrays(ds.frames)
    cam = column_array(ds.frames, "camera_id").tolist()
    np.testing.assert_allclose(t[cam.index("cam1")], [0.3, 0.02, -0.01], atol=1e-6)
    assert ds.frames.column("image_path").null_count == 2


def test_vio_poses_are_taken_in_their_own_frame(tmp_path):
    rec = write_recording(tmp_path, HAND)
    (rec / "result.txt").write_text("".join(
        f"{i // 10**9}.{i % 10**9 // 1000:06d} {k} 0 1 0 0 0 1\n" for k, i in enumerate(IDS)))  # us precision
    assert convert("4seasons", rec, tmp_path / "out", "--poses", "vio").code == 0
    ds = read_dataset(tmp_path / "out")
    _, t = pose_arrays(ds.frames)
    assert ds.manifest["georef"] is None and ds.frames.column("lat").null_count == 8
    cam = column_array(ds.frames, "camera_id").tolist()
    np.testing.assert_allclose(t[[i for i, c in enumerate(cam) if c == "cam0"]],
                               [[k, 0, 1] for k in range(4)], atol=1e-12)


def test_agrees_with_kapture_import_4seasons(tmp_path):
    pytest.importorskip("quaternion")
    kapture = pytest.importorskip("kapture")
    imp = pytest.importorskip("tools.kapture_import_4seasons")
    csv = pytest.importorskip("kapture.io.csv")
    from kapture.io.records import TransferAction

    rng = np.random.default_rng(11)

    def rnd_pose(spread: float) -> list[float]:
        q = rng.normal(size=4)
        return [*rng.uniform(-spread, spread, 3), *(q / np.linalg.norm(q))]

    gnss = [(i, rnd_pose(50)) for i in IDS[:3]]
    rec = write_recording(tmp_path, gnss, scale=1.7, w_gpsw=rnd_pose(20), s_as=rnd_pose(5))
    imp.import_4seasons_sequence(str(tmp_path / "calibration"), str(rec), str(tmp_path / "kap"),
                                 TransferAction.skip, True)
    kd = csv.kapture_from_dir(str(tmp_path / "kap"))
    kapture.rigs_remove_inplace(kd.trajectories, kd.rigs)
    assert convert("4seasons", rec, tmp_path / "out").code == 0
    ds = read_dataset(tmp_path / "out")
    q, t = pose_arrays(ds.frames)
    ecef_from_world = Sim3.from_json(ds.manifest["georef"]["crs_from_world"])
    q_ecef, c_ecef = ecef_from_world.apply_poses(q, t)
    ts = (column_array(ds.frames, "timestamp_us").astype(np.int64))
    ids = [int(i.rsplit("/", 1)[1]) for i in column_array(ds.frames, "image_id").tolist()]
    cams = column_array(ds.frames, "camera_id").tolist()
    assert len(ids) == 6 and all(abs(i // 1000 - u) <= 1 for i, u in zip(ids, ts, strict=True))
    for r, (i, cam) in enumerate(zip(ids, cams, strict=True)):
        ecef_from_cam = kd.trajectories[i, cam].inverse()
        np.testing.assert_allclose(c_ecef[r], ecef_from_cam.t_raw, atol=1e-6, rtol=0)
        assert rotation_error_deg(q_ecef[r:r + 1], np.array([ecef_from_cam.r_raw]))[0] < 1e-6
        assert kd.sensors[cam].camera_params[2:] == ds.frames.column("params")[r].as_py()
    # lat/lon against kapture's ECEF centres
    from pyproj import Transformer

    lon, lat, _ = Transformer.from_crs("EPSG:4978", "EPSG:4979", always_xy=True).transform(*c_ecef.T)
    np.testing.assert_allclose(ds.frames.column("lat").to_numpy(), lat, atol=1e-9)
    np.testing.assert_allclose(ds.frames.column("lon").to_numpy(), lon, atol=1e-9)


def edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, (path, old)
    path.write_text(text.replace(old, new, 1))


R = "recording_2020-10-07_14-47-51"
G0 = f"{IDS[0]},0.0,0.0,0.0,0.0,0.0,0.0,1.0"
BAD = [  # (file under tmp_path, old, new, file:line, needle)
    (f"{R}/GNSSPoses.txt", "quat_w", "quat_v", "GNSSPoses.txt:1", "a header naming timestamp_ns"),
    (f"{R}/GNSSPoses.txt", G0, f"{IDS[0]},0.0,0.0,0.0,0.0,0.0,0.0,0.0", "GNSSPoses.txt:2", "non-zero, finite"),
    (f"{R}/GNSSPoses.txt", G0, f"{IDS[0]},0.0,0.0,0.0,0.0,0.0,0.0,2.0", "GNSSPoses.txt:2", "a unit"),
    (f"{R}/GNSSPoses.txt", G0, f"{IDS[0]},nan,0.0,0.0,0.0,0.0,0.0,1.0", "GNSSPoses.txt:2", "a finite position"),
    (f"{R}/GNSSPoses.txt", G0, f"{IDS[0]},0.0,0.0,0.0,0.0", "GNSSPoses.txt:2", "11 fields"),
    (f"{R}/GNSSPoses.txt", G0, f"{IDS[3]},0.0,0.0,0.0,0.0,0.0,0.0,1.0", "GNSSPoses.txt:3", "strictly increasing"),
    (f"{R}/Transformations.txt", "# transform_e_gpsw", "# transform_e_gps", "Transformations.txt",
     "no transform_e_gpsw"),
    (f"{R}/Transformations.txt", "# TS_cam_imu", "# transform_S_AS", "Transformations.txt:4", "each block once"),
    (f"{R}/Transformations.txt", "0.0,0.0,0.0,0.0,0.0,0.0,1.0\n", "0.0,0.0,0.0,0.0,0.0,1.0\n",
     "Transformations.txt:2", "7 values"),
    (f"{R}/Transformations.txt", "0.0,0.0,0.0,0.0,0.0,0.0,1.0\n", "0.0,0.0,0.0,0.0,0.0,0.0,0.0\n",
     "Transformations.txt:2", "non-zero, finite"),
    (f"{R}/Transformations.txt", "# GNSS scale\n2.0", "# GNSS scale\n0.0", "Transformations.txt:17",
     "one positive GNSS scale"),
    ("calibration/undistorted_calib_1.txt", "0.0 0.0 0.0 0.0", "0.1 0.0 0.0 0.0", "undistorted_calib_1.txt:1",
     "no distortion"),
    ("calibration/undistorted_calib_0.txt", "Pinhole 501.4757919305817", "Pinhole 0.0", "undistorted_calib_0.txt:1",
     "in pixels"),
    ("calibration/undistorted_calib_0.txt", "Pinhole 501.4757919305817", "Pinhole nan", "undistorted_calib_0.txt:1",
     "a finite number for fx"),
    ("calibration/undistorted_calib_0.txt", "800 400\ncrop", "800\ncrop", "undistorted_calib_0.txt:2",
     "the image size"),
    ("calibration/undistorted_calib_0.txt", "crop", "full", "undistorted_calib_0.txt:3", "'crop'"),
    ("calibration/undistorted_calib_stereo.txt", "1 0 0 -0.3005", "1 0.1 0 -0.3005",
     "undistorted_calib_stereo.txt:1", "a rigid transform"),
    (f"{R}/times.txt", f"{IDS[1]} ", f"{IDS[1] + 5000} ", "times.txt:2", "t_s equal to frame_id_ns"),
    (f"{R}/times.txt", f"{IDS[2]} {IDS[2] // 10**9}.{IDS[2] % 10**9:09d}", f"{IDS[1]} {IDS[1] // 10**9}."
     f"{IDS[1] % 10**9:09d}", "times.txt:3", "frame ids strictly increasing"),
]


@pytest.mark.parametrize("name, old, new, where, needle", BAD)
def test_bad_input_exit_1_names_file_and_line(tmp_path, name, old, new, where, needle):
    rec = write_recording(tmp_path / "src", HAND, images=False)
    edit(tmp_path / "src" / name, old, new)
    before = snapshot(tmp_path / "src")
    res = convert("4seasons", rec, tmp_path / "out")
    assert_refused(res, where, needle)
    assert not (tmp_path / "out").exists() and snapshot(tmp_path / "src") == before


def test_an_image_link_leaving_the_recording_is_refused(tmp_path):
    rec = write_recording(tmp_path / "src", HAND, images=False)
    write_png(tmp_path / "elsewhere.png", 800, 400)
    (rec / "undistorted_images" / "cam1").mkdir(parents=True)
    (rec / "undistorted_images" / "cam1" / f"{IDS[2]}.png").symlink_to(tmp_path / "elsewhere.png")
    res = convert("4seasons", rec, tmp_path / "out")
    assert_refused(res, f"cam1/{IDS[2]}.png", "a link to")
    assert not (tmp_path / "out").exists()
