"""Hostile Parquet footers and JSON metadata in a dataset folder: refused at the file, one line, < 1 GB.

Each case starts from a real dataset written by lsi and edits the footer (``test_parquet_thrift``), so the data
pages are genuine and only the claims lie; the commands run in a child process under a memory ceiling.
"""

from __future__ import annotations

import json
import shutil
import struct

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from frames_factory import grid_frames, minimal_manifest
from hostile_kit import assert_one_line, run_cli
from test_parquet_thrift import column_meta, read_footer, row_groups, set_field, write_footer

from lsi_tools.core import io


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    root = tmp_path_factory.mktemp("clean") / "ds"
    ds = io.write_dataset(root, grid_frames(240, 2), minimal_manifest())  # 480 rows
    ids = ds.frames.column("image_id").to_pylist()
    io.write_split(root, "s", ids, ["train", "test"] * 240, {}, frames=ds.frames)
    return root


def _copy(clean, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(clean, root)
    return root


def _col0(meta):
    return column_meta(row_groups(meta)[0], 0)


EDITS = {  # what the footer claims -> words the refusal must hold
    "10^12 rows": (lambda m: (set_field(m, [3], 10**12), set_field(row_groups(m)[0], [3], 10**12)), "at most"),
    "rows past the file": (lambda m: (set_field(m, [3], 10**8), set_field(row_groups(m)[0], [3], 10**8)),
                           "byte(s) of file per row"),
    "row groups adding up to more": (lambda m: set_field(row_groups(m)[0], [3], 10**9), "row groups adding up"),
    "row groups adding up to less": (lambda m: set_field(m, [3], 7), "row groups adding up"),
    "negative rows": (lambda m: set_field(m, [3], -5), "at most"),
    "chunk expanding 10^6 times": (lambda m: set_field(_col0(m), [6], 1 << 40), "expanding at most"),
    "negative chunk size": (lambda m: set_field(_col0(m), [7], -1), "sizes >= 0"),
    "chunk bigger than the file": (lambda m: set_field(_col0(m), [7], 1 << 40), "inside the file"),
}


@pytest.mark.parametrize("case", list(EDITS))
@pytest.mark.parametrize("verb", ["validate", "split"])
def test_lying_frames_footer_is_refused_before_reading(clean, tmp_path, case, verb):
    root = _copy(clean, tmp_path)
    meta = read_footer(root / "frames.parquet")
    edit, words = EDITS[case]
    edit(meta)
    write_footer(root / "frames.parquet", meta)
    args = [verb, root] + (["--name", "x", "--mode", "random"] if verb == "split" else [])
    res = run_cli(*args, timeout=60)
    assert_one_line(res, "frames.parquet", "a Parquet file with", words)
    assert res.peak_mb < 1024
    assert not (root / "splits" / "x.parquet").exists()


def test_footer_longer_than_the_file(clean, tmp_path):
    root = _copy(clean, tmp_path)
    data = bytearray((root / "frames.parquet").read_bytes())
    data[-8:-4] = struct.pack("<I", len(data) * 3)
    (root / "frames.parquet").write_bytes(bytes(data))
    assert_one_line(run_cli("validate", root, timeout=60), "frames.parquet", "its footer inside it")


def test_codec_pyarrow_cannot_read_is_one_line(clean, tmp_path):
    root = _copy(clean, tmp_path)
    meta = read_footer(root / "frames.parquet")
    set_field(_col0(meta), [4], 3)  # LZO: Arrow raises ArrowNotImplementedError
    write_footer(root / "frames.parquet", meta)
    assert_one_line(run_cli("validate", root, timeout=60), "frames.parquet", "a Parquet file")


def test_constant_rows_in_a_few_kb_are_refused_by_size(clean, tmp_path):
    """Real data, no lie: 2x10^6 rows of constant dictionary columns in a few KB (a 2x10^8-row bomb of 21 MB,
    scaled down); every command that reads the dataset refuses it from the footer."""
    root = _copy(clean, tmp_path)
    n = 2_000_000
    zeros = pa.array(np.zeros(n, np.int32))
    cols = {c: pa.DictionaryArray.from_arrays(zeros, pa.array(["x" * 50])) for c in ("image_id", "scene")}
    pq.write_table(pa.table(cols), root / "frames.parquet", compression="zstd")
    assert (root / "frames.parquet").stat().st_size < n
    for args in (["validate", root], ["split", root, "--name", "x", "--mode", "random"],
                 ["export", root, "--format", "tum", tmp_path / "e"]):
        res = run_cli(*args, timeout=60)
        assert_one_line(res, "frames.parquet", "byte(s) of file per row", "LSI_LIMIT_BYTES_PER_ROW")
        assert res.peak_mb < 1024


def test_default_row_limit(clean, tmp_path):
    root = _copy(clean, tmp_path)
    meta = read_footer(root / "frames.parquet")
    set_field(meta, [3], 200_000_001)
    set_field(row_groups(meta)[0], [3], 200_000_001)
    write_footer(root / "frames.parquet", meta)
    res = run_cli("validate", root, timeout=60, env={"LSI_LIMIT_BYTES_PER_ROW": "1"})
    assert_one_line(res, "frames.parquet", "at most 200,000,000 rows", "LSI_LIMIT_ROWS")


def test_row_limit_can_be_lowered(clean, tmp_path):
    assert_one_line(run_cli("validate", clean, env={"LSI_LIMIT_ROWS": "100"}), "at most 100 rows")


def test_thousands_of_columns(clean, tmp_path):
    root = _copy(clean, tmp_path)
    pq.write_table(pa.table({f"c{i}": [1.0] for i in range(2000)}), root / "frames.parquet")
    assert_one_line(run_cli("validate", root, timeout=60), "frames.parquet", "at most 1024 columns")


def test_deep_nesting(clean, tmp_path):
    root = _copy(clean, tmp_path)
    t = pa.float64()
    for _ in range(20):
        t = pa.list_(t)
    pq.write_table(pa.table({"image_id": ["a"], "deep": pa.array([None], t)}), root / "frames.parquet")
    assert_one_line(run_cli("validate", root, timeout=60), "frames.parquet", "nested at most")


def test_split_with_far_more_rows_than_frames(clean, tmp_path):
    root = _copy(clean, tmp_path)
    path = root / "splits" / "s.parquet"
    meta = read_footer(path)
    set_field(meta, [3], 10**6)
    set_field(row_groups(meta)[0], [3], 10**6)
    write_footer(path, meta)
    for args in (["validate", root, "--split", "s"], ["export", root, "--format", "tum", tmp_path / "e",
                                                      "--split", "s"]):
        res = run_cli(*args, timeout=60)
        assert_one_line(res, "splits/s.parquet", "twice frames.parquet's 480")
        assert res.peak_mb < 1024


@pytest.mark.parametrize("doc", ["[" * 100_000 + "]" * 100_000, '{"n": ' + "9" * 100_000 + "}"])
def test_manifest_depth_and_digits(clean, tmp_path, doc):
    root = _copy(clean, tmp_path)
    (root / "dataset.json").write_text(doc)
    for args in (["validate", root], ["split", root, "--name", "x", "--mode", "random"]):
        res = run_cli(*args, timeout=60)
        assert_one_line(res, "dataset.json")
        assert res.peak_mb < 1024


def test_manifest_nested_past_the_depth_limit(clean, tmp_path):
    root = _copy(clean, tmp_path)
    m = json.loads((root / "dataset.json").read_text())
    m["notes"] = [[[[[[[[[[["x"]]]]]]]]]]]
    (root / "dataset.json").write_text(json.dumps(m))
    res = run_cli("validate", root, env={"LSI_LIMIT_DEPTH": "8"})
    assert_one_line(res, "dataset.json", "nested at most 8")


def test_split_metadata_nested_too_deep(clean, tmp_path):
    root = _copy(clean, tmp_path)
    path = root / "splits" / "s.parquet"
    t = pq.read_table(path)
    pq.write_table(t.replace_schema_metadata({"lsi_split": "[" * 100_000 + "]" * 100_000}), path)
    res = run_cli("validate", root, "--split", "s")
    assert_one_line(res, "splits/s.parquet:metadata lsi_split", "nested at most")


def test_split_name_leaves_room_for_the_control_suffix(clean, tmp_path):
    root = _copy(clean, tmp_path)
    res = run_cli("split", root, "--name", "n" * 195, "--mode", "random")
    assert res.code == 2 and "at most 192 bytes" in res.err and "Traceback" not in res.err, res.err
    assert not list((root / "splits").glob("n*"))
    assert run_cli("split", root, "--name", "n" * 192, "--mode", "random").code == 0
