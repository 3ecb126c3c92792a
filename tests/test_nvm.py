"""``lsi convert nvm``: NVM_V3 camera blocks, checked by hand and against kapture's own NVM importer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from kit import assert_refused, convert, snapshot, write_jpeg, write_png

from lsi_tools.core.io import read_dataset
from lsi_tools.core.schema import column_array, pose_arrays

C, S = float(np.cos(np.pi / 4)), float(np.sin(np.pi / 4))  # 90 deg about z: (C, 0, 0, S)


def write_nvm(path: Path, cams: list[str], points: list[str] = (), tail: str = "0\n") -> Path:
    """The fake in VisualSfM's layout: header, blank line, camera count and lines, point count and lines,
    blank line, the 0 that ends the model list."""
    path.parent.mkdir(parents=True, exist_ok=True)
    body = "NVM_V3\n\n" + f"{len(cams)}\n" + "".join(c + "\n" for c in cams)
    body += f"{len(points)}\n" + "".join(p + "\n" for p in points) + "\n" + tail
    path.write_text(body)
    return path


def test_pose_is_the_inverse_rotation_and_the_centre_and_intrinsics_from_the_header(tmp_path):
    src = tmp_path / "src"
    write_jpeg(src / "db" / "1.jpg", 64, 48)
    write_png(src / "query" / "2.png", 30, 20)
    f = write_nvm(src / "model.nvm", [f"db/1.jpg 500 {C!r} 0 0 {S!r} 1 2 3 -0.01 0",
                                      "query/2.png 250.5 1 0 0 0 -4 0.5 7 0.25 0",
                                      "db/missing.jpg 300 0 1 0 0 0 0 0 0 0"],
                  points=["0 0 0 255 255 255 1 0 0 10 20"])
    assert convert("nvm", f, tmp_path / "out", "--scene", "aachen").code == 0
    ds = read_dataset(tmp_path / "out")
    # rows in the order of the table layout (scene, sequence, location, camera): compared in source order
    by_id = {i: r for r, i in enumerate(column_array(ds.frames, "image_id").tolist())}
    assert set(by_id) == {"aachen/db/1", "aachen/query/2", "aachen/db/missing"}
    frames = ds.frames.take([by_id[i] for i in ("aachen/db/1", "aachen/query/2", "aachen/db/missing")])
    q, t = pose_arrays(frames)
    # camera_from_world = Rz(90) -> world_from_cam = Rz(-90); the centre is taken as written
    np.testing.assert_allclose(q, [[C, 0, 0, -S], [1, 0, 0, 0], [0, 1, 0, 0]], atol=1e-16)
    np.testing.assert_array_equal(t, [[1, 2, 3], [-4, 0.5, 7], [0, 0, 0]])
    assert column_array(frames, "sequence").tolist() == ["db", "query", "db"]
    # SIMPLE_RADIAL f, w/2, h/2, k = -radial; no size (absent image) -> no intrinsics
    assert frames.column("params").to_pylist() == [[500, 32, 24, 0.01], [250.5, 15, 10, -0.25], None]
    assert frames.column("camera_model").to_pylist() == ["SIMPLE_RADIAL", "SIMPLE_RADIAL", None]
    assert frames.column("image_path").to_pylist() == ["images/db/1.jpg", "images/query/2.png", None]
    assert ds.manifest["notes"] == ["warning: 1 of 3 images missing (poses kept; no size, so their intrinsics "
                                    "are left null)"]
    assert ds.manifest["intrinsics"]["frames"] == 2


def test_images_folder_and_further_models_are_noted(tmp_path):
    write_png(tmp_path / "imgs" / "a.png", 8, 6)
    second = "1\nb.png 100 1 0 0 0 0 0 0 0 0\n0\n\n0\n"
    f = write_nvm(tmp_path / "m" / "model.nvm", ["a.png 100 1 0 0 0 0 0 0 0 0"], tail=second)
    assert convert("nvm", f, tmp_path / "out", "--images", tmp_path / "imgs").code == 0
    ds = read_dataset(tmp_path / "out")
    assert ds.frames.num_rows == 1 and ds.frames.column("width").to_pylist() == [8]
    assert any("1 further model(s)" in n for n in ds.manifest["notes"])


@pytest.mark.parametrize("tail", [
    "0\n#the last part of NVM file points to the PLY files\n#the first number is the number of associated PLY "
    "files\n0\n",
    "#the last part of NVM file points to the PLY files\n0\n",
    "",
])
def test_the_ply_comments_after_the_models_end_the_model_list(tmp_path, tail):
    f = write_nvm(tmp_path / "src" / "model.nvm", ["a.png 100 1 0 0 0 0 0 0 0 0"], points=["0 0 0 1 2 3 0"], tail=tail)
    assert convert("nvm", f, tmp_path / "out").code == 0
    assert not any("further model" in n for n in read_dataset(tmp_path / "out").manifest["notes"])


def test_agrees_with_kapture_import_nvm(tmp_path):
    pytest.importorskip("quaternion")
    image = pytest.importorskip("PIL.Image")
    imp = pytest.importorskip("tools.kapture_import_nvm")
    csv = pytest.importorskip("kapture.io.csv")
    rng = np.random.default_rng(7)
    src, n = tmp_path / "src", 40
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    centre = rng.uniform(-200, 200, size=(n, 3))
    rows = []
    for i in range(n):
        w, h = 20 + i, 10 + 2 * i
        (src / "s").mkdir(parents=True, exist_ok=True)
        image.new("L", (w, h)).save(src / "s" / f"{i}.png")
        nums = " ".join(repr(float(v)) for v in [rng.uniform(300, 900), *q[i], *centre[i], rng.normal() * 0.1])
        rows.append(f"s/{i}.png {nums} 0")
    f = write_nvm(src / "model.nvm", rows)
    imp.import_nvm(str(f), str(src), str(tmp_path / "kap"), None, False, False, True)
    kd = csv.kapture_from_dir(str(tmp_path / "kap"))
    assert convert("nvm", f, tmp_path / "out").code == 0
    ds = read_dataset(tmp_path / "out")
    ours_q, ours_t = pose_arrays(ds.frames)
    by_name = {name: (ts, sensor) for ts, sensor, name in __import__("kapture").flatten(kd.records_camera)}
    params = ds.frames.column("params").to_pylist()
    for r, rel in enumerate(column_array(ds.frames, "image_path").tolist()):
        ts, sensor = by_name[rel.removeprefix("images/")]
        world_from_cam = kd.trajectories[ts, sensor].inverse()
        np.testing.assert_allclose(ours_t[r], world_from_cam.t_raw, atol=1e-9)
        kq = np.array(world_from_cam.r_raw) * np.sign(world_from_cam.r_raw[0])
        np.testing.assert_allclose(ours_q[r], kq, atol=1e-12)
        cam = kd.sensors[sensor]
        kw, kh, *kparams = cam.camera_params
        assert (kw, kh) == (ds.frames.column("width")[r].as_py(), ds.frames.column("height")[r].as_py())
        np.testing.assert_allclose(params[r], kparams, rtol=0, atol=1e-12)


GOOD = "a.png 100 1 0 0 0 0 0 0 0 0"


@pytest.mark.parametrize("text, where, needle", [
    ("NVM_V2\n\n1\n" + GOOD + "\n0\n", ":1", "the header 'NVM_V3'"),
    ("NVM_V3 FixedK 1 2 3 4\n\n1\n" + GOOD + "\n0\n", ":1", "per-image calibration"),
    ("NVM_V3\n\ntwo\n" + GOOD + "\n0\n", ":3", "the camera count"),
    ("NVM_V3\n\n2\n" + GOOD + "\nb.png 100 1 0 0 0 0 0 0 0\n0\n", ":5", "11 fields"),
    ("NVM_V3\n\n2\n" + GOOD + "\nb.png 0 1 0 0 0 0 0 0 0 0\n0\n", ":5", "a positive focal length"),
    ("NVM_V3\n\n2\n" + GOOD + "\nb.png nan 1 0 0 0 0 0 0 0 0\n0\n", ":5", "a finite number for the focal length"),
    ("NVM_V3\n\n2\n" + GOOD + "\nb.png 100 1 0 0 0 inf 0 0 0 0\n0\n", ":5", "a finite number for Cx"),
    ("NVM_V3\n\n2\n" + GOOD + "\nb.png 100 0 0 0 0 0 0 0 0 0\n0\n", ":5", "non-zero, finite quaternion"),
    ("NVM_V3\n\n2\n" + GOOD + "\nb.png 100 1 0 0 0 0 0 0 0 1\n0\n", ":5", "the last field 0"),
    ("NVM_V3\n\n2\n" + GOOD + "\n./a.png 100 1 0 0 0 0 0 0 0 0\n0\n", ":5", "also at model.nvm:4"),
    ("NVM_V3\n\n2\n" + GOOD + "\n../b.png 100 1 0 0 0 0 0 0 0 0\n0\n", ":5", "inside the source root"),
    ("NVM_V3\n\n3\n" + GOOD + "\n" + GOOD.replace("a.", "b.") + "\n", ":6", "3 camera lines"),
    ("NVM_V3\n\n1\n" + GOOD + "\nmany\n", ":5", "the 3D point count"),
])
def test_bad_input_exit_1_names_file_and_line(tmp_path, text, where, needle):
    src = tmp_path / "src"
    src.mkdir()
    (src / "model.nvm").write_text(text)
    before = snapshot(src)
    res = convert("nvm", src / "model.nvm", tmp_path / "out")
    assert_refused(res, f"model.nvm{where}", needle)
    assert not (tmp_path / "out").exists() and snapshot(src) == before


def test_a_link_leaving_the_images_folder_is_refused_at_its_line(tmp_path):
    write_png(tmp_path / "outside" / "x.png", 4, 4)
    src = tmp_path / "src"
    src.mkdir()
    (src / "x.png").symlink_to(tmp_path / "outside" / "x.png")
    f = write_nvm(src / "model.nvm", [GOOD, "x.png 100 1 0 0 0 0 0 0 0 0"])
    res = convert("nvm", f, tmp_path / "out")
    assert_refused(res, "model.nvm:5", "a link to")
    assert not (tmp_path / "out").exists()
