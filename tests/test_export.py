"""`lsi export`: posenet and tum files, the Cambridge round trip, splits, and refusing to overwrite."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from cambridge_fakes import tiny_scene as cambridge_scene
from cambridge_fakes import unit
from scipy.spatial.transform import Rotation
from sevenscenes_fakes import tiny_scene as sevenscenes_scene

from lsi_tools.cli import main
from lsi_tools.core import io
from lsi_tools.core.io import read_dataset
from lsi_tools.export import export_dataset


def posenet_rows(path: Path) -> tuple[list[str], list[str], np.ndarray]:
    lines = path.read_text().splitlines()
    body = [ln.split() for ln in lines[3:] if ln.strip()]
    return lines[:3], [b[0] for b in body], np.array([[float(v) for v in b[1:]] for b in body])


# Quaternions written with full precision; one has w < 0 to show the sign is the only change.
TRAIN = [("seq3/frame00010.png", (12.5, -0.001, 7.0), unit((0.3, -0.2, 0.9, 0.1))),
         ("seq3/frame00011.png", (1e-3, 2.0, 3.0), unit((0.7, 0.1, 0.1, -0.7)))]
TEST = [("seq4/frame00001.png", (-4.0, 5.0, 6.25), unit((-0.4, 0.5, 0.6, 0.2)))]


def test_cambridge_round_trip_reproduces_the_numbers(tmp_path):
    cambridge_scene(tmp_path / "src", "OldHospital", train=TRAIN, test=TEST)
    assert main(["convert", "cambridge", str(tmp_path / "src"), str(tmp_path / "ds"), "-q"]) == 0
    assert main(["export", str(tmp_path / "ds"), "--format", "posenet", str(tmp_path / "pn")]) == 0
    for split in ("train", "test"):
        orig = tmp_path / "src" / "OldHospital" / f"dataset_{split}.txt"
        back = tmp_path / "pn" / "OldHospital" / f"dataset_{split}.txt"
        h0, n0, v0 = posenet_rows(orig)
        h1, n1, v1 = posenet_rows(back)
        assert h1 == h0 and n1 == n0
        np.testing.assert_allclose(v1[:, :3], v0[:, :3], rtol=0, atol=1e-9)
        # q and -q are the same rotation; the export is canonical (w >= 0), so compare up to that sign
        sign = np.where(v0[:, 3:4] < 0, -1.0, 1.0)
        np.testing.assert_allclose(v1[:, 3:], sign * v0[:, 3:], rtol=0, atol=1e-9)
    assert posenet_rows(tmp_path / "pn" / "OldHospital" / "dataset_test.txt")[2][0, 3] == 0.4 / np.linalg.norm(
        [0.4, 0.5, 0.6, 0.2])


def test_tum_export_of_7scenes_by_hand(tmp_path):
    written = sevenscenes_scene(tmp_path / "src", frames=2)
    assert main(["convert", "7scenes", str(tmp_path / "src"), str(tmp_path / "ds"), "-q"]) == 0
    files = export_dataset(read_dataset(tmp_path / "ds"), "tum", tmp_path / "tum")
    assert sorted(p.name for p in files) == ["seq-01.ids.txt", "seq-01.txt", "seq-02.ids.txt", "seq-02.txt"]
    assert (tmp_path / "tum" / "chess" / "seq-01.ids.txt").read_text().split() == [
        "chess/seq-01/frame-000000", "chess/seq-01/frame-000001"]
    lines = [ln for ln in (tmp_path / "tum" / "chess" / "seq-01.txt").read_text().splitlines()
             if not ln.startswith("#")]
    vals = np.array([[float(v) for v in ln.split()] for ln in lines])
    for k in range(2):
        m = written[f"chess/seq-01/frame-{k:06d}"]
        half = np.radians(10.0 * k + 1) / 2  # rotation about z by 10k + 1 degrees
        assert vals[k, 0] == k  # no timestamps in 7-Scenes: the frame index
        assert vals[k, 1:4].tolist() == m[:3, 3].tolist()
        np.testing.assert_allclose(vals[k, 4:], [0.0, 0.0, np.sin(half), np.cos(half)], atol=1e-12)  # w last


def test_named_split_groups_and_refuses_overwrite(tmp_path, capsys):
    cambridge_scene(tmp_path / "src", "KingsCollege")
    assert main(["convert", "cambridge", str(tmp_path / "src"), str(tmp_path / "ds"), "-q"]) == 0
    ds = read_dataset(tmp_path / "ds")
    ids = ds.frames.column("image_id").to_pylist()
    io.write_split(ds.root, "mine", ids, ["test", "train", "val"], {"mode": "hand"}, frames=ds.frames)
    files = export_dataset(ds, "posenet", tmp_path / "pn", split="mine")
    assert sorted(p.name for p in files) == ["dataset_test.txt", "dataset_train.txt", "dataset_val.txt"]
    _, names, _ = posenet_rows(tmp_path / "pn" / "KingsCollege" / "dataset_val.txt")
    assert names == ["seq2/frame00001.png"]
    before = (tmp_path / "pn" / "KingsCollege" / "dataset_val.txt").read_text()
    assert main(["export", str(ds.root), "--format", "posenet", str(tmp_path / "pn")]) == 1
    assert "already exists" in capsys.readouterr().err
    assert (tmp_path / "pn" / "KingsCollege" / "dataset_val.txt").read_text() == before
    assert main(["export", str(ds.root), "--format", "posenet", str(tmp_path / "pn"), "--overwrite"]) == 0
    assert not (tmp_path / "pn" / "KingsCollege" / "dataset_val.txt").exists()
    assert sorted(p.name for p in (tmp_path / "pn").parent.iterdir() if p.name.startswith(".")) == []


def test_multi_camera_rig_exports_one_trajectory_per_camera_and_real_image_names(tmp_path):
    from navvis_fakes import tiny_release

    scan = "2020-01-01_10.00.00"
    src = tiny_release(tmp_path / "src", scan=scan, n_loc=3)  # 3 locations x cam0, cam1 along x
    assert main(["convert", "navvis-indoor", str(src), str(tmp_path / "ds"), "-q"]) == 0
    ds = read_dataset(tmp_path / "ds")
    files = export_dataset(ds, "tum", tmp_path / "tum")
    assert sorted(p.name for p in files) == [f"{scan}.cam0.ids.txt", f"{scan}.cam0.txt",
                                             f"{scan}.cam1.ids.txt", f"{scan}.cam1.txt"]
    lines = [ln.split() for ln in (tmp_path / "tum" / "navvis-indoor" / f"{scan}.cam1.txt").read_text()
             .splitlines() if not ln.startswith("#")]
    # the fake puts cam1 of location i at x = i, z = 1.8 + 0.1, rotated 180 deg about x: (qx qy qz qw) = (1 0 0 0)
    assert [[float(v) for v in ln] for ln in lines] == [[i, i * 1.0, 0.0, 1.8 + 0.1, 1.0, 0.0, 0.0, 0.0]
                                                          for i in range(3)]
    assert (tmp_path / "tum" / "navvis-indoor" / f"{scan}.cam1.ids.txt").read_text().split() == [
        f"{scan}/{i:05d}-cam1" for i in range(3)]
    export_dataset(ds, "posenet", tmp_path / "pn")
    _, names, _ = posenet_rows(tmp_path / "pn" / "navvis-indoor" / "dataset_unassigned.txt")
    assert names[:2] == [f"{scan}/00000-cam0.jpg", f"{scan}/00000-cam1.jpg"]  # as the release names them


def _cam_from_world_by_hand(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cam_from_world of a pose.txt world_from_cam: R^T and -R^T c, with R its nearest rotation (SVD)."""
    u, _, vt = np.linalg.svd(m[:3, :3])
    r = u @ vt
    return r.T, -r.T @ m[:3, 3]


def test_colmap_export_reads_back_in_pycolmap_with_hand_poses(tmp_path):
    pycolmap = __import__("pytest").importorskip("pycolmap")
    written = sevenscenes_scene(tmp_path / "src", frames=2)
    assert main(["convert", "7scenes", str(tmp_path / "src"), str(tmp_path / "ds"), "-q"]) == 0
    assert main(["export", str(tmp_path / "ds"), "--format", "colmap", str(tmp_path / "cm")]) == 0
    assert sorted(p.name for p in (tmp_path / "cm").iterdir()) == [".lsi-output", "test", "train"]  # own split
    rec = pycolmap.Reconstruction()
    rec.read_text(str(tmp_path / "cm" / "train"))
    assert rec.num_images() == 2 and rec.num_cameras() == 1
    cam = next(iter(rec.cameras.values()))
    assert (cam.model.name, cam.width, cam.height, list(cam.params)) == ("PINHOLE", 640, 480, [525, 525, 320, 240])
    for img in rec.images.values():
        m = written["chess/seq-01/" + img.name.split("/")[-1].replace(".color.png", "")]
        r, t = _cam_from_world_by_hand(m)
        np.testing.assert_allclose(img.cam_from_world().rotation.matrix(), r, atol=1e-12)
        np.testing.assert_allclose(img.cam_from_world().translation, t, atol=1e-12)
        assert (tmp_path / "cm" / "train" / "images" / img.name).is_file()  # linked next to the model


def test_kapture_export_reads_back_in_kapture_with_hand_poses(tmp_path):
    pytest = __import__("pytest")
    csv = pytest.importorskip("kapture.io.csv")
    written = sevenscenes_scene(tmp_path / "src", frames=2)
    assert main(["convert", "7scenes", str(tmp_path / "src"), str(tmp_path / "ds"), "-q"]) == 0
    assert main(["export", str(tmp_path / "ds"), "--format", "kapture", str(tmp_path / "kp")]) == 0
    kd = csv.kapture_from_dir(str(tmp_path / "kp" / "test"))
    assert list(kd.sensors) == ["kinect"] and kd.sensors["kinect"].camera_params == [640, 480, 525, 525, 320, 240]
    for ts, sensor, name in kapture_records(kd):
        m = written["chess/seq-02/" + name.split("/")[-1].replace(".color.png", "")]
        r, t = _cam_from_world_by_hand(m)
        pose = kd.trajectories[ts, sensor]  # kapture's device_from_world
        w, x, y, z = pose.r_raw
        np.testing.assert_allclose(Rotation.from_quat([x, y, z, w]).as_matrix(), r, atol=1e-12)
        np.testing.assert_allclose(pose.t_raw, t, atol=1e-12)
        assert (tmp_path / "kp" / "test" / "sensors" / "records_data" / name).is_file()


def kapture_records(kd):
    return [(ts, s, name) for ts, s, name in __import__("kapture").flatten(kd.records_camera, is_sorted=True)]


def test_colmap_and_kapture_refuse_poses_without_intrinsics(tmp_path, capsys):
    from navvis_fakes import tiny_release

    src = tiny_release(tmp_path / "src", n_loc=2)
    assert main(["convert", "navvis-indoor", str(src), str(tmp_path / "ds"), "-q"]) == 0
    for fmt, what in (("colmap", "camera model, parameters and image size"), ("kapture", "image size")):
        assert main(["export", str(tmp_path / "ds"), "--format", fmt, str(tmp_path / fmt)]) == 1
        assert f"has no {what}" in capsys.readouterr().err
        assert not (tmp_path / fmt).exists()


def test_per_image_focals_give_one_colmap_camera_and_kapture_sensor_each(tmp_path):
    pycolmap = __import__("pytest").importorskip("pycolmap")
    csv = __import__("pytest").importorskip("kapture.io.csv")
    cambridge_scene(tmp_path / "src", "ShopFacade")  # NVM focal 1600 + k for the k-th image, radial -0.01(k+1)
    assert main(["convert", "cambridge", str(tmp_path / "src"), str(tmp_path / "ds"), "-q"]) == 0
    assert main(["export", str(tmp_path / "ds"), "--format", "colmap", str(tmp_path / "cm")]) == 0
    rec = pycolmap.Reconstruction()
    rec.read_text(str(tmp_path / "cm" / "train"))
    focal = {img.name: rec.cameras[img.camera_id].params[0] for img in rec.images.values()}
    assert focal == {"seq1/frame00001.png": 1600.0, "seq1/frame00002.png": 1601.0}
    assert main(["export", str(tmp_path / "ds"), "--format", "kapture", str(tmp_path / "kp")]) == 0
    kd = csv.kapture_from_dir(str(tmp_path / "kp" / "train"))
    assert sorted(s.camera_params[2] for s in kd.sensors.values()) == [1600.0, 1601.0]
