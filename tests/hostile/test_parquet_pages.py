"""Parquet pages that decode to far more than the file or its footer says: refused before decoding, one line, < 1 GB.

The footer's sizes are checked by ``core.footer``; these cases lie past it: a footer whose uncompressed sizes
the page headers contradict, page headers that contradict their bodies, a dictionary page of 70 MB in a
110 KB file, one long dictionary entry repeated on every row (10 GB from a few hundred KB), dictionary pages
the footer hides, pages running past their chunk. Each runs ``lsi`` in a child under the memory ceiling.
"""

from __future__ import annotations

import shutil
import struct

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from frames_factory import grid_frames, minimal_manifest
from hostile_kit import assert_one_line, run_cli, run_py
from test_parquet_thrift import _struct, _w_struct, column_meta, field, read_footer, row_groups, set_field, write_footer

from lsi_tools.core import io

VERBS = {
    "validate": lambda root, tmp: ["validate", root],
    "split": lambda root, tmp: ["split", root, "--name", "x", "--mode", "random"],
    "export": lambda root, tmp: ["export", root, "--format", "tum", tmp / "e"],
}
AGREE = "page headers agreeing with its footer"


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    root = tmp_path_factory.mktemp("clean") / "ds"
    io.write_dataset(root, grid_frames(240, 2), minimal_manifest())  # 480 rows
    return root


def _with_column(clean, tmp_path, name, values, **options):
    """A copy of the clean dataset whose frames.parquet has column ``name`` replaced by ``values`` (written by
    pyarrow with ``options``, the rest as lsi wrote it)."""
    root = tmp_path / "ds"
    shutil.copytree(clean, root)
    t = pq.read_table(root / "frames.parquet")
    t = t.set_column(t.schema.get_field_index(name), name, values)
    pq.write_table(t, root / "frames.parquet", compression="zstd", **options)
    return root


def _leaf(path, name):
    md = pq.ParquetFile(path).metadata
    return [md.schema.column(k).path for k in range(md.num_columns)].index(name)


def _run_all(root, tmp_path, *needles, env=None):
    for verb, args in VERBS.items():
        res = run_cli(*args(root, tmp_path), timeout=60, env=env)
        assert_one_line(res, "frames.parquet", *needles)
        assert res.peak_mb < 1024, (verb, res.peak_mb)
    assert not (root / "splits" / "x.parquet").exists() and not (tmp_path / "e").exists()


def _big_entries(n=480, size=100_000):
    """Distinct strings of ``size`` bytes, each on one row: a dictionary page of n*size bytes that zstd packs into
    a few KB."""
    return pa.array([f"{i:06d}" + "x" * size for i in range(n)])


def _edit_page_header(path, offset, fid, value):
    """Set field ``fid`` of the page header at ``offset`` to ``value`` (its encoding must keep its length, so
    every offset in the footer stays right)."""
    data = bytearray(path.read_bytes())
    head, end = _struct(bytes(data), offset)
    field(head, fid)[2] = value
    new = _w_struct(head)
    assert len(new) == end - offset, "the edit must keep the header's length"
    data[offset:end] = new
    path.write_bytes(bytes(data))
    return head


# --------------------------------------------------------------------------- footer against pages
def test_footer_claiming_less_than_the_pages(clean, tmp_path):
    """48 MB of dictionary in a few KB; the footer claims 300 bytes uncompressed (pyarrow never compares)."""
    root = _with_column(clean, tmp_path, "scene", _big_entries(), dictionary_pagesize_limit=1 << 30)
    path = root / "frames.parquet"
    assert path.stat().st_size < 100_000
    meta = read_footer(path)
    set_field(column_meta(row_groups(meta)[0], _leaf(path, "scene")), [6], 300)
    write_footer(path, meta)
    _run_all(root, tmp_path, AGREE, "in 300")


def test_footer_claiming_fewer_values_than_the_pages(clean, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(clean, root)
    path = root / "frames.parquet"
    meta = read_footer(path)
    set_field(column_meta(row_groups(meta)[0], _leaf(path, "world_from_cam_t.list.element")), [5], 3)
    write_footer(path, meta)
    assert_one_line(run_cli("validate", root, timeout=60), "frames.parquet", AGREE, "claims 3 values")


def test_footer_claiming_more_than_the_pages_is_harmless(clean, tmp_path):
    """A footer that overstates a chunk (within the footer's own limits) allocates nothing: the read goes on."""
    root = tmp_path / "ds"
    shutil.copytree(clean, root)
    path = root / "frames.parquet"
    meta = read_footer(path)
    cm = column_meta(row_groups(meta)[0], _leaf(path, "scene"))
    set_field(cm, [6], 10 << 20)
    write_footer(path, meta)
    res = run_cli("validate", root, timeout=60)
    assert res.code == 0 and "Traceback" not in res.err, res.err


# --------------------------------------------------------------------------- page headers against bodies
def _dictionary_header(path, name):
    md = pq.ParquetFile(path).metadata
    c = md.row_group(0).column(_leaf(path, name))
    assert c.has_dictionary_page
    return c.dictionary_page_offset


@pytest.mark.parametrize("claim", ["less", "more"])
def test_page_header_against_its_body(clean, tmp_path, claim):
    """A page whose body decompresses to more (or less) than its header says: pyarrow's decompressor, given a
    buffer of the header's size, refuses it (the sizes lsi checks are the header's: this is what makes them the
    real ones)."""
    root = _with_column(clean, tmp_path, "scene", _big_entries(), dictionary_pagesize_limit=1 << 30)
    path = root / "frames.parquet"
    at = _dictionary_header(path, "scene")
    real = _struct(path.read_bytes(), at)[0]
    size = field(real, 2)[2]
    _edit_page_header(path, at, 2, size // 2 if claim == "less" else size + size // 2)
    res = run_cli("validate", root, timeout=60)
    assert_one_line(res, "frames.parquet", "a Parquet file")
    assert res.peak_mb < 1024


def test_page_running_past_its_chunk(clean, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(clean, root)
    path = root / "frames.parquet"
    c = pq.ParquetFile(path).metadata.row_group(0).column(_leaf(path, "scene"))
    at = c.data_page_offset  # its one data page, the chunk's last
    comp = field(_struct(path.read_bytes(), at)[0], 3)[2]
    _edit_page_header(path, at, 3, comp + 1)
    assert_one_line(run_cli("validate", root, timeout=60), "frames.parquet", AGREE, "running past its chunk")


def test_negative_page_size(clean, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(clean, root)
    path = root / "frames.parquet"
    at = _dictionary_header(path, "scene")
    size = field(_struct(path.read_bytes(), at)[0], 2)[2]
    _edit_page_header(path, at, 2, -size)  # zigzag: -n takes as many bytes as n
    assert_one_line(run_cli("validate", root, timeout=60), "frames.parquet", AGREE, "sizes >= 0")


# --------------------------------------------------------------------------- dictionaries
def _repeated_entry_frames(clean, tmp_path, rows=100_000, entry=100_000):
    """``rows`` rows whose image_id is one entry of ``entry`` bytes (rows*entry bytes once expanded), padded with
    random positions so the file has more than a byte per row."""
    root = tmp_path / "ds"
    shutil.copytree(clean, root)
    rng = np.random.default_rng(21)
    t = grid_frames(rows // 2, 2, t=rng.normal(size=(rows, 3)))
    bomb = pa.DictionaryArray.from_arrays(pa.array(np.zeros(rows, np.int32)), pa.array(["i" * entry]))
    t = t.set_column(0, "image_id", bomb)
    # no Arrow schema stored: a reader that does not ask for the dictionary gets plain strings (10 GB of them)
    pq.write_table(t, root / "frames.parquet", compression="zstd", store_schema=False)
    assert rows < (root / "frames.parquet").stat().st_size < 4 << 20
    return root


def test_one_long_entry_repeated_on_every_row(clean, tmp_path):
    """10^5 rows of one 100 KB image_id: 10 GB once each row holds its own copy; lsi reads the column through
    its dictionary (100 KB + 400 KB of indices) and refuses from the entries' lengths."""
    root = _repeated_entry_frames(clean, tmp_path)
    _run_all(root, tmp_path, "columns decoding to at most", "LSI_LIMIT_DECODED_PER_BYTE")


def test_repeated_entry_whose_dictionary_the_footer_hides(clean, tmp_path):
    """The same bomb with the footer saying the chunk has no dictionary page (its data starts at the dictionary
    page, so pyarrow still reads it): the page headers show it, and it is refused."""
    root = _repeated_entry_frames(clean, tmp_path, rows=20_000)
    path = root / "frames.parquet"
    meta = read_footer(path)
    for rg in row_groups(meta):
        cm = column_meta(rg, 0)
        start = field(cm, 11)[2]
        set_field(cm, [9], start)  # data_page_offset
        cm[:] = [f for f in cm if f[0] != 11]  # no dictionary_page_offset
        field(cm, 2)[2] = ("list", field(cm, 2)[2][1], [0, 3])  # encodings PLAIN, RLE
    write_footer(path, meta)
    assert not pq.ParquetFile(path).metadata.row_group(0).column(0).has_dictionary_page
    assert_one_line(run_cli("validate", root, timeout=60), "frames.parquet", AGREE, "does not list")


def test_dictionary_page_of_90_mb_in_a_small_file(clean, tmp_path):
    """An honest footer (90 MB from 130 KB is within its 1000x), at the default limits: over the 64 MiB any
    small file may decode to."""
    entry = np.random.default_rng(2).bytes(120_000).hex() + "0" * 90_000_000
    root = _with_column(clean, tmp_path, "scene", pa.array([entry] + ["s"] * 479), dictionary_pagesize_limit=1 << 30)
    assert (root / "frames.parquet").stat().st_size < 1 << 20
    _run_all(root, tmp_path, "columns decoding to at most 67,108,864 bytes", "LSI_LIMIT_DECODED_PER_BYTE")


def test_decoded_bytes_limit_can_be_lowered(clean, tmp_path):
    res = run_cli("validate", clean, timeout=60, env={"LSI_LIMIT_DECODED_BYTES": "100000"})
    assert_one_line(res, "frames.parquet", "at most 100,000 bytes", "LSI_LIMIT_DECODED_BYTES")


def test_lsi_writes_unique_strings_without_a_dictionary(clean):
    md = pq.ParquetFile(clean / "frames.parquet").metadata
    coded = {md.schema.column(k).path: md.row_group(0).column(k).has_dictionary_page for k in range(md.num_columns)}
    assert not coded["image_id"] and not coded["image_path"] and not coded["depth_path"]
    assert coded["scene"] and coded["location_id"] and coded["camera_id"]
    io.write_split(clean, "d", [f"s1/{i:05d}-cam{k}" for i in range(240) for k in range(2)], ["train"] * 480, {},
                   overwrite=True)
    md = pq.ParquetFile(clean / "splits" / "d.parquet").metadata
    assert not md.row_group(0).column(0).has_dictionary_page and md.row_group(0).column(1).has_dictionary_page


def test_dictionary_encoded_image_id_from_elsewhere_still_reads(clean, tmp_path):
    """A frame table written by another tool with dictionary-encoded image ids: read through the checked path,
    the same table as plain strings."""
    root = tmp_path / "ds"
    shutil.copytree(clean, root)
    t = pq.read_table(root / "frames.parquet")
    pq.write_table(t, root / "frames.parquet", compression="snappy")
    got = io.read_dataset(root).frames
    assert got.schema.field("image_id").type == pa.string() and got.equals(t.cast(got.schema))
    assert run_cli("validate", root, timeout=60).code == 0


def test_a_header_of_statistics_longer_than_the_first_read(tmp_path):
    """Page headers carry min/max statistics: a 3 KB string's header is read in a second, longer read."""
    path = tmp_path / "t.parquet"
    pq.write_table(pa.table({"a": ["a" * 3000 + str(i) for i in range(10)]}), path, use_dictionary=False)
    res = run_py(f"from lsi_tools.core.io import _read_parquet; from pathlib import Path; "
                 f"print(_read_parquet(Path({str(path)!r})).num_rows)")
    assert res.code == 0 and res.out.strip() == "10", res.err


def test_footer_length_field_is_what_the_pages_end_at(clean, tmp_path):
    """Pages claimed to lie inside the footer's bytes: refused (a chunk past the data)."""
    root = tmp_path / "ds"
    shutil.copytree(clean, root)
    path = root / "frames.parquet"
    data = path.read_bytes()
    flen = struct.unpack("<I", data[-8:-4])[0]
    meta = read_footer(path)
    cm = column_meta(row_groups(meta)[0], 0)
    set_field(cm, [9], len(data) - 8 - flen - 2)
    write_footer(path, meta)
    assert_one_line(run_cli("validate", root, timeout=60), "frames.parquet", "a Parquet file")


def test_strings_encoded_as_prefixes_are_refused(clean, tmp_path):
    """DELTA_BYTE_ARRAY: each string a prefix of the one before plus a suffix, so a few bytes per row can stand
    for a long string on every row; no header bounds it, and lsi never writes it."""
    root = tmp_path / "ds"
    shutil.copytree(clean, root)
    t = pq.read_table(root / "frames.parquet")
    pq.write_table(t, root / "frames.parquet", use_dictionary=False, column_encoding={"scene": "DELTA_BYTE_ARRAY"})
    assert_one_line(run_cli("validate", root, timeout=60), "frames.parquet", "DELTA_BYTE_ARRAY")


# --------------------------------------------------------------------------- metadata pyarrow cannot refuse
def test_level_histogram_of_the_wrong_length_is_one_line_not_an_abort(clean, tmp_path):
    """pyarrow checks a chunk's level histograms as it builds the chunk's metadata object, and what it throws
    there aborts the interpreter (a fuzz case found it): lsi checks them first."""
    root = tmp_path / "ds"
    shutil.copytree(clean, root)
    path = root / "frames.parquet"
    meta = read_footer(path)
    stats = field(column_meta(row_groups(meta)[0], _leaf(path, "scene")), 16)[2]  # SizeStatistics
    hist = [f for f in stats if f[0] == 3]
    if hist:
        hist[0][2] = ("list", hist[0][2][1], [*hist[0][2][2], 0, 0])
    else:
        stats.append([3, 9, ("list", 6, [480, 0])])
    write_footer(path, meta)
    res = run_cli("validate", root, timeout=60)
    assert_one_line(res, "frames.parquet", "definition level histograms")


def test_row_group_with_a_chunk_too_few(clean, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(clean, root)
    path = root / "frames.parquet"
    meta = read_footer(path)
    chunks = field(row_groups(meta)[0], 1)
    chunks[2] = ("list", chunks[2][1], chunks[2][2][:-1])
    write_footer(path, meta)
    assert_one_line(run_cli("validate", root, timeout=60), "frames.parquet", "one per column")
