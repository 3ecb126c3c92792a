"""Every integrity and split check of `lsi validate`, each with a dataset broken in exactly that way."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from frames_factory import grid_frames, minimal_manifest
from kit import jpeg_bytes, png_bytes

from lsi_tools.cli import main
from lsi_tools.core import io
from lsi_tools.validate import validate_dataset


def write_raw(tmp_path, frames: pa.Table, manifest: dict | None = None, images_mode: str = "none"):
    """A dataset folder written by hand, past the writer's validation (as a foreign tool might)."""
    root = tmp_path / "ds"
    good = io.write_dataset(root, grid_frames(1, 1), minimal_manifest())
    m = dict(good.manifest, images={"mode": images_mode, "count": 0}, **(manifest or {}))
    (root / io.MANIFEST).write_text(json.dumps(m))
    pq.write_table(frames, root / io.FRAMES)
    return root


def codes(root, split=None) -> dict[str, str]:
    return {f.code: f.level for f in validate_dataset(root, split=split).findings}


def set_col(t: pa.Table, name: str, values, typ=None) -> pa.Table:
    i = t.schema.get_field_index(name)
    return t.set_column(i, t.schema.field(i), pa.array(values, typ or t.schema.field(i).type))


def with_images(tmp_path, files: dict[str, bytes], size=(64, 48), **cols):
    n = len(files)
    f = grid_frames(n, 1)
    f = set_col(f, "image_path", list(files))
    f = set_col(f, "width", [size[0]] * n)
    f = set_col(f, "height", [size[1]] * n)
    for k, v in cols.items():
        f = set_col(f, k, v)
    root = write_raw(tmp_path, f, images_mode="copy")
    for rel, data in files.items():
        if not rel.startswith(".."):
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
            (root / rel).write_bytes(data)
    return root


# --------------------------------------------------------------------------- frames and manifest
@pytest.mark.parametrize("col", ["image_id", "world_from_cam_q"])
def test_missing_column(tmp_path, col):
    f = grid_frames(2, 1)
    root = write_raw(tmp_path, f.drop_columns([col]))
    assert codes(root)["missing-column"] == "error"


def test_null_in_required_column(tmp_path):
    f = grid_frames(2, 1)
    i = f.schema.get_field_index("camera_id")
    f = f.set_column(i, pa.field("camera_id", pa.string()), pa.array(["cam0", None]))
    assert codes(write_raw(tmp_path, f))["null-in-required"] == "error"


def test_non_canonical_quaternion(tmp_path):
    q = np.array([[1.0, 0, 0, 0], [-1.0, 0, 0, 0]])
    assert codes(write_raw(tmp_path, grid_frames(2, 1, q=q)))["non-canonical-quaternion"] == "error"


@pytest.mark.parametrize("col, values", [("lat", [48.1, 91.0]), ("lon", [11.5, -180.5])])
def test_geo_out_of_range(tmp_path, col, values):
    f = set_col(grid_frames(2, 1), col, values)
    assert codes(write_raw(tmp_path, f))[f"bad-{col}"] == "error"


@pytest.mark.parametrize("col", ["width", "height"])
def test_non_positive_image_size(tmp_path, col):
    f = set_col(grid_frames(2, 1), col, [640, 0])
    assert codes(write_raw(tmp_path, f))[f"bad-{col}"] == "error"


def test_manifest_key_missing_and_wrong_version(tmp_path):
    root = write_raw(tmp_path, grid_frames(2, 1), {"schema_version": "9.0"})
    m = json.loads((root / io.MANIFEST).read_text())
    del m["licence"]
    (root / io.MANIFEST).write_text(json.dumps(m))
    found = validate_dataset(root).findings
    assert {f.code for f in found} >= {"manifest-key", "schema-version"}
    assert any("'licence'" in f.message for f in found)


def test_unknown_column_is_a_warning(tmp_path):
    f = grid_frames(2, 1).append_column("colour", pa.array(["r", "g"]))
    root = write_raw(tmp_path, f)
    assert codes(root)["unknown-column"] == "warning"
    assert main(["validate", str(root)]) == 0


# --------------------------------------------------------------------------- images
def test_good_images_pass(tmp_path):
    root = with_images(tmp_path, {"images/a.png": png_bytes(64, 48), "images/b.jpg": jpeg_bytes(64, 48)})
    assert not validate_dataset(root).errors


def test_claimed_images_without_paths(tmp_path):
    assert codes(write_raw(tmp_path, grid_frames(2, 1), images_mode="copy"))["images-missing"] == "error"


def test_unreadable_image(tmp_path, capsys):
    root = with_images(tmp_path, {"images/a.png": png_bytes(64, 48), "images/b.jpg": b"\xff\xd8\xff\xd9"})
    assert main(["validate", str(root)]) == 1
    e = capsys.readouterr().err
    assert "image header unreadable" in e and "row 1 image_id 's1/00001-cam0' (images/b.jpg" in e


def test_text_file_as_image(tmp_path):
    assert codes(with_images(tmp_path, {"images/a.png": b"not an image at all"}))["unreadable-image"] == "error"


def test_image_size_differs_from_table(tmp_path, capsys):
    root = with_images(tmp_path, {"images/a.png": png_bytes(64, 48), "images/b.png": png_bytes(48, 64)})
    assert main(["validate", str(root)]) == 1
    assert "images/b.png is 48x64, frames.parquet says 64x48" in capsys.readouterr().err


def test_image_path_outside_folder(tmp_path):
    (tmp_path / "secret.png").write_bytes(png_bytes(64, 48))
    root = with_images(tmp_path, {"images/a.png": png_bytes(64, 48), "../secret.png": b""})
    assert codes(root)["image-path-outside"] == "error"


# --------------------------------------------------------------------------- intrinsics and rig cameras
def intrinsics(tmp_path, model, params, size=(640, 480), n=2):
    f = grid_frames(n, 1)
    f = set_col(f, "camera_model", [model] * n)
    f = set_col(f, "params", [params] * n)
    f = set_col(f, "width", [size[0]] * n)
    f = set_col(f, "height", [size[1]] * n)
    return write_raw(tmp_path, f)


def test_good_intrinsics_pass(tmp_path):
    assert not validate_dataset(intrinsics(tmp_path, "PINHOLE", [500.0, 500.0, 320.0, 240.0])).errors


@pytest.mark.parametrize("model, params, code", [
    ("PINHOLE", [500.0, 320.0, 240.0], "params-count"),             # PINHOLE is fx, fy, cx, cy
    ("SIMPLE_RADIAL", [0.0, 320.0, 240.0, 0.01], "bad-focal"),
    ("OPENCV", [500.0, 500.0, 320.0, float("nan"), 0, 0, 0, 0], "bad-focal"),
    ("SIMPLE_PINHOLE", [500.0, 700.0, 240.0], "principal-point-outside"),  # cx 700 > width 640
    ("PINHOLE", [500.0, 500.0, 320.0, -1.0], "principal-point-outside"),
    ("PINHOL", [500.0, 500.0, 320.0, 240.0], "unknown-camera-model"),
])
def test_bad_intrinsics(tmp_path, model, params, code):
    assert codes(intrinsics(tmp_path, model, params))[code] == "error"


def test_params_without_model(tmp_path):
    f = set_col(grid_frames(2, 1), "params", [[500.0, 320.0, 240.0], None])
    found = {x.code: x for x in validate_dataset(write_raw(tmp_path, f)).findings}
    assert found["unknown-camera-model"].rows == (0,)


def test_camera_size_differs_within_a_sequence(tmp_path, capsys):
    f = grid_frames(3, 1)
    f = set_col(f, "camera_model", ["PINHOLE"] * 3)
    f = set_col(f, "params", [[500.0, 500.0, 320.0, 240.0]] * 3)
    f = set_col(f, "width", [640, 640, 641])
    f = set_col(f, "height", [480] * 3)
    root = write_raw(tmp_path, f)
    assert main(["validate", str(root)]) == 1
    assert "camera 'cam0' of sequence 's1' has 2 different model or image size" in capsys.readouterr().err


def test_camera_params_vary_is_a_warning(tmp_path):
    f = grid_frames(2, 1)
    f = set_col(f, "camera_model", ["PINHOLE"] * 2)
    f = set_col(f, "params", [[500.0, 500.0, 320.0, 240.0], [510.0, 510.0, 320.0, 240.0]])
    f = set_col(f, "width", [640] * 2)
    f = set_col(f, "height", [480] * 2)
    root = write_raw(tmp_path, f)
    assert codes(root)["camera-params-vary"] == "warning"
    assert main(["validate", str(root)]) == 0
    # a source that declares per-image intrinsics (Cambridge's NVM focals) is not warned about it
    root = write_raw(tmp_path / "per-image", f, manifest={"intrinsics": {"per_image": True}})
    assert "camera-params-vary" not in codes(root)


def test_depth_files_checked(tmp_path):
    n = 3
    f = set_col(grid_frames(n, 1), "depth_path", ["depth/a.png", "depth/missing.png", "../outside.png"])
    root = write_raw(tmp_path, f)
    (root / "depth").mkdir()
    (root / "depth" / "a.png").write_bytes(png_bytes(64, 48))
    c = codes(root)
    assert c["missing-depth"] == "error" and c["depth-path-outside"] == "error"
    (root / "depth" / "missing.png").write_bytes(b"text, not a png")
    assert codes(root)["unreadable-depth"] == "error"


# --------------------------------------------------------------------------- splits
def split_ds(tmp_path, n_loc=4, cams=2, ceiling_cam=None):
    f = grid_frames(n_loc, cams)
    if ceiling_cam is not None:
        f = set_col(f, "is_ceiling", [c == f"cam{ceiling_cam}" for c in f.column("camera_id").to_pylist()])
    return io.write_dataset(tmp_path / "ds", f, minimal_manifest()).root, f


def raw_split(root, name, ids, labels, info=None):
    t = pa.table({"image_id": pa.array(ids, pa.string()), "split": pa.array(labels, pa.string())})
    t = t.replace_schema_metadata({"lsi_split": json.dumps({"name": name, **(info or {})})})
    (root / io.SPLITS).mkdir(exist_ok=True)
    pq.write_table(t, io.split_path(root, name))


def test_good_split_passes(tmp_path):
    root, f = split_ds(tmp_path)
    ids = f.column("image_id").to_pylist()
    raw_split(root, "s", ids, ["train"] * 4 + ["test"] * 2 + ["train"] * 2)
    assert not validate_dataset(root, split="s").errors


def test_split_names_unknown_image(tmp_path):
    root, f = split_ds(tmp_path)
    ids = f.column("image_id").to_pylist()
    raw_split(root, "s", [*ids, "s1/99999-cam0"], ["train"] * 6 + ["test"] * 3)
    assert codes(root, "s")["split-table"] == "error"


def test_location_in_two_splits(tmp_path, capsys):
    root, f = split_ds(tmp_path)
    ids = f.column("image_id").to_pylist()
    # Location 00002: cam0 in train, cam1 in test.
    raw_split(root, "s", ids, ["train"] * 5 + ["test"] * 3)
    assert main(["validate", str(root), "--split", "s"]) == 1
    assert "1 location(s) have images in more than one split: s1/00002" in capsys.readouterr().err


@pytest.mark.parametrize("only", ["train", "test"])
def test_split_without_train_or_test(tmp_path, only):
    root, f = split_ds(tmp_path)
    raw_split(root, "s", f.column("image_id").to_pylist(), [only] * 8)
    c = codes(root, "s")
    other = "test" if only == "train" else "train"
    assert c[f"no-{other}"] == "error" and c["leakage-skipped"] == "info"


def test_min_gap_promise_broken(tmp_path):
    root, f = split_ds(tmp_path)
    raw_split(root, "s", f.column("image_id").to_pylist(), ["train"] * 6 + ["test"] * 2,
              {"params": {"mode": "spatial", "min_gap_m": 2.0}})
    found = {x.code: x for x in validate_dataset(root, split="s").findings}
    assert found["min-gap-violated"].level == "error" and "1.000 m" in found["min-gap-violated"].message


def test_ceiling_in_split_and_missing_images_are_warnings(tmp_path):
    root, f = split_ds(tmp_path, n_loc=4, cams=2, ceiling_cam=1)
    ids = f.column("image_id").to_pylist()
    # All ceiling images kept; location 00003's cam0 left out.
    raw_split(root, "s", ids[:6] + ids[7:], ["train"] * 4 + ["test"] * 3)
    c = codes(root, "s")
    assert c["ceiling-in-split"] == "warning" and c["not-in-split"] == "warning"


def test_ceiling_excluded_is_reported(tmp_path):
    root, f = split_ds(tmp_path, n_loc=4, cams=2, ceiling_cam=1)
    ids = f.column("image_id").to_pylist()
    raw_split(root, "s", ids[0::2], ["train", "train", "test", "train"])
    c = codes(root, "s")
    assert c["ceiling-excluded"] == "info" and "not-in-split" not in c


def test_unknown_split_name_is_one_line(tmp_path, capsys):
    root, _ = split_ds(tmp_path)
    assert main(["validate", str(root), "--split", "nope"]) == 1
    e = capsys.readouterr().err
    assert e.count("\n") == 1 and "no split named 'nope'" in e


def test_split_with_broken_poses_reports_errors_not_a_crash(tmp_path, capsys):
    root, f = split_ds(tmp_path)
    io.write_split(root, "s", f.column("image_id").to_pylist(), ["train", "test"] * 4, {})
    t = np.zeros((8, 3))
    t[3, 0] = np.nan
    pq.write_table(set_col(f, "world_from_cam_t", t.tolist()), root / io.FRAMES)
    assert main(["validate", str(root), "--split", "s"]) == 1
    e = capsys.readouterr().err
    assert "NaN or infinite" in e and "not assessed" in e and "Traceback" not in e
