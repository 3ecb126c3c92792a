"""The CLI contract under careless use: destinations that overlap inputs, bad option values, broken dataset
files, OS errors. Every case: the exit code, one clear line, no traceback, inputs byte-identical after."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from frames_factory import grid_frames, minimal_manifest
from kit import assert_refused, lsi, snapshot
from navvis_fakes import tiny_release

from lsi_tools.core import io


@pytest.fixture
def release(tmp_path):
    return tiny_release(tmp_path / "src")


@pytest.fixture
def dataset(tmp_path):
    ds = io.write_dataset(tmp_path / "ds", grid_frames(6, 2), minimal_manifest())
    assert lsi("split", ds.root, "--name", "r", "--mode", "random", "--test-fraction", "0.34").code == 0
    return ds.root


# ----------------------------------------------------------------------------------------------- overlap
@pytest.mark.parametrize("where", ["same", "parent", "inside"])
def test_convert_never_writes_over_or_around_its_source(release, where):
    out = {"same": release, "parent": release.parent, "inside": release / "out"}[where]
    before = snapshot(release.parent)
    res = lsi("convert", "navvis-indoor", release, out, "--images", "none", "--overwrite")
    assert_refused(res, "nothing was written, nothing deleted")
    assert snapshot(release.parent) == before


def test_rig_out_may_not_be_the_folder_holding_its_inputs(tmp_path):
    from rig_fakes import camera, two_sample_capture

    paths = two_sample_capture(tmp_path / "cap", [camera("cam0")], [(0.5, "cam0", "a.png")])
    before = snapshot(tmp_path / "cap")
    res = lsi("convert", "rig", "--rig", paths["rig"], "--trajectory", paths["trajectory"], "--images",
              paths["images"], tmp_path / "cap", "--overwrite")
    assert_refused(res, "contains the input")
    assert snapshot(tmp_path / "cap") == before


@pytest.mark.parametrize("dest", ["root", "parent"])
def test_export_never_replaces_the_dataset(dataset, dest):
    target = dataset if dest == "root" else dataset.parent
    before = snapshot(dataset)
    assert_refused(lsi("export", dataset, "--format", "posenet", target, "--overwrite"), "nothing deleted")
    assert snapshot(dataset) == before


@pytest.mark.parametrize("flag, name", [("--json", "frames.parquet"), ("--html", "dataset.json"),
                                        ("--json", "splits/r.parquet")])
def test_validate_reports_never_replace_dataset_files(dataset, flag, name):
    before = snapshot(dataset)
    assert_refused(lsi("validate", dataset, flag, dataset / name, "--overwrite"), "the input")
    assert snapshot(dataset) == before


def test_a_report_inside_the_dataset_folder_is_fine(dataset):
    assert lsi("validate", dataset, "--json", dataset / "report.json").code == 0
    assert json.loads((dataset / "report.json").read_text())["ok"] is True


# ----------------------------------------------------------------------------------------------- options
@pytest.mark.parametrize("args, option", [
    (["split", "{ds}", "--name", "x", "--mode", "random", "--seed", "-1"], "--seed"),
    (["split", "{ds}", "--name", "x", "--mode", "spatial", "--region-size", "0"], "--region-size"),
    (["split", "{ds}", "--name", "x", "--mode", "spatial", "--min-gap", "nan"], "--min-gap"),
    (["split", "{ds}", "--name", "x", "--mode", "random", "--test-fraction", "1"], "--test-fraction"),
    (["split", "{ds}", "--name", "x" * 300, "--mode", "random"], "--name"),
    (["split", "{ds}", "--name", "", "--mode", "random"], "--name"),
    (["validate", "{ds}", "--split", "../r"], "--split"),
    (["convert", "navvis-indoor", "{ds}", "{tmp}/o", "--ceiling-elevation", "nan"], "--ceiling-elevation"),
    (["convert", "navvis-indoor", "{ds}", "{tmp}/o", "--scene", ""], "--scene"),
    (["convert", "rig", "--rig", "a", "--trajectory", "b", "--images", "c", "{tmp}/o", "--max-gap-ms", "inf"],
     "--max-gap-ms"),
    (["convert", "rig", "--rig", "a", "--trajectory", "b", "--images", "c", "{tmp}/o", "--sequence", "../../e"],
     "--sequence"),
    (["prepare", "{ds}", "--size", "100000"], "--size"),
    (["train", "{ds}", "--split", "r", "--batch-size", "0"], "--batch-size"),
    (["train", "{ds}", "--split", "r", "--lr", "nan"], "--lr"),
    (["synth", "{tmp}/s", "--locations", "0"], "--locations"),
    (["synth", "{tmp}/s", "--image-size", "0x0"], "--image-size"),
    (["synth", "{tmp}/s", "--image-size", "24x32"], "--image-size"),
    (["demo", "{tmp}/d", "--locations", "2", "--no-train"], "--locations"),
    (["split", "{ds}", "--name=-x", "--mode", "random"], "--name"),
    (["convert", "rig", "--rig", "a", "--trajectory", "b", "--images", "c", "{tmp}/o", "--shot-tolerance-ms", "-1"],
     "--shot-tolerance-ms"),
    # an empty path would silently mean the current folder (found by the red-team campaign: it was exit 1,
    # "OUT lies inside the input .")
    (["convert", "rig", "--rig", "", "--trajectory", "b", "--images", "c", "{tmp}/o"], "--rig"),
    (["convert", "rig", "--rig", "a", "--trajectory", "b", "--images", "c", "{tmp}/o", "--georef", ""], "--georef"),
    (["convert", "csv", "", "{tmp}/o", "--rotation", "world_from_cam"], "SRC"),
    (["convert", "4seasons", "{tmp}", "{tmp}/o", "--calibration", ""], "--calibration"),
    (["validate", "{ds}", "--json", ""], "--json"),
    (["validate", "{ds}", "--html", ""], "--html"),
])
def test_bad_option_values_exit_2_naming_the_option(dataset, tmp_path, args, option):
    before = snapshot(tmp_path)
    res = lsi(*[a.format(ds=dataset, tmp=tmp_path) for a in args])
    assert_refused(res, option, code=2)
    assert snapshot(tmp_path) == before


def test_options_a_source_cannot_use_are_refused_not_ignored(release, tmp_path):
    from rig_fakes import camera, two_sample_capture

    assert_refused(lsi("convert", "navvis-indoor", release, tmp_path / "o", "--ceiling-camera", "cam9"),
                   "--ceiling-camera cam9", code=2)
    paths = two_sample_capture(tmp_path / "cap", [camera("cam0")], [(0.5, "cam0", "a.png")])
    res = lsi("convert", "rig", "--rig", paths["rig"], "--trajectory", paths["trajectory"], "--images",
              paths["images"], tmp_path / "r", "--device", "x")
    assert_refused(res, "--device", code=2)


def test_format_names_are_case_insensitive_with_a_suggestion(release, tmp_path):
    assert lsi("convert", "NavVis-Indoor", release, tmp_path / "o", "-q").code == 0
    res = lsi("convert", "navis-indoor", release, tmp_path / "p")
    assert res.code == 2 and "did you mean 'navvis-indoor'" in res.err
    res = lsi("valdiate", tmp_path / "o")
    assert res.code == 2 and "did you mean 'validate'" in res.err


# ----------------------------------------------------------------------------------------------- broken datasets
def _break(root: Path, how: str) -> None:
    t = pq.read_table(root / "frames.parquet")
    if how == "missing-column":
        pq.write_table(t.drop_columns(["camera_id"]), root / "frames.parquet")
    elif how in ("nan-quaternion", "non-unit", "zero-quaternion"):
        q = np.tile([1.0, 0, 0, 0], (t.num_rows, 1))
        q[1] = {"nan-quaternion": [np.nan, 0, 0, 0], "non-unit": [2.0, 0, 0, 0], "zero-quaternion": [0.0] * 4}[how]
        i = t.schema.get_field_index("world_from_cam_q")
        col = pa.FixedSizeListArray.from_arrays(pa.array(q.ravel()), 4)
        pq.write_table(t.set_column(i, t.schema.field(i), col), root / "frames.parquet")
    elif how == "duplicate-id":
        i = t.schema.get_field_index("image_id")
        ids = t.column("image_id").to_pylist()
        ids[1] = ids[0]
        pq.write_table(t.set_column(i, t.schema.field(i), pa.array(ids)), root / "frames.parquet")
    elif how in ("unsafe-sequence", "nul-camera", "odd-source-split"):
        col, val = {"unsafe-sequence": ("sequence", "../../evil"), "nul-camera": ("camera_id", "c\x00m"),
                    "odd-source-split": ("source_split", "banana")}[how]
        i = t.schema.get_field_index(col)
        pq.write_table(t.set_column(i, t.schema.field(i), pa.array([val] * t.num_rows)), root / "frames.parquet")
    elif how == "bad-turns":
        i = t.schema.get_field_index("upright_quarter_turns")
        turns = t.column(i).to_pylist()
        turns[0] = 7
        pq.write_table(t.set_column(i, t.schema.field(i), pa.array(turns, pa.int8())), root / "frames.parquet")
    elif how == "no-rows":
        pq.write_table(t.slice(0, 0), root / "frames.parquet")
    elif how == "manifest-list":
        (root / "dataset.json").write_text("[]")
    elif how == "manifest-wrong-types":
        m = json.loads((root / "dataset.json").read_text())
        m["source"] = "somewhere"
        (root / "dataset.json").write_text(json.dumps(m))


@pytest.mark.parametrize("how, text", [
    ("missing-column", "column 'camera_id' is missing"), ("nan-quaternion", "NaN or infinite pose"),
    ("non-unit", "non-unit quaternion"), ("zero-quaternion", "non-unit quaternion"),
    ("duplicate-id", "duplicate image_id"), ("manifest-list", "JSON object"),
    ("manifest-wrong-types", "'source' should be object"), ("unsafe-sequence", "sequence that is not a safe name"),
    ("nul-camera", "camera_id that is not a safe name"), ("odd-source-split", "source_split other than"),
    ("no-rows", "no frames"), ("bad-turns", "upright_quarter_turns outside 0..3"),
])
@pytest.mark.parametrize("command", ["split", "export", "prepare", "train"])
def test_commands_refuse_a_broken_dataset_before_any_work(dataset, tmp_path, how, text, command):
    _break(dataset, how)
    before = snapshot(tmp_path)
    args = {"split": ["split", dataset, "--name", "new", "--mode", "random"],
            "export": ["export", dataset, "--format", "tum", tmp_path / "exp", "--split", "r"],
            "prepare": ["prepare", dataset], "train": ["train", dataset, "--split", "r", "--epochs", "1"]}[command]
    res = lsi(*args)
    assert res.code == 1 and text in res.err and "Traceback" not in res.err, res.err
    assert snapshot(tmp_path) == before


def test_a_foreign_split_file_is_an_error_not_a_crash(dataset):
    pq.write_table(pa.table({"a": [1, 2]}), dataset / "splits" / "f.parquet")
    res = lsi("validate", dataset, "--split", "f")
    assert res.code == 1 and "split table" in res.err and "Traceback" not in res.err, res.err
    res = lsi("train", dataset, "--split", "f", "--epochs", "1")
    assert_refused(res, "f.parquet", "split table")


def test_a_split_made_for_other_frames_is_refused(dataset):
    t = pq.read_table(dataset / "frames.parquet")
    pq.write_table(t, dataset / "frames.parquet", compression="snappy")  # same rows, other bytes
    assert_refused(lsi("train", dataset, "--split", "r", "--epochs", "1"), "made for another frames.parquet")


# ----------------------------------------------------------------------------------------------- OS errors
def test_json_report_that_is_a_folder(dataset, tmp_path):
    (tmp_path / "rep").mkdir()
    res = lsi("validate", dataset, "--json", tmp_path / "rep", "--overwrite", "-q")
    assert_refused(res, f"{tmp_path / 'rep'}: is a folder")


def test_splits_that_is_a_file(tmp_path):
    ds = io.write_dataset(tmp_path / "ds", grid_frames(6, 2), minimal_manifest())
    (ds.root / "splits").write_text("not a folder")
    assert_refused(lsi("split", ds.root, "--name", "a", "--mode", "random"), "splits")


def test_disk_full_leaves_nothing_behind(tmp_path):
    mnt = tmp_path / "small"
    mnt.mkdir()
    if shutil.which("mount") is None or subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot mount a small tmpfs here (needs root and mount rights)")
    try:
        src = tmp_path / "src" / "p.csv"
        src.parent.mkdir()
        rows = [f"s/{i}.png,1,0,0,0,{i * 0.37!r},{i * 1.3!r},{i * 0.1!r}" for i in range(20_000)]
        src.write_text("image,qw,qx,qy,qz,cx,cy,cz\n" + "\n".join(rows) + "\n")
        res = lsi("convert", "csv", src, mnt / "out", "--rotation", "world_from_cam")
        assert_refused(res, "No space left")
        assert [p.name for p in mnt.iterdir()] == []
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)


@pytest.mark.parametrize("extra, text", [({"width": 10**20}, "'width': pixels in 1.."),
                                         ({"height": 0}, "'height': pixels in 1..")])
def test_rig_image_sizes_out_of_range_are_refused_at_their_line(tmp_path, extra, text):
    from rig_fakes import camera, two_sample_capture

    paths = two_sample_capture(tmp_path / "cap", [camera("cam0", **extra)], [(0.5, "cam0", "a.png")])
    res = lsi("convert", "rig", "--rig", paths["rig"], "--trajectory", paths["trajectory"], "--images",
              paths["images"], tmp_path / "out", "--max-gap-ms", "5000")
    assert_refused(res, "rig.yaml:", text)


def test_a_kalibr_camera_without_a_body_is_refused(tmp_path):
    from rig_fakes import two_sample_capture

    paths = two_sample_capture(tmp_path / "cap", [], [(0.5, "cam0", "a.png")])
    (tmp_path / "cap" / "camchain.yaml").write_text("cam0:\n  camera_model: pinhole\ncam1:\n")
    res = lsi("convert", "rig", "--rig", tmp_path / "cap" / "camchain.yaml", "--trajectory", paths["trajectory"],
              "--images", paths["images"], tmp_path / "out")
    assert res.code == 1 and "camchain.yaml" in res.err and "Traceback" not in res.err, res.err


def test_writers_never_reach_into_the_source_a_dataset_links_to(release, tmp_path):
    from kit import write_jpeg

    write_jpeg(release / "images" / "2020-01-01_10.00.00" / "00000-cam0.jpg", 32, 24)
    ds = tmp_path / "ds"
    assert lsi("convert", "navvis-indoor", release, ds, "-q").code == 0  # images linked into the release
    before = snapshot(release)
    assert_refused(lsi("export", ds, "--format", "tum", release, "--overwrite"), "DEST is the input")
    img = release / "images" / "2020-01-01_10.00.00" / "00000-cam0.jpg"
    assert_refused(lsi("validate", ds, "--json", img, "--overwrite", "-q"), "the input")
    assert snapshot(release) == before


def test_overwrite_replaces_only_what_lsi_wrote(release, tmp_path):
    mine = tmp_path / "mine"
    (mine / "sub").mkdir(parents=True)
    (mine / "notes.txt").write_text("keep me")
    before = snapshot(mine)
    assert_refused(lsi("convert", "navvis-indoor", release, mine, "--overwrite"), "was not written by lsi")
    assert snapshot(mine) == before
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    ds = io.write_dataset(tmp_path / "ds", grid_frames(6, 2), minimal_manifest()).root
    assert_refused(lsi("validate", ds, "--json", fifo, "--overwrite", "-q"), "not a regular file")


@pytest.mark.parametrize("args", [
    ["evaluate", "{ds}", "--split", "r", "--model", "{tmp}/m.pt", "--report", "{tmp}/r.json", "--html", "{tmp}/r.json"],
    ["evaluate", "{ds}", "--split", "r", "--model", "{tmp}/m.pt", "--json", "{tmp}/r.json", "--report", "{tmp}/r.json"],
    ["evaluate", "{ds}", "--split", "r", "--model", "{tmp}/m.pt", "--html", "{tmp}/r.html"],
    ["validate", "{ds}", "--json", "{tmp}/r.json", "--html", "{tmp}/r.json"],
    ["export", "{ds}", "--format", "tum", ""],
    ["convert", "csv", "{tmp}/p.csv", "", "--rotation", "world_from_cam"],
])
def test_outputs_that_collide_or_are_the_current_folder_exit_2(dataset, tmp_path, args):
    before = snapshot(tmp_path)
    res = lsi(*[a.format(ds=dataset, tmp=tmp_path) for a in args])
    assert res.code == 2 and "Traceback" not in res.err, res.err
    assert snapshot(tmp_path) == before


# ----------------------------------------------------------------------------------------------- red-team finds
def test_validate_of_an_infinite_centre_reports_it_without_crashing_in_the_map(dataset, tmp_path):
    t = pq.read_table(dataset / "frames.parquet")
    i = t.schema.get_field_index("world_from_cam_t")
    c = np.asarray(t.column(i).to_pylist(), float)
    c[2, 0] = np.inf
    col = pa.FixedSizeListArray.from_arrays(pa.array(c.ravel()), 3)
    pq.write_table(t.set_column(i, t.schema.field(i), col), dataset / "frames.parquet")
    for extra in (["--json", tmp_path / "r.json"], ["--html", tmp_path / "r.html"]):
        res = lsi("validate", dataset, *extra, "-q")  # the map drew a figure of height NaN: ValueError
        assert res.code == 1 and "NaN or infinite pose values" in res.err and "Traceback" not in res.err, res.err


def test_a_deeply_nested_manifest_is_refused_not_a_recursion_error(dataset, tmp_path):
    (dataset / "dataset.json").write_text("[" * 200_000 + "]" * 200_000)
    before = snapshot(dataset)
    assert_refused(lsi("export", dataset, "--format", "tum", tmp_path / "exp"), "dataset.json", "valid JSON")
    assert snapshot(dataset) == before and not (tmp_path / "exp").exists()


@pytest.mark.parametrize("where, found", [("nope", "no such folder"), ("model.nvm", "found a file")])
def test_nvm_images_folder_given_by_hand_must_be_a_folder(tmp_path, where, found):
    from kit import write_jpeg

    write_jpeg(tmp_path / "src" / "db" / "1.jpg", 64, 48)
    (tmp_path / "src" / "model.nvm").write_text("NVM_V3\n\n1\ndb/1.jpg 500 1 0 0 0 0 0 0 0 0\n0\n\n0\n")
    res = lsi("convert", "nvm", tmp_path / "src" / "model.nvm", tmp_path / "out", "--images", tmp_path / "src" / where)
    assert_refused(res, where, "the --images folder", found)
    assert not (tmp_path / "out").exists()


def _split_metadata(root: Path, edit) -> None:
    p = root / "splits" / "r.parquet"
    t = pq.read_table(p)
    info = json.loads(t.schema.metadata[b"lsi_split"])
    edit(info)
    pq.write_table(t.replace_schema_metadata({b"lsi_split": json.dumps(info).encode()}), p)


@pytest.mark.parametrize("edit, text", [
    (lambda m: m.update(dataset="somewhere"), "'dataset' should be an object, found str"),
    (lambda m: m.update(params=[1]), "'params' should be an object, found list"),
    (lambda m: m["params"].update(test_fraction=float("nan")), "params.test_fraction = nan is not a finite number"),
])
def test_split_metadata_of_the_wrong_shape_is_refused_not_a_crash(dataset, tmp_path, edit, text):
    _split_metadata(dataset, edit)
    before = snapshot(dataset)
    assert_refused(lsi("export", dataset, "--format", "tum", tmp_path / "exp", "--split", "r"), "r.parquet", text)
    res = lsi("validate", dataset, "--split", "r", "--json", tmp_path / "rep.json", "-q")
    assert res.code == 1 and text in res.err and "Traceback" not in res.err, res.err
    assert snapshot(dataset) == before and not (tmp_path / "exp").exists()


def test_a_split_of_no_rows_is_refused(dataset, tmp_path):
    p = dataset / "splits" / "r.parquet"
    t = pq.read_table(p)
    pq.write_table(t.slice(0, 0).replace_schema_metadata(t.schema.metadata), p)
    assert_refused(lsi("export", dataset, "--format", "posenet", tmp_path / "exp", "--split", "r"), "r.parquet",
                   "no rows")
    assert not (tmp_path / "exp").exists()


def test_split_on_a_full_disk_names_the_split_file(tmp_path):
    ds = io.write_dataset(tmp_path / "ds", grid_frames(6, 2), minimal_manifest()).root
    (ds / "splits").mkdir(exist_ok=True)
    if shutil.which("mount") is None or subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=4k", "tmpfs", str(ds / "splits")], capture_output=True).returncode:
        pytest.skip("cannot mount a small tmpfs here (needs root and mount rights)")
    try:
        res = lsi("split", ds, "--name", "big", "--mode", "random")
        if res.code == 0:
            pytest.skip("the split fitted in 4 KiB")
        assert_refused(res, str(ds / "splits" / "big.parquet"), "No space left")
        assert [p.name for p in (ds / "splits").iterdir()] == []
    finally:
        subprocess.run(["umount", str(ds / "splits")], capture_output=True)
