"""`lsi validate`, `lsi schema` and the CLI contract (exit codes, one-line errors, no tracebacks)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from frames_factory import grid_frames, minimal_manifest

from lsi_tools.cli import main
from lsi_tools.core import io
from lsi_tools.core.schema import schema_json


def broken_dataset(tmp_path, frames: pa.Table, images_mode: str = "none"):
    """Write a dataset folder by hand, skipping the writer's validation (as a foreign tool might)."""
    root = tmp_path / "broken"
    good = io.write_dataset(root, grid_frames(1, 1), minimal_manifest())
    manifest = dict(good.manifest, images={"mode": images_mode, "count": 0})
    (root / io.MANIFEST).write_text(json.dumps(manifest))
    pq.write_table(frames, root / io.FRAMES)
    return root


def with_poses(q=None, t=None, n_loc=3):
    return grid_frames(n_loc, 1, q=q, t=t)


def test_valid_dataset_passes(tmp_path, capsys):
    io.write_dataset(tmp_path / "ds", grid_frames(), minimal_manifest())
    assert main(["validate", str(tmp_path / "ds")]) == 0
    assert "poses-only dataset" in capsys.readouterr().err


def test_non_unit_quaternion_names_row(tmp_path, capsys):
    q = np.tile([1.0, 0, 0, 0], (3, 1))
    q[2] = [0.9, 0, 0, 0]
    assert main(["validate", str(broken_dataset(tmp_path, with_poses(q=q)))]) == 1
    e = capsys.readouterr().err
    assert "non-unit quaternion" in e and "row 2 image_id 's1/00002-cam0'" in e and "norm 0.9" in e


def test_nan_names_row(tmp_path, capsys):
    t = np.zeros((3, 3))
    t[1, 2] = np.nan
    assert main(["validate", str(broken_dataset(tmp_path, with_poses(t=t)))]) == 1
    e = capsys.readouterr().err
    assert "NaN or infinite" in e and "row 1 image_id 's1/00001-cam0'" in e


def test_duplicate_id_names_rows(tmp_path, capsys):
    f = grid_frames(3, 1)
    ids = f.column("image_id").to_pylist()
    ids[2] = ids[0]
    f = f.set_column(0, "image_id", pa.array(ids))
    assert main(["validate", str(broken_dataset(tmp_path, f))]) == 1
    e = capsys.readouterr().err
    assert "duplicate image_id" in e and "row 0" in e and "row 2" in e


def test_missing_image_file_names_row(tmp_path, capsys):
    f = grid_frames(2, 1)
    f = f.set_column(f.schema.get_field_index("image_path"), "image_path",
                     pa.array(["images/a.jpg", "images/b.jpg"]))
    root = broken_dataset(tmp_path, f, images_mode="copy")
    (root / "images").mkdir()
    (root / "images" / "a.jpg").write_bytes(b"x")
    assert main(["validate", str(root)]) == 1
    e = capsys.readouterr().err
    assert "image file missing" in e and "row 1 image_id 's1/00001-cam0' (images/b.jpg)" in e


def test_wrong_column_type_is_an_error(tmp_path, capsys):
    f = grid_frames(2, 1)
    f = f.set_column(f.schema.get_field_index("world_from_cam_t"), "world_from_cam_t",
                     pa.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], pa.list_(pa.float32())))
    assert main(["validate", str(broken_dataset(tmp_path, f))]) == 1
    assert "column 'world_from_cam_t' has type" in capsys.readouterr().err


def test_split_report_prints_verdict_and_passes_with_warnings(tmp_path, capsys):
    f = grid_frames(6, 1)
    root = io.write_dataset(tmp_path / "ds", f, minimal_manifest()).root
    ids = f.column("image_id").to_pylist()
    io.write_split(root, "alt", ids, ["train", "test"] * 3, {"params": {"mode": "hand"}})
    assert main(["validate", str(root)]) == 0
    assert "splits: alt (check one with --split NAME)" in capsys.readouterr().err
    # Test at x = 1, 3, 5 between training locations at 0, 2, 4: interleaved -> medium risk, a warning.
    assert main(["validate", str(root), "--split", "alt"]) == 0
    cap = capsys.readouterr()
    assert "warning: leakage risk MEDIUM: test locations are interleaved" in cap.err
    assert "ok (0 error(s), 1 warning(s))" in cap.out


def test_not_a_dataset_is_one_line_exit_1(tmp_path, capsys):
    assert main(["validate", str(tmp_path)]) == 1
    e = capsys.readouterr().err
    assert e.count("\n") == 1 and "dataset.json" in e and "Traceback" not in e


def test_schema_json_command(capsys):
    assert main(["schema", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == schema_json()


def test_bad_usage_exits_2():
    assert main(["split", "x", "--mode", "nonsense", "--name", "a"]) == 2


def test_console_script_help_runs():
    r = subprocess.run([sys.executable, "-m", "lsi_tools.cli", "--help"], capture_output=True, text=True)
    assert r.returncode == 0
    for name in ("convert", "split", "validate", "schema", "export"):
        assert name in r.stdout


def test_error_text_with_brackets_is_printed_verbatim(tmp_path, capsys):
    """rich reads '[word]' as markup and drops it; the CLI must print data (paths, found values) verbatim."""
    from navvis_fakes import tiny_release

    path = tmp_path / "[odd] name"
    path.mkdir()
    assert main(["validate", str(path)]) == 1
    assert "[odd] name" in capsys.readouterr().err
    src = tiny_release(tmp_path / "src")
    geo = src / "geo-reference.xml"
    geo.write_text(geo.read_text().replace("+proj=tmerc +ellps=WGS84 +lon_0=11.5 +lat_0=48.1", "[bad, proj]"))
    assert main(["convert", "navvis-indoor", str(src), str(tmp_path / "out"), "-q"]) == 1
    assert "found '[bad, proj]'" in capsys.readouterr().err


def _all_parsers():
    """(argv prefix, parser) for every command and every converter of `lsi convert`."""
    from lsi_tools.cli import build_parser

    todo, found = [((), build_parser())], []
    while todo:
        prefix, parser = todo.pop()
        found.append(prefix)
        for action in parser._actions:
            if action.__class__.__name__ == "_SubParsersAction":
                todo += [((*prefix, name), sub) for name, sub in action.choices.items()]
    return found


def test_every_command_has_working_help(capsys):
    prefixes = _all_parsers()
    names = {" ".join(p) for p in prefixes}
    assert {"convert navvis-indoor", "convert cambridge", "convert 7scenes", "convert rig", "split", "validate",
            "export", "schema", "demo", "synth"} <= names
    for prefix in prefixes:
        assert main([*prefix, "--help"]) == 0, prefix
        assert "usage: lsi" in capsys.readouterr().out


def test_quiet_prints_only_errors(tmp_path, capsys):
    io.write_dataset(tmp_path / "ds", grid_frames(), minimal_manifest())
    assert main(["validate", str(tmp_path / "ds"), "-q"]) == 0
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err == ""  # the poses-only info line is not an error
    q = np.tile([1.0, 0, 0, 0], (3, 1))
    q[1] = [0.5, 0, 0, 0]
    assert main(["validate", str(broken_dataset(tmp_path, with_poses(q=q))), "--quiet"]) == 1
    cap = capsys.readouterr()
    assert "non-unit quaternion" in cap.err and cap.out == ""


def test_split_made_for_other_frames_is_an_error_as_in_every_other_command(tmp_path, capsys):
    from lsi_tools.core.checked import open_dataset, open_split
    from lsi_tools.core.errors import LsiError

    f = grid_frames(6, 1)
    root = io.write_dataset(tmp_path / "ds", f, minimal_manifest()).root
    ids = f.column("image_id").to_pylist()
    io.write_split(root, "alt", ids, ["train", "test"] * 3, {"params": {"mode": "hand"}}, frames=f)
    assert main(["validate", str(root), "--split", "alt"]) == 0
    capsys.readouterr()
    # The dataset's frames change under the split (one pose moved 1 m, as a new conversion might).
    t = np.stack(f.column("world_from_cam_t").to_numpy(zero_copy_only=False))
    t[0, 0] += 1.0
    moved = f.set_column(f.schema.get_field_index("world_from_cam_t"), "world_from_cam_t",
                         pa.array(list(t), type=f.schema.field("world_from_cam_t").type))
    pq.write_table(moved, root / io.FRAMES)
    try:
        open_split(open_dataset(root), "alt")
        raise AssertionError("open_split accepted a split made for other frames")
    except LsiError as e:
        assert "made for another frames.parquet" in str(e)
    assert main(["validate", str(root), "--split", "alt"]) == 1
    cap = capsys.readouterr()
    assert "splits/alt.parquet was made for another frames.parquet" in cap.out + cap.err
    assert "Traceback" not in cap.err
