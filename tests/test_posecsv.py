"""``lsi convert csv``: the template converter, checked against poses worked out by hand.

Also the template for a new converter's test: a fake in the real format, hand-computed expectations, and
the bad-input table (exit 1, one line naming file and line, nothing written).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from kit import assert_refused, convert, snapshot, write_png

from lsi_tools.core.io import read_dataset
from lsi_tools.core.schema import column_array, pose_arrays

C, S = float(np.cos(np.pi / 4)), float(np.sin(np.pi / 4))  # 90 deg about z: (C, 0, 0, S)


def write_csv(path: Path, header: str, rows: list[str]) -> Path:
    """The fake: a header line naming the columns, then one line per image."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("# exported by hand\n" + header + "\n" + "".join(r + "\n" for r in rows))
    return path


def frames(out: Path):
    ds = read_dataset(out)
    q, t = pose_arrays(ds.frames)
    return ds, q, t


def test_world_from_cam_with_centre_is_taken_as_is(tmp_path):
    f = write_csv(tmp_path / "src" / "poses.csv", "image, qw, qx, qy, qz, cx, cy, cz",
                  [f"a/1.png, {C!r}, 0, 0, {S!r}, 1, 2, 3", "b/2.png, 1, 0, 0, 0, -1.5, 0, 0.25"])
    assert convert("csv", f, tmp_path / "out", "--rotation", "world_from_cam").code == 0
    ds, q, t = frames(tmp_path / "out")
    np.testing.assert_array_equal(t, [[1, 2, 3], [-1.5, 0, 0.25]])
    np.testing.assert_allclose(q, [[C, 0, 0, S], [1, 0, 0, 0]], atol=1e-16)
    assert column_array(ds.frames, "image_id").tolist() == ["csv/a/1", "csv/b/2"]
    assert column_array(ds.frames, "sequence").tolist() == ["a", "b"]
    assert column_array(ds.frames, "camera_id").tolist() == ["cam0", "cam0"]
    assert ds.manifest["source"]["format"] == "csv" and ds.manifest["images"]["mode"] == "none"


def test_cam_from_world_translation_is_inverted(tmp_path):
    # cam_from_world: 90 deg about z, t = (1, 0, 0). By hand: R_wc = Rz(-90), centre = -R_wc t = -(0, -1, 0).
    f = write_csv(tmp_path / "src" / "p.csv", "qw,qx,qy,qz,tx,ty,tz,image,split",
                  [f"{C!r},0,0,{S!r},1,0,0,x.png,test"])
    assert convert("csv", f, tmp_path / "out", "--rotation", "cam_from_world").code == 0
    ds, q, t = frames(tmp_path / "out")
    np.testing.assert_allclose(t, [[0, 1, 0]], atol=1e-15)
    np.testing.assert_allclose(q, [[C, 0, 0, -S]], atol=1e-16)
    assert column_array(ds.frames, "source_split").tolist() == ["test"]


def test_cam_from_world_with_centre_keeps_the_centre(tmp_path):
    f = write_csv(tmp_path / "src" / "p.csv", "image,qw,qx,qy,qz,cx,cy,cz,camera,sequence",
                  [f"x.png,{C!r},0,0,{S!r},4,5,6,left,run1"])
    assert convert("csv", f, tmp_path / "out", "--rotation", "cam_from_world").code == 0
    ds, q, t = frames(tmp_path / "out")
    np.testing.assert_array_equal(t, [[4, 5, 6]])
    np.testing.assert_allclose(q, [[C, 0, 0, -S]], atol=1e-16)
    assert column_array(ds.frames, "camera_id").tolist() == ["left"]
    assert column_array(ds.frames, "sequence").tolist() == ["run1"]


def test_images_are_found_sized_and_linked(tmp_path):
    src = tmp_path / "src"
    write_png(src / "a" / "1.png", 64, 48)
    f = write_csv(src / "p.csv", "image,qw,qx,qy,qz,cx,cy,cz", ["a/1.png,1,0,0,0,0,0,0", "a/2.png,1,0,0,0,1,0,0"])
    assert convert("csv", f, tmp_path / "out", "--rotation", "world_from_cam").code == 0
    ds, _, _ = frames(tmp_path / "out")
    assert ds.frames.column("image_path").to_pylist() == ["images/csv/a/1.png", None]
    assert ds.frames.column("width").to_pylist() == [64, None]
    assert (tmp_path / "out" / "images" / "csv" / "a" / "1.png").resolve() == (src / "a" / "1.png").resolve()
    assert ds.manifest["notes"] == ["1 of 2 images missing (poses kept)"]


HEAD = "image,qw,qx,qy,qz,cx,cy,cz"


@pytest.mark.parametrize("header, rows, where, text", [
    ("image,qw,qx,qy,cx,cy,cz", ["x.png,1,0,0,0,0,0"], ":2", "a header naming image, qw"),
    ("image,qw,qx,qy,qz,cx,cy,cz,tx,ty,tz", ["x.png,1,0,0,0,0,0,0,0,0,0"], ":2", "either cx, cy, cz"),
    ("image,qw,qx,qy,qz,cx,cx,cz", ["x.png,1,0,0,0,0,0,0"], ":2", "naming each column once"),
    (HEAD, ["x.png,1,0,0,0,0,0,0", "y.png,1,0,0,0,nan,0,0"], ":4", "a finite position"),
    (HEAD, ["x.png,1,0,0,0,0,0,0", "y.png,0,0,0,0,0,0,0"], ":4", "non-zero, finite"),
    (HEAD, ["x.png,1,0,0,0,0,0,0", "y.png,1,0,0,zero,0,0,0"], ":4", "8 fields"),
    (HEAD, ["x.png,1,0,0,0,0,0,0", "../y.png,1,0,0,0,0,0,0"], ":4", "inside the source root"),
    (HEAD, ["x.png,1,0,0,0,0,0,0", "./x.png,1,0,0,0,0,0,0"], ":4", "also at p.csv:3"),
    (HEAD, ["x.png,1,0,0,0,0,0"], ":3", "8 fields"),
])
def test_bad_input_exit_1_names_file_and_line(tmp_path, header, rows, where, text):
    f = write_csv(tmp_path / "src" / "p.csv", header, rows)
    before = snapshot(tmp_path / "src")
    res = convert("csv", f, tmp_path / "out", "--rotation", "world_from_cam")
    assert_refused(res, f"p.csv{where}", text)
    assert not (tmp_path / "out").exists() and snapshot(tmp_path / "src") == before


def test_rotation_must_be_named(tmp_path):
    f = write_csv(tmp_path / "src" / "p.csv", HEAD, ["x.png,1,0,0,0,0,0,0"])
    res = convert("csv", f, tmp_path / "out")
    assert res.code == 2 and "--rotation" in res.err and not (tmp_path / "out").exists()
