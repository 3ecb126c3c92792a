"""``lsi convert kapture``: a kapture 1.1 folder, checked by hand and against kapture's own reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from kit import assert_refused, convert, snapshot, write_png

from lsi_tools.core.io import read_dataset
from lsi_tools.core.schema import column_array, pose_arrays

C, S = float(np.cos(np.pi / 4)), float(np.sin(np.pi / 4))  # 90 deg about z: (C, 0, 0, S)
HEADERS = {"sensors": "# sensor_id, name, sensor_type, [sensor_params]+",
           "rigs": "# rig_id, sensor_id, qw, qx, qy, qz, tx, ty, tz",
           "trajectories": "# timestamp, device_id, qw, qx, qy, qz, tx, ty, tz",
           "records_camera": "# timestamp, device_id, image_path"}


def write_kapture(root: Path, **files: list[str]) -> Path:
    """The fake, as kapture writes it: a format line, a column header, then ', '-separated rows."""
    (root / "sensors").mkdir(parents=True, exist_ok=True)
    for name, rows in files.items():
        text = "# kapture format: 1.1\n" + HEADERS[name] + "\n" + "".join(r + "\n" for r in rows)
        (root / "sensors" / f"{name}.txt").write_text(text)
    return root


SENSORS = ["cam0, left, camera, PINHOLE, 640, 480, 500, 500, 320, 240",
           "cam1, right, camera, OPENCV, 640, 480, 400, 410, 320, 240, 0.1, 0.01, 0, 0",
           "solo, , camera, SIMPLE_RADIAL, 100, 80, 90, 50, 40, -0.02",
           "gps, , gnss, EPSG:4326"]
RIGS = ["rig0, cam0, 1, 0, 0, 0, 0, 0, 0", "rig0, cam1, 1, 0, 0, 0, -0.5, 0, 0"]
TRAJ = [f"1000, rig0, {C!r}, 0, 0, {S!r}, 1, 0, 0", "2000, rig0, 1, 0, 0, 0, 0, 0, -2",
        "1000, solo, 1, 0, 0, 0, 3, 4, 5"]
RECORDS = ["1000, cam0, cam0/1000.png", "1000, cam1, cam1/1000.png", "2000, cam1, cam1/2000.png",
           "1500, cam0, cam0/1500.png", "1000, solo, solo/a.png"]


def hand_kapture(root: Path) -> Path:
    write_png(root / "sensors" / "records_data" / "cam0" / "1000.png", 640, 480)
    return write_kapture(root, sensors=SENSORS, rigs=RIGS, trajectories=TRAJ, records_camera=RECORDS)


def by_id(out: Path) -> tuple[object, dict[str, int], np.ndarray, np.ndarray]:
    ds = read_dataset(out)
    q, t = pose_arrays(ds.frames)
    return ds, {i: r for r, i in enumerate(column_array(ds.frames, "image_id").tolist())}, q, t


def test_rig_and_sensor_poses_by_hand_and_the_unposed_image_left_out(tmp_path):
    src = hand_kapture(tmp_path / "src")
    assert convert("kapture", src, tmp_path / "out").code == 0
    ds, row, q, t = by_id(tmp_path / "out")
    assert sorted(row) == ["kapture/cam0/1000", "kapture/cam1/1000", "kapture/cam1/2000", "kapture/solo/a"]
    # rig_from_world = (Rz(90), (1, 0, 0)): world_from_rig = Rz(-90), rig centre Rz(-90) (-1, 0, 0) = (0, 1, 0)
    np.testing.assert_allclose(t[row["kapture/cam0/1000"]], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(q[row["kapture/cam0/1000"]], [C, 0, 0, -S], atol=1e-15)
    # cam1_from_rig t = (-0.5, 0, 0): cam1 sits at (0.5, 0, 0) in the rig -> Rz(-90) (0.5 - 1, 0, 0) = (0, 0.5, 0)
    np.testing.assert_allclose(t[row["kapture/cam1/1000"]], [0, 0.5, 0], atol=1e-15)
    np.testing.assert_allclose(t[row["kapture/cam1/2000"]], [0.5, 0, 2], atol=1e-15)
    np.testing.assert_allclose(t[row["kapture/solo/a"]], [-3, -4, -5], atol=1e-15)
    np.testing.assert_allclose(q[row["kapture/solo/a"]], [1, 0, 0, 0], atol=1e-15)
    f = ds.frames
    r1 = row["kapture/cam1/1000"]
    assert f.column("camera_model")[r1].as_py() == "OPENCV" and f.column("width")[r1].as_py() == 640
    assert f.column("params")[r1].as_py() == [400, 410, 320, 240, 0.1, 0.01, 0, 0]
    assert f.column("location_id")[r1].as_py() == f.column("location_id")[row["kapture/cam0/1000"]].as_py() \
        == "kapture/rig0/1000"
    assert f.column("location_id")[row["kapture/solo/a"]].as_py() == "kapture/solo/1000"
    assert f.column("sequence")[r1].as_py() == "rig0" and f.column("camera_id")[r1].as_py() == "cam1"
    assert f.column("timestamp_us")[r1].as_py() == 1000
    assert f.column("image_path").to_pylist()[row["kapture/cam0/1000"]] == "images/cam0/1000.png"
    left = ds.manifest["left_out"]
    assert left["count"] == 1 and left["images"][0]["image"] == "cam0/1500.png"
    assert left["by_reason"]["no_pose_at_timestamp"] == 1
    assert any(n.startswith("warning: 1 of 5 images left out") for n in ds.manifest["notes"])


def test_interpolate_places_the_unposed_image_halfway(tmp_path):
    src = hand_kapture(tmp_path / "src")
    assert convert("kapture", src, tmp_path / "out", "--interpolate").code == 0
    ds, row, q, t = by_id(tmp_path / "out")
    r = row["kapture/cam0/1500"]
    # halfway between (Rz(-90), (0, 1, 0)) and (identity, (0, 0, 2)): Rz(-45), centre (0, 0.5, 1)
    np.testing.assert_allclose(t[r], [0, 0.5, 1], atol=1e-15)
    np.testing.assert_allclose(q[r], [np.cos(np.pi / 8), 0, 0, -np.sin(np.pi / 8)], atol=1e-15)
    assert ds.frames.column("interp_interval_ms")[r].as_py() == 1.0
    assert ds.frames.column("interp_interval_ms")[row["kapture/cam0/1000"]].as_py() == 0.0
    assert ds.manifest["left_out"]["count"] == 0


def test_interpolate_never_extrapolates_a_camera_trajectory(tmp_path):
    src = hand_kapture(tmp_path / "src")
    write_kapture(src, records_camera=[*RECORDS, "1500, solo, solo/b.png"])  # solo has one pose, at 1000
    assert convert("kapture", src, tmp_path / "out", "--interpolate").code == 0
    left = read_dataset(tmp_path / "out").manifest["left_out"]
    assert left["count"] == 1 and left["by_reason"]["after_trajectory_end"] == 1
    assert left["images"][0]["image"] == "solo/b.png"


def test_a_camera_pose_that_agrees_with_its_rig_pose_is_accepted(tmp_path):
    src = hand_kapture(tmp_path / "src")
    # cam1 at 2000 through the rig: cam1_from_world = (I, (-0.5, 0, -2)); the same written directly
    write_kapture(src, trajectories=[*TRAJ, "2000, cam1, 1, 0, 0, 0, -0.5, 0, -2.0000000001"])
    assert convert("kapture", src, tmp_path / "out").code == 0
    ds, row, _, t = by_id(tmp_path / "out")
    np.testing.assert_allclose(t[row["kapture/cam1/2000"]], [0.5, 0, 2], atol=1e-9)
    assert any("1 images posed both directly and through their rig" in n for n in ds.manifest["notes"])


def random_kapture(root: Path, rng: np.random.Generator) -> Path:
    def quat() -> np.ndarray:
        q = rng.normal(size=4)
        return q / np.linalg.norm(q)

    def pose(q: np.ndarray, t: np.ndarray) -> str:
        return ", ".join(repr(float(v)) for v in [*q, *t])

    cams = ["c0", "c1", "c2"]
    sensors = [f"{c}, , camera, SIMPLE_PINHOLE, 320, 240, {300 + i}, 160, 120" for i, c in enumerate(cams)]
    sensors.append("lone, , camera, PINHOLE, 64, 48, 50, 51, 32, 24")
    rigs = [f"rigA, {c}, {pose(quat(), rng.uniform(-1, 1, 3))}" for c in cams]
    times = np.sort(rng.choice(np.arange(10**15, 10**15 + 10**7), 30, replace=False))
    traj = [f"{ts}, rigA, {pose(quat(), rng.uniform(-500, 500, 3))}" for ts in times[:25]]
    traj += [f"{ts}, lone, {pose(quat(), rng.uniform(-500, 500, 3))}" for ts in times[::3]]
    recs = [f"{ts}, {c}, {c}/{ts}.jpg" for ts in times for c in cams]
    recs += [f"{ts}, lone, lone/{ts}.jpg" for ts in times[::2]]
    return write_kapture(root, sensors=sensors, rigs=rigs, trajectories=traj, records_camera=recs[::-1])


def test_agrees_with_kapture_from_dir_and_rigs_remove_inplace(tmp_path):
    kapture = pytest.importorskip("kapture")
    csv = pytest.importorskip("kapture.io.csv")
    src = random_kapture(tmp_path / "src", np.random.default_rng(3))
    kd = csv.kapture_from_dir(str(src))
    kapture.rigs_remove_inplace(kd.trajectories, kd.rigs)
    assert convert("kapture", src, tmp_path / "out").code == 0
    ds, row, q, t = by_id(tmp_path / "out")
    posed = 0
    for ts, cam, name in kapture.flatten(kd.records_camera):
        image_id = "kapture/" + name.rsplit(".", 1)[0]
        if (ts, cam) not in kd.trajectories:
            assert image_id not in row
            continue
        posed += 1
        world_from_cam = kd.trajectories[ts, cam].inverse()
        np.testing.assert_allclose(t[row[image_id]], world_from_cam.t_raw, atol=1e-9, rtol=0)
        kq = np.array(world_from_cam.r_raw) * np.sign(world_from_cam.r_raw[0])
        np.testing.assert_allclose(q[row[image_id]], kq, atol=1e-12)
        assert ds.frames.column("params")[row[image_id]].as_py() == kd.sensors[cam].camera_params[2:]
    assert posed == len(row) == 25 * 3 + 5 and ds.manifest["left_out"]["count"] == 30 * 3 + 15 - posed


def replace(rows: list[str], i: int, new: str) -> list[str]:
    return [new if k == i else r for k, r in enumerate(rows)]


BAD = [  # (file, rows, line, needle); lines 1-2 are the header comments
    ("sensors", replace(SENSORS, 0, "cam0, l, camera, PINHOL, 640, 480, 500, 500, 320, 240"), 3, "a COLMAP camera"),
    ("sensors", replace(SENSORS, 0, "cam0, l, camera, PINHOLE, 640, 480, 500, 500, 320"), 3, "4 parameters"),
    ("sensors", replace(SENSORS, 0, "cam0, l, camera, PINHOLE, 640, 480, 0, 500, 320, 240"), 3, "positive focal"),
    ("sensors", replace(SENSORS, 1, SENSORS[1].replace("0.01", "nan")), 4, "finite OPENCV parameters"),
    ("sensors", replace(SENSORS, 0, "cam0, l, camera, PINHOLE, -640, 480, 500, 500, 320, 240"), 3, "whole width"),
    ("sensors", [*SENSORS, SENSORS[0]], 7, "each sensor id once"),
    ("sensors", replace(SENSORS, 3, "gps"), 6, "'sensor_id, name, sensor_type"),
    ("rigs", replace(RIGS, 1, "rig0, camX, 1, 0, 0, 0, 0, 0, 0"), 4, "a sensor id of sensors.txt"),
    ("rigs", replace(RIGS, 1, "rig0, cam1, 0, 0, 0, 0, 0, 0, 0"), 4, "non-zero, finite"),
    ("rigs", replace(RIGS, 1, "cam0, cam1, 1, 0, 0, 0, 0, 0, 0"), 4, "a rig id that is not a sensor id"),
    ("rigs", [*RIGS, "rig1, cam1, 1, 0, 0, 0, 0, 0, 0"], 5, "each sensor in one rig"),
    ("trajectories", replace(TRAJ, 1, "2000, rig0, 2, 0, 0, 0, 0, 0, -2"), 4, "a unit"),
    ("trajectories", replace(TRAJ, 1, "2000, rig0, 1, 0, 0, 0, 0, nan, -2"), 4, "a finite translation"),
    ("trajectories", replace(TRAJ, 1, "2000, rig9, 1, 0, 0, 0, 0, 0, -2"), 4, "a sensor or rig id"),
    ("trajectories", [*TRAJ, "1000, solo, 1, 0, 0, 0, 0, 0, 0"], 6, "one pose per timestamp and device"),
    ("trajectories", replace(TRAJ, 1, "2000, rig0, 1, 0, 0, 0, 0, 0"), 4, "kapture trajectories.txt"),
    ("trajectories", [*TRAJ, "2000, cam1, 1, 0, 0, 0, 0, 0, 0"], 4, "poses of both camera cam1"),
    ("records_camera", replace(RECORDS, 2, "2000, camX, cam1/2000.png"), 5, "a camera id of sensors.txt"),
    ("records_camera", replace(RECORDS, 2, "2000, gps, cam1/2000.png"), 5, "a camera id of sensors.txt"),
    ("records_camera", [*RECORDS, "2000, cam1, cam1/other.png"], 8, "one image per timestamp and camera"),
    ("records_camera", replace(RECORDS, 2, "2000, cam1, ../x.png"), 5, "inside the source root"),
    ("records_camera", replace(RECORDS, 2, "2000, cam1, cam0/./1000.png"), 5, "also at records_camera.txt:3"),
    ("records_camera", replace(RECORDS, 2, "2000, cam1"), 5, "'timestamp, device_id, image_path'"),
]


@pytest.mark.parametrize("name, rows, line, needle", BAD)
def test_bad_input_exit_1_names_file_and_line(tmp_path, name, rows, line, needle):
    src = hand_kapture(tmp_path / "src")
    write_kapture(src, **{name: rows})
    before = snapshot(src)
    res = convert("kapture", src, tmp_path / "out")
    assert_refused(res, f"{name}.txt:{line}", needle)
    assert not (tmp_path / "out").exists() and snapshot(src) == before


def test_a_link_leaving_records_data_is_refused_at_its_line(tmp_path):
    src = hand_kapture(tmp_path / "src")
    write_png(tmp_path / "elsewhere" / "x.png", 4, 4)
    (src / "sensors" / "records_data" / "cam1").mkdir(parents=True)
    (src / "sensors" / "records_data" / "cam1" / "2000.png").symlink_to(tmp_path / "elsewhere" / "x.png")
    res = convert("kapture", src, tmp_path / "out")
    assert_refused(res, "records_camera.txt:5", "a link to")
    assert not (tmp_path / "out").exists()
