"""7-Scenes converter on fake trees in the release's format; expected values computed by hand here."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import numpy as np
import pytest
from sevenscenes_fakes import noisy_pose, rot_z, tiny_scene, write_pose, write_split

from lsi_tools.cli import main
from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.core.io import read_dataset
from lsi_tools.core.schema import column_array, pose_arrays


def convert(src: Path, out: Path, *extra: str) -> int:
    return main(["convert", "7scenes", str(src), str(out), "-q", *extra])


def rows_by_id(ds):
    ids = column_array(ds.frames, "image_id")
    return {i: k for k, i in enumerate(ids)}


def test_pose_is_the_file_centre_and_orthonormalised_block(tmp_path):
    written = tiny_scene(tmp_path / "src")
    assert convert(tmp_path / "src", tmp_path / "out") == 0
    ds = read_dataset(tmp_path / "out")
    q, t = pose_arrays(ds.frames)
    rows = rows_by_id(ds)
    assert set(rows) == set(written)
    for image_id, m in written.items():
        r = rows[image_id]
        assert t[r].tolist() == m[:3, 3].tolist()  # bit-exact: the last column of pose.txt
        seq, k = int(image_id.split("/")[1][4:]), int(image_id[-6:])
        half = np.radians(10.0 * k + seq) / 2  # the fixture's block is rot_z(10k + seq) @ (I + eps S)
        np.testing.assert_allclose(q[r], [np.cos(half), 0.0, 0.0, np.sin(half)], atol=1e-12)
    assert ds.manifest["poses"]["mode"] == "raw"
    # |rot_z @ (eps S)| entries reach about 0.9e-4 for the fixture's S: reported, not hidden.
    assert 5e-5 < ds.manifest["poses"]["max_orthonormal_deviation"] < 1.5e-4
    assert any("largest deviation" in n for n in ds.manifest["notes"])


def test_columns_splits_intrinsics_and_depth(tmp_path):
    tiny_scene(tmp_path / "src", train=(1, 3), test=(2,))
    assert convert(tmp_path / "src", tmp_path / "out") == 0
    ds = read_dataset(tmp_path / "out")
    f = ds.frames.to_pylist()
    by_id = {r["image_id"]: r for r in f}
    r = by_id["chess/seq-03/frame-000001"]
    assert (r["scene"], r["sequence"], r["source_split"], r["dataset"]) == ("chess", "seq-03", "train", "7scenes")
    assert by_id["chess/seq-02/frame-000000"]["source_split"] == "test"
    assert r["location_id"] == r["image_id"] and r["is_ceiling"] is False
    assert (r["camera_model"], r["width"], r["height"]) == ("PINHOLE", 640, 480)
    assert r["params"] == [525.0, 525.0, 320.0, 240.0]
    assert r["image_path"] == "images/chess/seq-03/frame-000001.color.png"
    assert (ds.root / r["image_path"]).is_symlink()
    # depth maps travel with the images (same link/copy mode), relative to the dataset folder
    assert r["depth_path"] == "images/chess/seq-03/frame-000001.depth.png"
    src_depth = (tmp_path / "src" / "chess" / "seq-03" / "frame-000001.depth.png").resolve()
    assert (ds.root / r["depth_path"]).is_symlink()
    assert (ds.root / r["depth_path"]).resolve() == src_depth
    assert ds.manifest["counts"]["frames"] == 6
    assert main(["validate", str(tmp_path / "out")]) == 0
    assert convert(tmp_path / "src", tmp_path / "bare", "--images", "none") == 0
    assert read_dataset(tmp_path / "bare").frames.column("depth_path").null_count == 6


def test_release_text_quirks_crlf_tabs_long_exponents(tmp_path):
    scene = tmp_path / "src" / "heads"
    scene.mkdir(parents=True)
    write_split(scene / "TrainSplit.txt", [1])
    write_split(scene / "TestSplit.txt", [])
    seq = scene / "seq-01"
    seq.mkdir()
    text = ("1.0000000e+000\t0.0000000e+000\t0.0000000e+000\t1.2345678e+000\t\r\n"
            "0.0000000e+000\t1.0000000e+000\t0.0000000e+000\t-2.5000000e-002\t\r\n"
            "0.0000000e+000  0.0000000e+000  1.0000000e+000  3.0000000e+000 \r\n"
            "0.0000000e+000\t0.0000000e+000\t0.0000000e+000\t1.0000000e+000\t\r\n")
    (seq / "frame-000000.pose.txt").write_bytes(text.encode())
    assert convert(tmp_path / "src", tmp_path / "out", "--focal", "585") == 0
    ds = read_dataset(tmp_path / "out")
    q, t = pose_arrays(ds.frames)
    assert t[0].tolist() == [1.2345678, -0.025, 3.0]
    assert q[0].tolist() == [1.0, 0.0, 0.0, 0.0]
    assert ds.frames.column("params").to_pylist()[0] == [585.0, 585.0, 320.0, 240.0]
    assert ds.frames.column("image_path").null_count == 1  # no colour file: poses only


def kapture_rgb_from_depth() -> np.ndarray:
    """R and T read out of kapture's own importer source (an independent copy of the calibration)."""
    pytest.importorskip("kapture")
    spec = importlib.util.find_spec("tools.kapture_import_7scenes")
    if spec is None or spec.origin is None:
        pytest.skip("kapture's 7-Scenes importer is not installed")
    src = Path(spec.origin).read_text()
    nums = r"([-+0-9.eE]+)"
    r_txt = re.search(r"R = np\.array\(\[(.*?)\]\)\n", src, re.S).group(1)
    t_txt = re.search(r"T = np\.array\(\[(.*?)\]\)", src, re.S).group(1)
    m = np.eye(4)
    m[:3, :3] = np.array([float(v) for v in re.findall(nums, r_txt)]).reshape(3, 3)
    m[:3, 3] = [float(v) for v in re.findall(nums, t_txt)]
    return m


def test_rgb_poses_apply_kapture_depth_to_colour_calibration(tmp_path):
    rgb_from_depth = kapture_rgb_from_depth()
    written = tiny_scene(tmp_path / "src", frames=1)
    assert convert(tmp_path / "src", tmp_path / "raw") == 0
    assert convert(tmp_path / "src", tmp_path / "rgb", "--poses", "rgb") == 0
    ds = read_dataset(tmp_path / "rgb")
    assert ds.manifest["poses"]["mode"] == "rgb"
    q, t = pose_arrays(ds.frames)
    _, t_raw = pose_arrays(read_dataset(tmp_path / "raw").frames)
    for image_id, r in rows_by_id(ds).items():
        seq = int(image_id.split("/")[1][4:])
        world_from_depth = np.eye(4)
        world_from_depth[:3, :3] = rot_z(float(seq))  # the nearest rotation of the written block
        world_from_depth[:3, 3] = written[image_id][:3, 3]
        world_from_rgb = world_from_depth @ np.linalg.inv(rgb_from_depth)
        # kapture's R is orthonormal to ~1e-8 only; the converter uses its nearest rotation
        np.testing.assert_allclose(t[r], world_from_rgb[:3, 3], atol=1e-7)
        w, x, y, z = q[r]
        rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        np.testing.assert_allclose(rot, world_from_rgb[:3, :3], atol=1e-7)
        shift = np.linalg.norm(t[r] - t_raw[r])
        assert 0.025 < shift < 0.027  # the colour camera sits about 2.6 cm from the depth camera


def test_scene_selection(tmp_path, capsys):
    tiny_scene(tmp_path / "src", "chess")
    tiny_scene(tmp_path / "src", "fire")
    assert convert(tmp_path / "src", tmp_path / "out", "--scene", "fire") == 0
    assert set(column_array(read_dataset(tmp_path / "out").frames, "scene")) == {"fire"}
    assert convert(tmp_path / "src", tmp_path / "all") == 0
    assert set(column_array(read_dataset(tmp_path / "all").frames, "scene")) == {"chess", "fire"}
    assert convert(tmp_path / "src", tmp_path / "x", "--scene", "heads") == 1
    assert "heads" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def _bad_pose(root: Path, text: str) -> str:
    p = root / "chess" / "seq-01" / "frame-000001.pose.txt"
    p.write_bytes(text.encode())
    return "frame-000001.pose.txt"


GOOD = "1 0 0 0\r\n0 1 0 0\r\n0 0 1 0\r\n0 0 0 1\r\n"


@pytest.mark.parametrize("case, expect", [
    ("columns", "frame-000001.pose.txt:2: expected 4 numbers on the line, found 3 fields"),
    ("nan", "frame-000001.pose.txt:3: expected a finite number for column 2, found 'nan'"),
    ("word", "frame-000001.pose.txt:1: expected a number for column 4, found 'x'"),
    ("bottom", "frame-000001.pose.txt:4: expected the last row 0 0 0 1"),
    ("reflection", "frame-000001.pose.txt: expected a rotation block (orthonormal within 0.01), found a reflection"),
    ("split-missing", "TestSplit.txt:2: expected a sequence of chess, found seq-07, which has no folder"),
    ("split-line", "TrainSplit.txt:1: expected a line like 'sequence1', found 'seq1'"),
])
def test_bad_input_exit_1_names_file_and_line(tmp_path, capsys, case, expect):
    src = tmp_path / "src"
    tiny_scene(src)
    if case == "columns":
        _bad_pose(src, GOOD.replace("0 1 0 0", "0 1 0"))
    elif case == "nan":
        _bad_pose(src, GOOD.replace("0 0 1 0", "0 nan 1 0"))
    elif case == "word":
        _bad_pose(src, GOOD.replace("1 0 0 0", "1 0 0 x", 1))
    elif case == "bottom":
        _bad_pose(src, GOOD.replace("0 0 0 1", "0 0 1 1"))
    elif case == "reflection":
        write_pose(src / "chess" / "seq-01" / "frame-000001.pose.txt", np.diag([1.0, 1.0, -1.0, 1.0]))
    elif case == "split-missing":
        write_split(src / "chess" / "TestSplit.txt", [2, 7])
    else:
        (src / "chess" / "TrainSplit.txt").write_bytes(b"seq1\r\n")
    assert convert(src, tmp_path / "out") == 1
    err = capsys.readouterr().err
    assert expect in " ".join(err.split()), err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_noisy_pose_fixture_nearest_rotation_is_exact():
    """The fixture's premise, checked with an SVD here: the polar factor of r (I + eps S) is r."""
    m = noisy_pose(rot_z(33.0), np.zeros(3))[:3, :3]
    u, _, vt = np.linalg.svd(m)
    np.testing.assert_allclose(u @ vt, rot_z(33.0), atol=1e-14)


def test_read_all_reads_files_larger_than_one_chunk(tmp_path):
    from lsi_tools.ingest.readers.text import read_all

    big = bytes(range(256)) * 1000  # 256 kB, several os.read chunks
    (tmp_path / "big").write_bytes(big)
    (tmp_path / "small").write_bytes(b"1 2\r\n")
    assert read_all([tmp_path / "big", tmp_path / "small"]) == [big, b"1 2\r\n"]


def test_matrix_files_fast_and_slow_paths_read_the_same_numbers():
    """The Arrow path (all files at once) and the Python path (taken when Arrow refuses something Python
    reads: a BOM, CR line ends) give the same float64 values; '0.1_0', which Python's float reads, is refused
    by both (issue 21: one number grammar, core.numbers)."""
    from lsi_tools.ingest.readers.text import _matrix_fast, matrix_files

    rows = ["9.9935108e-001\t-2.6544460e-002\t2.4366399e-002\t-3.2245651e-001", "0 1 0 0.1", "0 0 1 -1e-300",
            "0 0 0 1"]
    expected = [[float(v) for v in r.split()] for r in rows]
    crlf = ("\r\n".join(rows) + "\r\n").encode()
    fast = [crlf, crlf.replace(b"\t", b"   ").replace(b"\r\n", b"\n")]
    slow = [crlf.replace(b"\r\n", b"\r"), b"\xef\xbb\xbf" + crlf]
    assert _matrix_fast(fast, 4, 4) is not None and all(_matrix_fast([d], 4, 4) is None for d in slow)
    assert matrix_files(fast, ["a", "b"], 4, 4).tolist() == [expected] * 2
    got = matrix_files(slow, ["c", "d"], 4, 4)
    assert got.tolist() == [expected] * 2
    with pytest.raises(SourceLayoutError, match="'0.1_0'"):
        matrix_files([crlf.replace(b"0.1", b"0.1_0")], ["e"], 4, 4)
