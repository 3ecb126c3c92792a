"""Rig-aware exports (colmap through pycolmap, kapture, LaMAR) on a hand-built three-camera rig with a random
split: every expected pose is computed here with scipy matrices, never by lsi_tools' own geometry."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from frames_factory import minimal_manifest
from kit import lsi
from scipy.spatial.transform import Rotation

from lsi_tools.core import io
from lsi_tools.core.io import read_dataset, read_split
from lsi_tools.core.schema import build_frames

N_LOC = 8
# rig_from_cam of each camera as (rotation vector in degrees, translation): cam0 ahead, cam1 to the right
# turned 90 degrees about y, cam2 looking back; cam2 is a fisheye.
RIG = {"cam0": ((0, 0, 0), (0.1, 0.0, 0.0)), "cam1": ((0, 90, 0), (0.0, 0.2, 0.05)),
       "cam2": ((10, 180, 0), (-0.1, 0.0, 0.02))}
CAMERA = {"cam0": ("PINHOLE", 640, 480, [500.0, 501.0, 320.0, 240.0]),
          "cam1": ("OPENCV", 640, 480, [400.0, 400.0, 319.5, 239.5, -0.1, 0.01, 0.001, -0.002]),
          "cam2": ("OPENCV_FISHEYE", 800, 600, [300.0, 300.0, 400.0, 300.0, 0.1, -0.02, 0.003, -0.0004])}
T0_US = 1_000_000


def m4(rotvec_deg, t) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec(np.radians(rotvec_deg)).as_matrix()
    m[:3, 3] = t
    return m


def world_from_rig(i: int) -> np.ndarray:
    """The trolley drives along a curve, turning and rolling a little."""
    return m4((2.0 * i, -3.0, 15.0 * i), (0.9 * i, 0.3 * i * i / N_LOC, 1.5 + 0.01 * i))


def world_from_cam(i: int, cam: str) -> np.ndarray:
    return world_from_rig(i) @ m4(*RIG[cam])


def wxyz(r: np.ndarray) -> np.ndarray:
    x, y, z, w = Rotation.from_matrix(r).as_quat()
    return np.array([w, x, y, z]) * (1 if w >= 0 else -1)


def rig_frames(move: tuple[int, str, float] | None = None):
    """N_LOC locations x 3 cameras; the last location has no timestamps. ``move`` = (location, camera, dx)
    shifts one camera, so the rig no longer reproduces that location."""
    rows = []
    for i in range(N_LOC):
        for cam in RIG:
            m = world_from_cam(i, cam)
            if move and move[:2] == (i, cam):
                m[0, 3] += move[2]
            model, w, h, params = CAMERA[cam]
            rows.append({"image_id": f"s1/{i:03d}-{cam}", "location_id": f"s1/{i:03d}", "camera_id": cam,
                         "q": wxyz(m[:3, :3]), "t": m[:3, 3], "model": model, "w": w, "h": h, "params": params,
                         "ts": None if i == N_LOC - 1 else T0_US + 250_000 * i + 40 * int(cam[-1])})
    n = len(rows)
    return build_frames({
        "image_id": [r["image_id"] for r in rows], "dataset": ["test"] * n, "scene": ["scene"] * n,
        "sequence": ["s1"] * n, "location_id": [r["location_id"] for r in rows],
        "camera_id": [r["camera_id"] for r in rows], "timestamp_us": [r["ts"] for r in rows],
        "world_from_cam_q": np.array([r["q"] for r in rows]), "world_from_cam_t": np.array([r["t"] for r in rows]),
        "camera_model": [r["model"] for r in rows], "width": [r["w"] for r in rows],
        "height": [r["h"] for r in rows], "params": [r["params"] for r in rows], "is_ceiling": [False] * n})


def rig_dataset(root: Path, move: tuple[int, str, float] | None = None) -> Path:
    io.write_dataset(root, rig_frames(move), minimal_manifest())
    res = lsi("split", root, "--name", "rnd", "--mode", "random", "--test-fraction", "0.3", "--seed", "3", "-q")
    assert res.code == 0, res.err
    return root


def split_of(root: Path) -> dict[str, str]:
    table, _ = read_split(root, "rnd")
    return dict(zip(table.column("image_id").to_pylist(), table.column("split").to_pylist(), strict=True))


def loc_cam(image_name: str) -> tuple[int, str]:
    """'s1/003-cam1' (the image name without images: the id) -> (3, 'cam1')."""
    stem = image_name.split("/")[-1]
    return int(stem[:3]), stem[4:]


@pytest.fixture()
def ds_root(tmp_path):
    return rig_dataset(tmp_path / "ds")


def test_colmap_keeps_the_rig_and_one_frame_per_location(ds_root, tmp_path):
    pycolmap = pytest.importorskip("pycolmap")
    assert lsi("export", ds_root, "--format", "colmap", tmp_path / "cm", "--split", "rnd").code == 0
    labels = split_of(ds_root)
    for group in ("train", "test"):
        locs = {i.split("/")[1][:3] for i, g in labels.items() if g == group}
        for model_dir in (tmp_path / "cm" / group, tmp_path / "cm" / group / "bin"):
            rec = pycolmap.Reconstruction()
            rec.read(str(model_dir))
            assert rec.num_rigs() == 1 and rec.num_cameras() == 3
            rig = next(iter(rec.rigs.values()))
            assert rig.num_sensors() == 3
            assert rec.num_frames() == len(locs) < rec.num_images() == 3 * len(locs)
            for frame in rec.frames.values():
                assert len(frame.data_ids) == 3
            for img in rec.images.values():
                i, cam = loc_cam(img.name)
                cam_from_world = np.linalg.inv(world_from_cam(i, cam))
                np.testing.assert_allclose(img.cam_from_world().matrix(), cam_from_world[:3], rtol=0, atol=1e-9)
                cm = rec.cameras[img.camera_id]
                assert (cm.model.name, cm.width, cm.height, list(cm.params)) == (
                    CAMERA[cam][0], CAMERA[cam][1], CAMERA[cam][2], CAMERA[cam][3])
            # the reference sensor is cam0 (seen at every location, first by name); cam1_from_cam0 by hand
            cam1 = next(c for c in rec.cameras.values() if c.model.name == "OPENCV")
            want = np.linalg.inv(m4(*RIG["cam1"])) @ m4(*RIG["cam0"])
            np.testing.assert_allclose(rig.sensor_from_rig(cam1.sensor_id).matrix(), want[:3], atol=1e-12)


def test_colmap_database_agrees_with_the_model(ds_root, tmp_path):
    pycolmap = pytest.importorskip("pycolmap")
    assert lsi("export", ds_root, "--format", "colmap", tmp_path / "cm").code == 0  # no split: one group
    rec = pycolmap.Reconstruction()
    rec.read_text(str(tmp_path / "cm" / "all"))
    db = pycolmap.Database.open(str(tmp_path / "cm" / "all" / "database.db"))
    assert (db.num_cameras(), db.num_rigs(), db.num_frames(), db.num_images()) == (3, 1, N_LOC, 3 * N_LOC)
    rec.transcribe_image_ids_to_database(db)  # fails when the frames' data ids differ
    db.close()


def test_a_location_the_rig_misses_becomes_single_image_frames(tmp_path):
    pycolmap = pytest.importorskip("pycolmap")
    json = __import__("json")
    root = rig_dataset(tmp_path / "ds", move=(2, "cam1", 0.01))  # cam1 of location 2 one centimetre off
    # The rig recovered from the poses puts cam1 1/8 cm off at every location: by default every location
    # is missed, and every image keeps its own pose in its own frame.
    rec = pycolmap.Reconstruction()
    for tol, frames, split in (("1e-6", 3 * N_LOC, N_LOC), ("0.005", N_LOC + 2, 1), ("0.02", N_LOC, 0)):
        out = tmp_path / f"cm{tol}"
        assert lsi("export", root, "--format", "colmap", out, "--rig-tolerance-m", tol).code == 0
        rec.read_text(str(out / "all"))
        assert rec.num_frames() == frames
        info = json.loads((out / "all" / "rigs.json").read_text())
        assert info["locations_split_into_single_image_frames"] == split
        if tol != "0.02":
            img = next(i for i in rec.images.values() if i.name == "s1/002-cam1")
            want = world_from_cam(2, "cam1")
            want[0, 3] += 0.01
            np.testing.assert_allclose(img.cam_from_world().matrix(), np.linalg.inv(want)[:3], rtol=0, atol=1e-9)
    # with 5 mm: the location's mean rig pose misses the moved camera by 2/3 of its 8.75 mm
    assert info["max_miss_m"] == 0.0 and split == 0
    info = json.loads((tmp_path / "cm0.005" / "all" / "rigs.json").read_text())
    assert info["max_miss_m"] == pytest.approx(0.00875 * 2 / 3, rel=1e-6)


def test_colmap_refuses_a_camera_model_colmap_does_not_have(tmp_path):
    pytest.importorskip("pycolmap")

    f = rig_frames()
    models = f.column("camera_model").to_pylist()
    f = f.set_column(f.schema.get_field_index("camera_model"), "camera_model",
                     __import__("pyarrow").array(["PINHOLE", "OPENCV", "KANNALA"] * N_LOC))
    assert models[:3] == ["PINHOLE", "OPENCV", "OPENCV_FISHEYE"]
    io.write_dataset(tmp_path / "ds", rig_frames(), minimal_manifest())  # io itself refuses KANNALA: edit by hand
    __import__("pyarrow.parquet").parquet.write_table(f, tmp_path / "ds" / "frames.parquet")
    res = lsi("export", tmp_path / "ds", "--format", "colmap", tmp_path / "cm")
    assert res.code == 1 and "model 'KANNALA'" in res.err and "Traceback" not in res.err, res.err
    assert not (tmp_path / "cm").exists()


def kapture_poses(root: Path):
    kapture = pytest.importorskip("kapture")
    csv = pytest.importorskip("kapture.io.csv")
    kd = csv.kapture_from_dir(str(root))
    return kapture, kd


def test_kapture_rig_trajectories_with_real_times(ds_root, tmp_path):
    assert lsi("export", ds_root, "--format", "kapture", tmp_path / "kp").code == 0
    kapture, kd = kapture_poses(tmp_path / "kp" / "all")
    assert sorted(kd.rigs["s1"]) == ["cam0", "cam1", "cam2"]
    stamps = sorted(kd.trajectories.keys())
    # the earliest image of each location; the timeless last location follows the latest real time
    latest = T0_US + 250_000 * (N_LOC - 2)
    assert stamps == [T0_US + 250_000 * i for i in range(N_LOC - 1)] + [latest + 1]
    assert all(list(kd.trajectories[ts]) == ["s1"] for ts in stamps)
    assert kd.sensors["cam2"].camera_params == [800, 600, *CAMERA["cam2"][3]]
    records = list(kapture.flatten(kd.records_camera, is_sorted=True))
    assert len(records) == 3 * N_LOC
    kapture.rigs_remove_inplace(kd.trajectories, kd.rigs)  # rig poses -> per-camera poses, by kapture
    for ts, sensor, name in records:
        i, cam = loc_cam(name)
        assert sensor == cam
        pose = kd.trajectories[ts, sensor]  # device_from_world = cam_from_world
        w, x, y, z = pose.r_raw
        want = np.linalg.inv(world_from_cam(i, cam))
        np.testing.assert_allclose(Rotation.from_quat([x, y, z, w]).as_matrix(), want[:3, :3], atol=1e-9)
        np.testing.assert_allclose(pose.t_raw, want[:3, 3], atol=1e-9)


def test_kapture_export_to_colmap_runs_on_it(ds_root, tmp_path):
    pytest.importorskip("kapture")
    ec = pytest.importorskip("kapture.converter.colmap.export_colmap")
    assert lsi("export", ds_root, "--format", "kapture", tmp_path / "kp").code == 0
    ec.export_colmap(str(tmp_path / "kp" / "all"), str(tmp_path / "colmap.db"), str(tmp_path / "rec"),
                     colmap_rig_filepath=str(tmp_path / "rig.json"))
    names = [ln.split()[-1] for ln in (tmp_path / "rec" / "images.txt").read_text().splitlines()[::2]
             if ln.strip() and not ln.startswith("#")]
    assert len(names) == 3 * N_LOC
    assert len(__import__("json").loads((tmp_path / "rig.json").read_text())[0]["cameras"]) == 3


def test_kapture_and_lamar_keep_exact_poses_where_the_rig_misses(tmp_path):
    root = rig_dataset(tmp_path / "ds", move=(2, "cam1", 0.01))  # every location missed at 1 um (see above)
    assert lsi("export", root, "--format", "kapture", tmp_path / "kp").code == 0
    kapture, kd = kapture_poses(tmp_path / "kp" / "all")
    assert all(set(kd.trajectories[ts]) <= set(RIG) for ts in kd.trajectories.keys())  # camera poses, no rig
    for ts, sensor, name in kapture.flatten(kd.records_camera, is_sorted=True):
        i, cam = loc_cam(name)
        want = world_from_cam(i, cam)
        if (i, cam) == (2, "cam1"):
            want[0, 3] += 0.01
        pose = kd.trajectories[ts, sensor]
        np.testing.assert_allclose(pose.t_raw, np.linalg.inv(want)[:3, 3], atol=1e-9)
    assert lsi("export", root, "--format", "lamar", tmp_path / "lm").code == 0
    s = tmp_path / "lm" / "sessions" / "all"
    world_from_device = {(int(ts), dev): matrix(v) for ts, dev, *v in lamar_lines(s / "trajectories.txt")}
    got = world_from_device[T0_US + 250_000 * 2 + 40, "cam1"]  # cam1's own clock: 40 us after cam0
    want = world_from_cam(2, "cam1")
    want[0, 3] += 0.01
    np.testing.assert_allclose(got, want, atol=1e-9)


def lamar_lines(path: Path) -> list[list[str]]:
    return [ln.split(", ") for ln in path.read_text().splitlines() if not ln.startswith("#")]


def matrix(fields: list[str]) -> np.ndarray:
    w, x, y, z, *t = (float(v) for v in fields)
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = Rotation.from_quat([x, y, z, w]).as_matrix(), t
    return m


def test_lamar_session_is_world_from_device_and_rig_from_sensor(ds_root, tmp_path):
    assert lsi("export", ds_root, "--format", "lamar", tmp_path / "lm", "--split", "rnd").code == 0
    labels = split_of(ds_root)
    for group in ("train", "test"):
        s = tmp_path / "lm" / "sessions" / group
        rig_from_sensor = {sid: matrix(v) for rid, sid, *v in lamar_lines(s / "rigs.txt")}
        world_from_device = {(int(ts), dev): matrix(v) for ts, dev, *v in lamar_lines(s / "trajectories.txt")}
        images = lamar_lines(s / "images.txt")
        assert len(images) == sum(g == group for g in labels.values())
        for ts, sid, name in images:
            i, cam = loc_cam(name)
            got = world_from_device[int(ts), "s1"] @ rig_from_sensor[sid]
            np.testing.assert_allclose(got, world_from_cam(i, cam), atol=1e-9)
        # the rig frame is cam0's: its rig_from_sensor is the identity
        np.testing.assert_allclose(rig_from_sensor["cam0"], np.eye(4), atol=1e-15)
        assert [ln[:3] for ln in lamar_lines(s / "sensors.txt")][2] == ["cam2", "cam2", "camera"]


def test_trivial_rigs_for_a_single_camera_dataset(tmp_path):
    pycolmap = pytest.importorskip("pycolmap")
    from sevenscenes_fakes import tiny_scene

    tiny_scene(tmp_path / "src", frames=3)
    assert lsi("convert", "7scenes", tmp_path / "src", tmp_path / "ds", "-q").code == 0
    assert lsi("export", tmp_path / "ds", "--format", "colmap", tmp_path / "cm").code == 0
    rec = pycolmap.Reconstruction()
    rec.read_text(str(tmp_path / "cm" / "train"))
    assert (rec.num_cameras(), rec.num_rigs(), rec.num_frames(), rec.num_images()) == (1, 1, 3, 3)
    assert lsi("export", tmp_path / "ds", "--format", "kapture", tmp_path / "kp").code == 0
    assert not (tmp_path / "kp" / "train" / "sensors" / "rigs.txt").exists()
    kapture, kd = kapture_poses(tmp_path / "kp" / "train")
    assert sorted(kd.trajectories.keys()) == [0, 1, 2]  # no times in 7-Scenes: the synthetic clock
    assert read_dataset(tmp_path / "ds").frames.num_rows == 6
