"""Cambridge Landmarks converter on fake scenes in the real formats; expected values computed by hand here."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from cambridge_fakes import HEADER, TEST, TRAIN, tiny_scene, unit, write_list
from scipy.spatial.transform import Rotation

from lsi_tools.cli import main
from lsi_tools.core.io import read_dataset
from lsi_tools.core.schema import pose_arrays


def convert(src: Path, out: Path, *extra: str) -> int:
    return main(["convert", "cambridge", str(src), str(out), "-q", *extra])


def test_centre_is_xyz_and_rotation_is_inverse_of_wpqr(tmp_path):
    tiny_scene(tmp_path / "src")
    assert convert(tmp_path / "src", tmp_path / "out") == 0
    ds = read_dataset(tmp_path / "out")
    q, t = pose_arrays(ds.frames)
    ids = ds.frames.column("image_id").to_pylist()
    assert ids == ["KingsCollege/seq1/frame00001", "KingsCollege/seq1/frame00002", "KingsCollege/seq2/frame00001"]
    for r, (_, c, (w, p, qq, rr)) in enumerate(TRAIN + TEST):
        assert t[r].tolist() == list(c)
        # By hand: the inverse of a unit quaternion is its conjugate (w > 0 in the fixture, so canonical).
        np.testing.assert_allclose(q[r], [w, -p, -qq, -rr], atol=1e-15)
        # Independently: scipy's matrix of W P Q R (scalar last there) transposed is world_from_cam.
        cam_from_world = Rotation.from_quat([p, qq, rr, w]).as_matrix()
        ours = Rotation.from_quat([*q[r, 1:], q[r, 0]]).as_matrix()
        np.testing.assert_allclose(ours, cam_from_world.T, atol=1e-14)
    f = ds.frames.to_pylist()
    assert [x["source_split"] for x in f] == ["train", "train", "test"]
    assert [x["sequence"] for x in f] == ["seq1", "seq1", "seq2"]
    assert all(x["dataset"] == "cambridge" and x["location_id"] == x["image_id"] for x in f)


def test_nvm_intrinsics_jpg_names_and_image_sizes(tmp_path):
    tiny_scene(tmp_path / "a", images=True)
    assert convert(tmp_path / "a", tmp_path / "with_images") == 0
    f = read_dataset(tmp_path / "with_images").frames.to_pylist()
    # fixture: NVM focal 1600 + k, radial -0.01 (k + 1); images 64x36 -> principal point (32, 18), k = -r
    assert [x["params"] for x in f] == [[1600.0, 32.0, 18.0, 0.01], [1601.0, 32.0, 18.0, 0.02],
                                        [1602.0, 32.0, 18.0, 0.03]]
    assert {(x["camera_model"], x["width"], x["height"]) for x in f} == {("SIMPLE_RADIAL", 64, 36)}
    assert f[0]["image_path"] == "images/KingsCollege/seq1/frame00001.png"
    assert main(["validate", str(tmp_path / "with_images")]) == 0  # per-image focals: a warning, not an error
    tiny_scene(tmp_path / "b", images=False)
    assert convert(tmp_path / "b", tmp_path / "no_images") == 0
    f = read_dataset(tmp_path / "no_images").frames.to_pylist()
    assert f[2]["params"] == [1602.0, 960.0, 540.0, 0.03] and (f[2]["width"], f[2]["height"]) == (1920, 1080)
    tiny_scene(tmp_path / "c", nvm=False)
    assert convert(tmp_path / "c", tmp_path / "no_nvm") == 0
    f = read_dataset(tmp_path / "no_nvm").frames.to_pylist()
    assert {x["params"] is None and x["camera_model"] is None for x in f} == {True}


def test_crlf_lists_and_two_scenes(tmp_path):
    tiny_scene(tmp_path / "src", "ShopFacade", eol="\r\n")
    tiny_scene(tmp_path / "src", "OldHospital")
    assert convert(tmp_path / "src", tmp_path / "out") == 0
    ds = read_dataset(tmp_path / "out")
    assert ds.manifest["source"]["scenes"] == ["OldHospital", "ShopFacade"]
    assert ds.frames.num_rows == 6
    assert convert(tmp_path / "src", tmp_path / "one", "--scene", "ShopFacade") == 0
    assert read_dataset(tmp_path / "one").frames.num_rows == 3


FAULTY = [
    ("seq1/frame00001.png", (1.0, 2.0, 3.0), (2 * 0.6, 2 * 0.8, 0.0, 0.0)),   # norm 2 (Street)
    ("seq1/frame00002.png", (2.0e4, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)),         # |t| > 1e4 (GreatCourt)
    ("seq1/frame00003.png", (0.5, 0.5, 0.5), (1.0, 0.0, 0.0, 0.0)),           # fine
]


def test_faulty_poses_reported_normalised_or_dropped(tmp_path, capsys):
    tiny_scene(tmp_path / "src", "Street", nvm=False, train=FAULTY, test=[])
    assert main(["convert", "cambridge", str(tmp_path / "src"), str(tmp_path / "out")]) == 0
    err = " ".join(capsys.readouterr().err.split())
    assert "Street/dataset_train.txt:4: seq1/frame00001.png: quaternion norm 2 (normalised)" in err
    assert "Street/dataset_train.txt:5: seq1/frame00002.png: camera centre |t| = 20000 > 10000 (kept)" in err
    ds = read_dataset(tmp_path / "out")
    q, t = pose_arrays(ds.frames)
    np.testing.assert_allclose(q[0], [0.6, -0.8, 0.0, 0.0], atol=1e-15)  # (1.2, 1.6, 0, 0) / 2, conjugated
    assert t[1].tolist() == [2.0e4, 0.0, 0.0]
    assert ds.manifest["faulty"]["count"] == 2
    assert convert(tmp_path / "src", tmp_path / "dropped", "--drop-faulty") == 0
    ds = read_dataset(tmp_path / "dropped")
    assert ds.frames.column("image_id").to_pylist() == ["Street/seq1/frame00003"]
    assert any("2 faulty pose(s) dropped" in n for n in ds.manifest["notes"])


OK_LINE = ("seq1/frame00009.png", (1.0, 2.0, 3.0), unit((1.0, 0.0, 0.0, 0.0)))


@pytest.mark.parametrize("case, expect", [
    ("header", "dataset_train.txt:1: expected the header line 'Visual Landmark Dataset V1', found 'Visual Landmark"),
    ("columns", "dataset_test.txt:5: expected 8 fields 'IMAGE X Y Z W P Q R', found 7 fields"),
    ("nan", "dataset_test.txt:4: expected a finite number for Y, found 'nan'"),
    ("escape", "dataset_test.txt:4: expected a relative path inside the source root"),
    ("duplicate", "dataset_test.txt:4: expected each image listed once, found seq1/frame00001.png, also at "
                  "dataset_train.txt:4"),
    ("nvm", "reconstruction.nvm:4: expected 11 fields"),
    ("zero", "dataset_test.txt:4: expected a non-zero, finite quaternion W P Q R, found 0 0 0 0"),
    ("missing-list", "dataset_test.txt: expected the scene's pose list, found no such file"),
])
def test_bad_input_exit_1_names_file_and_line(tmp_path, capsys, case, expect):
    src = tmp_path / "src"
    sdir = tiny_scene(src)
    test = sdir / "dataset_test.txt"
    if case == "header":
        write_list(sdir / "dataset_train.txt", TRAIN, header=HEADER.replace("V1", "V2"))
    elif case == "columns":
        test.write_text(HEADER + "seq2/a.png 1 2 3 1 0 0 0\nseq2/b.png 1 2 3 1 0 0\n")
    elif case == "nan":
        test.write_text(HEADER + "seq2/a.png 1 nan 3 1 0 0 0\n")
    elif case == "escape":
        test.write_text(HEADER + "../x.png 1 2 3 1 0 0 0\n")
    elif case == "zero":
        test.write_text(HEADER + "seq2/a.png 1 2 3 0 0 0 0\n")
    elif case == "duplicate":
        write_list(test, [TRAIN[0]])
    elif case == "nvm":
        nvm = sdir / "reconstruction.nvm"
        lines = nvm.read_text().split("\n")
        lines[3] = lines[3].rsplit(" ", 2)[0]
        nvm.write_text("\n".join(lines))
    else:
        test.unlink()
    assert convert(src, tmp_path / "out") == 1
    err = capsys.readouterr().err
    assert expect in " ".join(err.split()), err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()
