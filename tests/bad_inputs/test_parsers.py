"""Bad inputs for every parser, as a table: one valid tree per parser (the fuzz targets' trees), one edit to
one file, the exit code and what the one error line must name; the input is unchanged and nothing is written.

Every crash the fuzz (tests/fuzz) found in these parsers is kept here as a plain row.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from cambridge_fakes import HEADER, write_list
from fuzz.targets import OUT, TARGETS
from kit import assert_refused, jpeg_bytes, lsi, png_bytes, snapshot

BY_NAME = {t.name: t for t in TARGETS}
Edit = Callable[[Path], None]


def sub(old: bytes, new: bytes, count: int = 1) -> Edit:
    """Replace the first ``count`` occurrences of ``old`` (which must be there) in the file."""
    def edit(p: Path) -> None:
        data = p.read_bytes()
        assert old in data, (old, data[:200])
        p.write_bytes(data.replace(old, new, count))
    return edit


def put(data: bytes) -> Edit:
    return lambda p: p.write_bytes(data)


def both_lists(data: bytes) -> Edit:
    def edit(p: Path) -> None:
        p.write_bytes(data)
        (p.parent / "dataset_test.txt").write_bytes(data)
    return edit


def cut(n: int) -> Edit:
    return lambda p: p.write_bytes(p.read_bytes()[:n])


def dup_line(k: int) -> Edit:
    def edit(p: Path) -> None:
        lines = p.read_bytes().splitlines(keepends=True)
        p.write_bytes(b"".join(lines[:k] + [lines[k - 1]] + lines[k:]))
    return edit


def dangling(p: Path) -> None:
    p.unlink()
    p.symlink_to(p.parent / "nowhere.txt")


def link_to_folder(p: Path) -> None:
    p.unlink()
    (p.parent / "somefolder").mkdir()
    p.symlink_to(p.parent / "somefolder")


def link_loop(p: Path) -> None:
    p.unlink()
    p.symlink_to(p)


def folder(p: Path) -> None:
    p.unlink()
    p.mkdir()


def parquet(table: pa.Table, metadata: dict[bytes, bytes] | None = None) -> Edit:
    def edit(p: Path) -> None:
        pq.write_table(table.replace_schema_metadata(metadata), p)
    return edit


def bad_utf8_ids(p: Path) -> None:
    """frames.parquet whose image_id strings hold a byte that is not UTF-8 (Parquet does not check)."""
    t = pq.read_table(p)
    ids = pa.array([b"KingsCollege/seq\xff/frame"] * t.num_rows, pa.binary()).view(pa.string())
    pq.write_table(t.set_column(t.schema.get_field_index("image_id"), "image_id", ids), p, compression="none")


NUMS = "9.9935108e-001\t-2.6544460e-002\t2.4366399e-002\t-3.2245651e-001\t9.9935108e-001\t-2.6544460e-002\t"

CASES = [
    # parser, edit, extra args, exit code, what the line names
    ("NavVis split list", sub(b"00000-cam1", b"00000-c\xffm1"), (), 1, ["tum-lsi_train.txt:2", "UTF-8", "0xff"]),
    ("NavVis split list", sub(b"2020", b"\xef\xbb\xbf2020"), (), 0, []),  # a BOM is read as UTF-8
    ("NavVis split list", dup_line(3), (), 1, ["tum-lsi_train.txt:4", "each image once"]),
    ("NavVis split list", sub(b"00001-cam0.jpg", b"../../etc/passwd"), (), 1,
     ["tum-lsi_train.txt:3", "a line like '2015-08-16_15.34.11/00000-cam0.jpg'"]),
    ("NavVis split list", cut(50), (), 1, ["tum-lsi_train.txt:2", "a line like"]),
    ("NavVis poses XML", cut(200), (), 1, ["_poses.xml:", "well-formed XML"]),
    ("NavVis poses XML", put(b"\x89PNG garbage \x00\xff"), (), 1, ["_poses.xml:1", "well-formed XML"]),
    ("NavVis poses XML", sub(b'encoding="UTF-8"', b'encoding="foo"'), (), 1, ["_poses.xml:1", "encoding 'foo'"]),
    ("NavVis poses XML", sub(b'encoding="UTF-8"', b'encoding="rot13"'), (), 1, ["_poses.xml:1", "encoding"]),
    ("NavVis geo-reference.xml", sub(b'encoding="UTF-8"', b'encoding="hex"'), (), 1,
     ["geo-reference.xml:1", "encoding 'hex'"]),
    ("NavVis geo-reference.xml", sub(b'encoding="UTF-8"', b'encoding="idna"'), (), 1, ["geo-reference.xml:1"]),
    ("Cambridge dataset_*.txt", sub(b"frame00001", b"fr\x00me00001"), (), 1,
     ["dataset_train.txt:4", "control characters"]),
    ("Cambridge dataset_*.txt", sub(b"frame00002", b"frame\x0700002"), (), 1,
     ["dataset_train.txt:5", "control characters"]),
    ("Cambridge dataset_*.txt", sub(b"1.5 ", b"\xe9 "), (), 1, ["dataset_train.txt:4", "UTF-8", "offset"]),
    ("Cambridge dataset_*.txt", put(HEADER.encode()), (), 0, []),  # an empty train list, a test list: fine
    ("Cambridge dataset_*.txt", both_lists(HEADER.encode()), (), 1, ["dataset_train.txt", "at least one pose line"]),
    ("Cambridge dataset_*.txt", sub(b" 1.5 ", b" nan "), (), 1, ["dataset_train.txt:4", "a finite number for X"]),
    ("Cambridge dataset_*.txt", sub(b" -2.25 ", b" 1e999 "), (), 1, ["dataset_train.txt:4", "finite number for Y"]),
    ("Cambridge dataset_*.txt", sub(b" 1.5 ", b" 1e300 "), (), 0, []),  # a far centre: a faulty-line warning
    ("Cambridge dataset_*.txt", dup_line(5), (), 1, ["dataset_train.txt:6", "each image listed once"]),
    ("Cambridge dataset_*.txt", sub(b"seq1/frame00002", b"../seq1/frame00002"), (), 1,
     ["dataset_train.txt:5", "a relative path inside the source root"]),
    ("Cambridge dataset_*.txt", sub(b"Visual", b"\xef\xbb\xbfVisual"), (), 0, []),  # BOM
    ("Cambridge dataset_*.txt", cut(len(HEADER) + 30), (), 1, ["dataset_train.txt:4", "8 fields"]),
    ("Cambridge dataset_*.txt", lambda p: p.unlink(), (), 1, ["dataset_train.txt", "no such file"]),
    ("Cambridge dataset_*.txt", lambda p: (p.parent / "dataset_test.txt").unlink(), (), 1,
     ["dataset_test.txt", "the scene's pose list", "no such file"]),
    ("Cambridge NVM", sub(b"NVM_V3", b"NVM_V2"), (), 1, ["reconstruction.nvm:1", "NVM_V3"]),
    ("Cambridge NVM", cut(40), (), 1, ["reconstruction.nvm:5", "3 camera lines"]),
    ("Cambridge NVM", sub(b" 1600.0 ", b" 0 "), (), 1, ["reconstruction.nvm:4", "positive focal length"]),
    ("Cambridge NVM", sub(b" 1601.0 ", b" -5.0 "), (), 1, ["reconstruction.nvm:5", "positive focal length"]),
    ("Cambridge NVM", sub(b" 1600.0 ", b" nan "), (), 1, ["reconstruction.nvm:4", "finite number"]),
    ("Cambridge NVM", sub(b" 1600.0 ", b" 1e999 "), (), 1, ["reconstruction.nvm:4", "finite number"]),
    ("Cambridge NVM", sub(b"\n3\n", "\n\u00b3\n".encode()), (), 1, ["reconstruction.nvm:3", "camera count"]),
    ("Cambridge NVM", dup_line(4), (), 1, ["reconstruction.nvm:5", "each image once"]),
    ("PNG header (convert)", cut(20), (), 1, ["frame00001.png", "IHDR", "20 bytes"]),
    ("PNG header (convert)", put(png_bytes(0, 36)), (), 1, ["frame00001.png", "above 0", "0x36"]),
    ("JPEG header (convert)", cut(12), (), 1, ["a.jpg", "SOF"]),
    ("JPEG header (convert)", put(b"\xff\xd8\xff\xe0\x00\x00JFIF"), (), 1, ["a.jpg", "at least 2"]),
    ("JPEG header (convert)", put(jpeg_bytes(0, 48)), (), 1, ["a.jpg", "above 0"]),
    ("7-Scenes pose.txt", put((NUMS + "9.9e-001\t1.0\t\r\n" + NUMS + "0.0\t1.0\t\r\n").encode()), (), 1,
     ["frame-000000.pose.txt:1", "4 numbers on the line", "8 fields"]),
    ("7-Scenes pose.txt", put(b"1 0 0\n0 0 1 0 0\n0 0 1 0\n0 0 0 1\n"), (), 1,
     ["frame-000000.pose.txt:1", "4 numbers on the line", "3 fields"]),
    ("7-Scenes pose.txt", put(b"1e308 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n"), (), 1,
     ["frame-000000.pose.txt", "entries within [-1, 1]"]),
    ("7-Scenes pose.txt", put(b"1 0 0 0\n0 1 0 0\n0 0 1 \xff\n0 0 0 1\n"), (), 1,
     ["frame-000000.pose.txt:3", "UTF-8", "offset 22"]),
    ("7-Scenes pose.txt", put(b"1 0 0 0\r0 1 0 0\r0 0 1 0\r0 0 0 1\r"), (), 0, []),  # CR line ends
    ("7-Scenes pose.txt", put(b"1 0 0 0\n0 1 0 0\n0 0 1 nan\n0 0 0 1\n"), (), 1,
     ["frame-000000.pose.txt:3", "finite number for column 4"]),
    ("7-Scenes pose.txt", put(b""), (), 1, ["frame-000000.pose.txt:1", "4 lines of 4 numbers", "0 non-empty"]),
    ("7-Scenes pose.txt", cut(50), (), 1, ["frame-000000.pose.txt:", "4 "]),
    ("7-Scenes pose.txt", put(b"1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n0 0 0 1\n"), (), 1,
     ["frame-000000.pose.txt:5", "4 lines of 4 numbers", "5 non-empty lines"]),
    ("7-Scenes pose.txt", dangling, (), 1, ["frame-000000.pose.txt", "a readable file", "a dangling link"]),
    ("7-Scenes pose.txt", link_to_folder, (), 1, ["frame-000000.pose.txt", "a readable file", "directory"]),
    ("7-Scenes pose.txt", folder, (), 1, ["frame-000000.pose.txt", "the pose file of", "a folder"]),
    ("7-Scenes split file", sub(b"sequence1", b"sequence\xc3"), (), 1, ["TrainSplit.txt:1", "UTF-8"]),
    ("7-Scenes split file", put(b"seq1\r\n"), (), 1, ["TrainSplit.txt:1", "a line like 'sequence1'", "'seq1'"]),
    ("7-Scenes split file", put(b"sequence9\r\n"), (), 1, ["TrainSplit.txt:1", "a sequence of chess"]),
    ("7-Scenes split file", put(b"sequence1\r\nsequence1\r\n"), (), 1,
     ["TrainSplit.txt:2", "each sequence in one split only"]),
    ("7-Scenes split file", put(b"\xef\xbb\xbfsequence1\r\n"), (), 0, []),
    *[("7-Scenes pose.txt", lambda p: None, ("--focal", v), 2, ["--focal", v]) for v in ("-1", "0", "nan", "inf",
                                                                                         "abc")],
    ("dataset.json", sub(b"{", b"{\xff", 1), (), 1, ["dataset.json:1", "UTF-8", "offset 1"]),
    ("dataset.json", put(b"[]"), (), 1, ["dataset.json", "a JSON object", "a JSON list"]),
    ("dataset.json", put(b"1" * 5000), (), 1, ["dataset.json", "valid JSON of a reasonable size"]),
    ("dataset.json", put(b"[" * 100000), (), 1, ["dataset.json"]),
    ("dataset.json", sub(b"{", b"\xef\xbb\xbf{", 1), (), 1, ["dataset.json:1", "valid JSON"]),
    ("dataset.json", cut(30), (), 1, ["dataset.json:", "valid JSON"]),
    ("dataset.json", lambda p: p.unlink(), (), 1, ["dataset.json", "no such file"]),
    ("frames.parquet", put(b"PAR1garbagePAR1"), (), 1, ["frames.parquet", "a Parquet file"]),
    ("frames.parquet", cut(100), (), 1, ["frames.parquet", "a Parquet file"]),
    ("frames.parquet", bad_utf8_ids, (), 1, ["frames.parquet", "a Parquet file", "UTF8"]),
    ("split parquet", put(b"not a parquet file at all"), (), 1, ["splits/official.parquet", "a Parquet file"]),
    ("split parquet", cut(40), (), 1, ["splits/official.parquet", "a Parquet file"]),
    ("split parquet", parquet(pa.table({"image_id": ["a"]})), (), 1,
     ["splits/official.parquet", "two string columns image_id, split", "image_id: string"]),
    ("split parquet", parquet(pa.table({"image_id": [1], "split": ["test"]})), (), 1,
     ["splits/official.parquet", "image_id: int64"]),
    ("split parquet", parquet(pa.table({"image_id": ["a", None], "split": ["test", "train"]})), (), 1,
     ["splits/official.parquet:image_id", "no missing values"]),
    ("split parquet", parquet(pa.table({"image_id": ["a"], "split": ["test"]}), {b"lsi_split": b"\xff{"}), (), 1,
     ["splits/official.parquet:metadata lsi_split", "as JSON"]),
    ("split parquet", parquet(pa.table({"image_id": ["a"], "split": ["test"]}), {b"lsi_split": b"{"}), (), 1,
     ["splits/official.parquet:metadata lsi_split", "as JSON"]),
    ("split parquet", parquet(pa.table({"image_id": ["a"], "split": ["test"]}), {b"lsi_split": b"[1]"}), (), 1,
     ["splits/official.parquet:metadata lsi_split", "a JSON object", "a JSON list"]),
    # found by the red-team campaign: an optional file that is there but not a file was taken as absent
    ("NavVis split list", folder, (), 1, ["tum-lsi_train.txt", "a readable file", "found a folder"]),
    ("NavVis split list", link_loop, (), 1, ["tum-lsi_train.txt", "a readable file", "found a link loop"]),
    ("NavVis split list", dangling, (), 1, ["tum-lsi_train.txt", "a readable file", "found a dangling link"]),
    ("Cambridge NVM", folder, (), 1, ["reconstruction.nvm", "a readable file", "found a folder"]),
    ("Cambridge NVM", link_loop, (), 1, ["reconstruction.nvm", "found a link loop"]),
    # a huge but finite centre: refused at its pose (and the georef file), not as two lines about "converted frames"
    ("NavVis poses XML", sub(b"<x>2.0</x>", b"<x>1e308</x>"), (), 1,
     ["_poses.xml:pose[4]/translation", "places on the globe", "lat inf"]),
    ("georef yaml", sub(b"690000.0", b"1.0e+308"), (), 1, ["georef.yaml:", "(E, N, h) / (X, Y, Z) within"]),
    ("kapture trajectory", sub(b"1000000, rig", b"1000000, r\x00ig"), (), 1,
     ["trajectories.txt:4", "without NUL bytes", "offset"]),
    ("PNG header (validate)", cut(23), (), 1, ["frame00001.png", "23 bytes"]),
    ("PNG header (validate)", put(png_bytes(64, 0)), (), 1, ["frame00001.png", "64x0"]),
    # YAML read strictly (issue 21): anchors, duplicate keys and YAML 1.1 numbers are refused at their line
    ("rig lsi yaml", sub(b"rig_id: trolley", b"rig_id: &a trolley"), (), 1, ["rig.yaml:2", "anchors and aliases"]),
    ("rig lsi yaml", sub(b"rig_id: trolley", b"rig_id: trolley\nrig_id: other"), (), 1,
     ["rig.yaml:3", "each key once", "first at line 2"]),
    ("rig lsi yaml", sub(b"width: 640", b"width: 0x280"), (), 1, ["rig.yaml:", "'width'", "'0x280'"]),
    ("rig lsi json", sub(b'"lsi_rig": 1', b'"lsi_rig": 1, "lsi_rig": 1'), (), 1, ["rig.json:2", "each key once"]),
    ("Kalibr camchain", sub(b"cam0:", b"cam0: &c"), (), 1, ["camchain.yaml:", "anchors and aliases"]),
]


@pytest.mark.parametrize(("parser", "edit", "extra", "code", "needles"),
                         [pytest.param(*c, id=f"{c[0]}-{k}") for k, c in enumerate(CASES)])
def test_parser_refuses(tmp_path: Path, parser: str, edit: Edit, extra: tuple[str, ...], code: int,
                        needles: list[str]) -> None:
    target = BY_NAME[parser]
    tree = tmp_path / "tree"
    argv = target.build(tree)
    edit(tree / target.file)
    before = snapshot(tree)
    out = tmp_path / "out"
    res = lsi(*[str(out) if a == OUT else a for a in argv], *extra)
    if code == 0:
        assert res.code == 0, res.err
    elif code == 2:  # argparse: usage and one error line naming the option
        assert res.code == 2 and "Traceback" not in res.err and all(n in res.err for n in needles), res.err
    else:
        assert_refused(res, *needles, code=code)
        assert not out.exists()
    assert snapshot(tree) == before


def test_drop_faulty_that_drops_every_pose_is_refused(tmp_path: Path) -> None:
    q = (1.0, 0.0, 0.0, 0.0)
    sdir = tmp_path / "src" / "KingsCollege"
    write_list(sdir / "dataset_train.txt", [("seq1/frame00001.png", (2e4, 0.0, 0.0), q)])
    write_list(sdir / "dataset_test.txt", [("seq2/frame00001.png", (0.0, 0.0, 0.0), (2.0, 0.0, 0.0, 0.0))])
    before = snapshot(tmp_path / "src")
    res = lsi("convert", "cambridge", tmp_path / "src", tmp_path / "out", "--drop-faulty", "-q")
    assert_refused(res, "KingsCollege", "every pose of KingsCollege is faulty", "2 line(s)")
    assert not (tmp_path / "out").exists() and snapshot(tmp_path / "src") == before
    assert lsi("convert", "cambridge", tmp_path / "src", tmp_path / "out", "-q").code == 0  # kept, normalised


def test_pose_file_read_error_is_not_a_traceback(tmp_path: Path) -> None:
    """An unreadable pose.txt (no permission) names the file; skipped where permissions are not enforced."""
    target = BY_NAME["7-Scenes pose.txt"]
    argv = target.build(tmp_path / "tree")
    p = tmp_path / "tree" / target.file
    p.chmod(0)
    try:
        if os.access(p, os.R_OK):
            pytest.skip("running as a user who can read a file of mode 000")
        res = lsi(*[str(tmp_path / "out") if a == OUT else a for a in argv])
        assert_refused(res, "frame-000000.pose.txt", "a readable file", "Permission denied")
    finally:
        p.chmod(0o644)


