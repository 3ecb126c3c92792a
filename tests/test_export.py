"""`lsi export`: posenet and tum files, the Cambridge round trip, splits, and refusing to overwrite."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from cambridge_fakes import tiny_scene as cambridge_scene
from cambridge_fakes import unit
from sevenscenes_fakes import tiny_scene as sevenscenes_scene

from lsi_tools import io
from lsi_tools.cli import main
from lsi_tools.export import export_dataset
from lsi_tools.io import read_dataset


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
