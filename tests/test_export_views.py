"""nerfstudio, hloc and glb exports on the hand-built rig of test_export_rigs, and the issue's acceptance on a
synthetic rig capture with a random split."""

from __future__ import annotations

import json

import numpy as np
import pytest
from kit import assert_refused, lsi
from test_export_rigs import CAMERA, N_LOC, loc_cam, rig_dataset, split_of, world_from_cam

OPENGL = np.diag([1.0, -1.0, -1.0, 1.0])


@pytest.fixture()
def ds_root(tmp_path):
    return rig_dataset(tmp_path / "ds")


def test_nerfstudio_transforms_by_hand(ds_root, tmp_path):
    assert lsi("export", ds_root, "--format", "nerfstudio", tmp_path / "ns", "--split", "rnd").code == 0
    # nerfstudio reads camera_model once per file: the fisheye (cam2) gets its own file
    assert sorted(p.name for p in (tmp_path / "ns").glob("*.json")) == [
        "transforms_opencv.json", "transforms_opencv_fisheye.json"]
    docs = {m: json.loads((tmp_path / "ns" / f"transforms_{m.lower()}.json").read_text())
            for m in ("OPENCV", "OPENCV_FISHEYE")}
    assert [len(d["frames"]) for d in docs.values()] == [2 * N_LOC, N_LOC]
    assert all(d["camera_model"] == m and "applied_transform" not in d for m, d in docs.items())
    labels = split_of(ds_root)
    for fr in (fr for d in docs.values() for fr in d["frames"]):
        i, cam = loc_cam(fr["image_id"])
        assert fr["file_path"] == f"images/{fr['image_id']}"  # relative to DEST
        np.testing.assert_allclose(np.array(fr["transform_matrix"]), world_from_cam(i, cam) @ OPENGL, atol=1e-6)
        model, w, h, p = CAMERA[cam]
        assert (fr["w"], fr["h"], fr["fl_x"], fr["fl_y"], fr["cx"], fr["cy"]) == (w, h, *p[:4])
        if cam == "cam2":
            assert fr["camera_model"] == "OPENCV_FISHEYE"
            assert [fr[k] for k in ("k1", "k2", "k3", "k4")] == p[4:]
        else:
            assert fr["camera_model"] == "OPENCV"
            assert [fr[k] for k in ("k1", "k2", "p1", "p2")] == (p[4:] or [0.0] * 4)
        assert fr["split"] == labels[fr["image_id"]]
    for label in ("train", "test"):
        for m, d in docs.items():
            assert d[f"{label}_filenames"] == [f"images/{i}" for i, g in labels.items()
                                               if g == label and (loc_cam(i)[1] == "cam2") == (m == "OPENCV_FISHEYE")]


def test_nerfstudio_and_hloc_refuse_what_they_cannot_describe(tmp_path):
    from navvis_fakes import tiny_release

    assert lsi("convert", "navvis-indoor", tiny_release(tmp_path / "src", n_loc=2), tmp_path / "nv", "-q").code == 0
    assert_refused(lsi("export", tmp_path / "nv", "--format", "nerfstudio", tmp_path / "ns"),
                   "has no camera model, parameters and image size")
    assert not (tmp_path / "ns").exists()
    root = rig_dataset(tmp_path / "ds")
    assert_refused(lsi("export", root, "--format", "hloc", tmp_path / "hl"), "needs database (train) and query")


def test_hloc_lists_and_database_pairs(ds_root, tmp_path):
    pycolmap = pytest.importorskip("pycolmap")
    assert lsi("export", ds_root, "--format", "hloc", tmp_path / "hl", "--split", "rnd").code == 0
    labels = split_of(ds_root)
    train = [i for i, g in labels.items() if g == "train"]
    test = [i for i, g in labels.items() if g == "test"]
    assert (tmp_path / "hl" / "db_list.txt").read_text().split() == train
    queries = [ln.split() for ln in (tmp_path / "hl" / "queries_with_intrinsics.txt").read_text().splitlines()]
    assert [q[0] for q in queries] == test
    for q in queries:
        model, w, h, p = CAMERA[loc_cam(q[0])[1]]
        assert q[1:] == [model, str(w), str(h), *map(repr, p)]
    pairs = [ln.split() for ln in (tmp_path / "hl" / "pairs-db-poses.txt").read_text().splitlines()]
    assert pairs and len({tuple(sorted(p)) for p in pairs}) == len(pairs)
    for a, b in pairs:
        assert a in train and b in train and a != b  # no test image in any pair
        ma, mb = world_from_cam(*loc_cam(a)), world_from_cam(*loc_cam(b))
        assert np.linalg.norm(ma[:3, 3] - mb[:3, 3]) <= 5.0
        assert ma[:3, 2] @ mb[:3, 2] >= np.cos(np.radians(60.0)) - 1e-12  # optical axes within 60 degrees
    # cam0 and cam2 of one location look opposite ways: never a pair
    assert not [p for p in pairs if loc_cam(p[0])[0] == loc_cam(p[1])[0] and
                {loc_cam(p[0])[1], loc_cam(p[1])[1]} == {"cam0", "cam2"}]
    rec = pycolmap.Reconstruction()
    rec.read_text(str(tmp_path / "hl" / "reference"))
    assert sorted(i.name for i in rec.images.values()) == sorted(train) and rec.num_rigs() == 1


def test_glb_frustums_coloured_by_split_and_trajectory(ds_root, tmp_path):
    trimesh = pytest.importorskip("trimesh")
    assert lsi("export", ds_root, "--format", "glb", tmp_path / "g", "--split", "rnd").code == 0
    scene = trimesh.load(tmp_path / "g" / "cameras.glb")
    labels = split_of(ds_root)
    names = set(scene.geometry)
    assert {"frustums_train", "frustums_test", "trajectory_s1"} <= names
    train = scene.geometry["frustums_train"]
    assert len(train.vertices) == 5 * sum(g == "train" for g in labels.values())
    assert tuple(train.visual.face_colors[0][:3]) == (31, 119, 180)
    assert tuple(scene.geometry["frustums_test"].visual.face_colors[0][:3]) == (214, 39, 40)
    lo, hi = scene.bounds
    for i in range(N_LOC):
        for cam in CAMERA:
            c = world_from_cam(i, cam)[:3, 3]
            assert np.all(c >= lo - 1e-6) and np.all(c <= hi + 1e-6)
    # the polyline (stored as segments) visits each location's mean camera centre, in capture order
    line = scene.geometry["trajectory_s1"]
    seg = line.vertices[np.concatenate([e.points for e in line.entities])]
    mean = [np.mean([world_from_cam(i, c)[:3, 3] for c in CAMERA], axis=0) for i in range(N_LOC)]
    visited = [seg[0]] + [p for k, p in enumerate(seg[1:]) if not np.allclose(p, seg[k], atol=1e-6)]
    np.testing.assert_allclose(np.array(visited), np.array(mean), atol=1e-5)  # glTF stores float32


def test_acceptance_on_a_synthetic_rig_capture(tmp_path):
    pycolmap = pytest.importorskip("pycolmap")
    trimesh = pytest.importorskip("trimesh")
    pytest.importorskip("open3d")
    pytest.importorskip("PIL")
    from lsi_tools.core.geometry import quat_to_matrix
    from lsi_tools.core.io import read_dataset
    from lsi_tools.core.schema import pose_arrays
    from lsi_tools.synth import synthesize

    r = synthesize(tmp_path / "cap", locations=6, image_size=(40, 30), seed=5).root
    assert lsi("convert", "rig", "--rig", r / "rig.yaml", "--trajectory", r / "trajectory.txt", "--images",
               r / "images.txt", tmp_path / "ds", "-q").code == 0
    assert lsi("split", tmp_path / "ds", "--name", "rnd", "--mode", "random", "--test-fraction", "0.34",
               "--seed", "1", "-q").code == 0
    for fmt in ("colmap", "nerfstudio", "glb"):
        assert lsi("export", tmp_path / "ds", "--format", fmt, tmp_path / fmt, "--split", "rnd").code == 0
    rec = pycolmap.Reconstruction()
    rec.read_text(str(tmp_path / "colmap" / "train"))
    assert max(rig.num_sensors() for rig in rec.rigs.values()) >= 2
    assert rec.num_frames() < rec.num_images()
    ds = read_dataset(tmp_path / "ds")
    q, t = pose_arrays(ds.frames)
    row = {i: k for k, i in enumerate(ds.frames.column("image_id").to_pylist())}
    by_path = {p: k for k, p in enumerate(ds.frames.column("image_path").to_pylist())}
    for img in rec.images.values():  # cam_from_world = inverse of the dataset's world_from_cam
        k = by_path[img.name]
        r = quat_to_matrix(q[k : k + 1])[0]
        np.testing.assert_allclose(img.cam_from_world().rotation.matrix(), r.T, atol=1e-9)
        np.testing.assert_allclose(img.cam_from_world().translation, -r.T @ t[k], atol=1e-9)
    doc = json.loads((tmp_path / "nerfstudio" / "transforms.json").read_text())
    assert doc["camera_model"] == "OPENCV"
    for fr in doc["frames"]:
        k = row[fr["image_id"]]
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = quat_to_matrix(q[k : k + 1])[0], t[k]
        np.testing.assert_allclose(np.array(fr["transform_matrix"]), m @ OPENGL, atol=1e-6)
        assert fr["fl_x"] == 18.0 and (fr["w"], fr["h"]) == (40, 30)
        assert (tmp_path / "nerfstudio" / fr["file_path"]).is_file()  # linked image
    glb = trimesh.load(tmp_path / "glb" / "cameras.glb")
    assert {"frustums_train", "frustums_test", "frustums_left_out"} <= set(glb.geometry)  # ceiling: left out
    lo, hi = glb.bounds
    assert np.all(t >= lo - 1e-5) and np.all(t <= hi + 1e-5)
