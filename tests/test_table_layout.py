"""Table layout (sorted, row groups, statistics), column reads and SQL over a dataset folder (issue 15)."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from frames_factory import minimal_manifest

from lsi_tools.core import io, layout
from lsi_tools.core.checked import open_dataset, open_split
from lsi_tools.core.errors import LsiError, SourceLayoutError
from lsi_tools.core.schema import build_frames, column_array, pose_arrays

KEYS = ["scene", "sequence", "location_id", "camera_id", "image_id"]


def shuffled_frames(n_loc: int = 60, seed: int = 0) -> pa.Table:
    """Three scenes (one non-ASCII name) x two sequences x n_loc locations x 2 cameras, rows shuffled."""
    rng = np.random.default_rng(seed)
    rows = [(sc, sq, f"{sc}/{sq}/{i:04d}", f"cam{k}") for sc in ("b-hall", "Zürich", "a-lab")
            for sq in ("seq2", "seq1") for i in range(n_loc) for k in (1, 0)]
    rows = [rows[i] for i in rng.permutation(len(rows))]
    n = len(rows)
    t = rng.normal(size=(n, 3)) * 10 + 1 / 3  # values whose decimal text would not survive
    return build_frames({
        "image_id": [f"{loc}-{cam}" for _, _, loc, cam in rows], "dataset": ["t"] * n,
        "scene": [r[0] for r in rows], "sequence": [r[1] for r in rows], "location_id": [r[2] for r in rows],
        "camera_id": [r[3] for r in rows], "world_from_cam_q": np.tile([1.0, 0, 0, 0], (n, 1)),
        "world_from_cam_t": t, "is_ceiling": np.zeros(n, bool), "lat": rng.uniform(-1, 1, n)})


@pytest.fixture
def small_groups(monkeypatch):
    monkeypatch.setattr(layout, "ROW_GROUP_ROWS", 50)


def test_frames_are_sorted_in_row_groups_with_statistics(tmp_path, small_groups):
    frames = shuffled_frames()
    ds = io.write_dataset(tmp_path / "ds", frames, minimal_manifest())
    path = tmp_path / "ds" / "frames.parquet"
    back = pq.read_table(path)
    # Python compares str by code point, which is the UTF-8 byte order Arrow and DuckDB sort by.
    want = sorted(zip(*(frames.column(k).to_pylist() for k in KEYS), strict=True))
    assert list(zip(*(back.column(k).to_pylist() for k in KEYS), strict=True)) == want
    assert back.equals(ds.frames)  # the returned dataset is what a read gives
    md = pq.ParquetFile(path).metadata
    rows = layout.row_group_rows(path)
    assert md.num_row_groups == 15 and rows.tolist() == [50] * 14 + [20] and rows.sum() == 720
    assert [c.column_index for c in md.row_group(0).sorting_columns] == [back.schema.get_field_index(k)
                                                                            for k in KEYS]
    scene = back.schema.get_field_index("scene")
    lat = back.schema.get_field_index("lat")
    start = 0
    for g in range(md.num_row_groups):
        part = back.slice(start, rows[g])
        start += rows[g]
        s, v = md.row_group(g).column(scene).statistics, md.row_group(g).column(lat).statistics
        assert (s.min, s.max) == (min(part.column("scene").to_pylist()), max(part.column("scene").to_pylist()))
        assert (v.min, v.max) == (float(np.min(part.column("lat"))), float(np.max(part.column("lat"))))
    # A filter on one scene can skip every row group whose [min, max] excludes it: in byte order "Zürich"
    # ('Z' < 'a') has rows 0-239 and "a-lab" rows 240-479, so only groups 4-9 (300 of 720 rows) may hold it.
    hold = [g for g in range(md.num_row_groups)
            if md.row_group(g).column(scene).statistics.min <= "a-lab" <= md.row_group(g).column(scene).statistics.max]
    assert hold == [4, 5, 6, 7, 8, 9]


def test_rewriting_what_was_read_gives_the_same_bytes(tmp_path, small_groups):
    io.write_dataset(tmp_path / "a", shuffled_frames(), minimal_manifest())
    again = io.read_dataset(tmp_path / "a").frames
    assert again.column("world_from_cam_t").type == pa.list_(pa.float64(), 3)
    io.write_dataset(tmp_path / "b", again, minimal_manifest())
    assert (tmp_path / "a" / "frames.parquet").read_bytes() == (tmp_path / "b" / "frames.parquet").read_bytes()
    _, t = pose_arrays(io.read_dataset(tmp_path / "b").frames)
    _, t0 = pose_arrays(again)
    assert t.tobytes() == t0.tobytes()


def test_default_row_groups_hold_at_most_128ki_rows(tmp_path):
    n = 131_072 + 1_000
    ids = np.char.zfill(np.arange(n).astype(str), 7)
    frames = build_frames({"image_id": pa.array(ids), "dataset": pa.array(["t"] * n), "scene": pa.array(["s"] * n),
                           "sequence": pa.array([""] * n), "location_id": pa.array(ids),
                           "camera_id": pa.array(["c"] * n), "world_from_cam_q": np.tile([1.0, 0, 0, 0], (n, 1)),
                           "world_from_cam_t": np.zeros((n, 3)), "is_ceiling": np.zeros(n, bool)})
    io.write_dataset(tmp_path / "ds", frames, minimal_manifest())
    assert layout.row_group_rows(tmp_path / "ds" / "frames.parquet").tolist() == [131_072, 1_000]


def test_split_files_are_sorted_by_image_id(tmp_path, small_groups):
    ds = io.write_dataset(tmp_path / "ds", shuffled_frames(), minimal_manifest())
    ids = column_array(ds.frames, "image_id")[::-1]  # given in reverse
    labels = np.where(np.arange(len(ids)) % 4 == 0, "test", "train")
    io.write_split(ds.root, "s", ids, labels, {}, frames=ds.frames)
    table, _ = io.read_split(ds.root, "s")
    assert table.column("image_id").to_pylist() == sorted(ids.tolist())
    assert dict(zip(table.column("image_id").to_pylist(), table.column("split").to_pylist(), strict=True)) == \
        dict(zip(ids.tolist(), labels.tolist(), strict=True))
    assert layout.row_group_rows(ds.root / "splits" / "s.parquet").max() <= 50


def test_sql_over_a_dataset_and_its_split(tmp_path, small_groups):
    duckdb = pytest.importorskip("duckdb")
    ds = io.write_dataset(tmp_path / "ds", shuffled_frames(), minimal_manifest())
    ids = column_array(ds.frames, "image_id")
    rng = np.random.default_rng(3)
    labels = rng.choice(["train", "test", "buffer"], len(ids), p=[0.6, 0.3, 0.1])
    io.write_split(ds.root, "s", ids, labels, {}, frames=ds.frames)
    con = duckdb.connect()
    got = con.execute(
        "SELECT f.scene, f.sequence, count(*) AS n FROM read_parquet(?) f JOIN read_parquet(?) s USING (image_id) "
        "WHERE s.split = 'test' GROUP BY ALL ORDER BY ALL",
        [str(ds.root / "frames.parquet"), str(ds.root / "splits" / "s.parquet")]).fetchall()
    scene, seq = column_array(ds.frames, "scene"), column_array(ds.frames, "sequence")
    want = sorted((a, b, int(np.sum((scene == a) & (seq == b) & (labels == "test"))))
                  for a, b in set(zip(scene.tolist(), seq.tolist(), strict=True)))
    assert got == want and len(got) == 6
    # The camera centre of one image by id, and a pose column as DuckDB reads it: the same float64 bits.
    i = 17
    t = con.execute("SELECT world_from_cam_t FROM read_parquet(?) WHERE image_id = ?",
                    [str(ds.root / "frames.parquet"), ids[i]]).fetchone()[0]
    assert np.array(t).tobytes() == pose_arrays(ds.frames)[1][i].tobytes()


def test_read_only_the_named_columns(tmp_path):
    ds = io.write_dataset(tmp_path / "ds", shuffled_frames(5), minimal_manifest())
    part = io.read_dataset(ds.root, columns=["world_from_cam_t", "image_id"])
    assert part.frames.column_names == ["world_from_cam_t", "image_id"]
    assert part.frames.column("image_id").equals(ds.frames.column("image_id"))
    assert part.frames.column("world_from_cam_t").equals(ds.frames.column("world_from_cam_t"))
    assert part.manifest == ds.manifest
    with pytest.raises(SourceLayoutError, match=r"frames.parquet: expected a table with column\(s\) 'nope'"):
        io.read_dataset(ds.root, columns=["image_id", "nope"])


def _tamper_quaternion(root, row):
    t = pq.read_table(root / "frames.parquet")
    q = pose_arrays(t)[0].copy()
    q[row] = [2.0, 0, 0, 0]
    i = t.schema.get_field_index("world_from_cam_q")
    pq.write_table(t.set_column(i, t.schema.field(i), pa.FixedSizeListArray.from_arrays(pa.array(q.ravel()), 4)),
                   root / "frames.parquet")


def test_open_dataset_checks_the_columns_it_reads(tmp_path):
    ds = io.write_dataset(tmp_path / "ds", shuffled_frames(5), minimal_manifest())
    io.write_split(ds.root, "s", column_array(ds.frames, "image_id"), ["train"] * ds.frames.num_rows, {},
                   frames=ds.frames)
    _tamper_quaternion(ds.root, 3)
    with pytest.raises(LsiError, match="non-unit quaternion"):
        open_dataset(ds.root)
    with pytest.raises(LsiError, match="non-unit quaternion"):
        open_dataset(ds.root, ["world_from_cam_q"])
    part = open_dataset(ds.root, ["world_from_cam_t"])  # the broken column is neither read nor used
    assert part.frames.column_names == ["image_id", "world_from_cam_t"]
    # ... but the split's checksum is of the whole file: the tampered table is not the one it was made for
    with pytest.raises(LsiError, match="made for another frames.parquet"):
        open_split(part, "s")
    t = pq.read_table(ds.root / "frames.parquet")
    i = t.schema.get_field_index("world_from_cam_t")
    pq.write_table(t.set_column(i, "world_from_cam_t", t.column(i).cast(pa.list_(pa.float32(), 3))),
                   ds.root / "frames.parquet")
    with pytest.raises(LsiError, match="'world_from_cam_t' has type"):
        open_dataset(ds.root, ["world_from_cam_t"])


def test_in_order_and_ordered():
    t = pa.table({"a": ["x", "x", "y"], "b": ["2", "1", "0"]})
    assert not layout.in_order(t, ("a", "b")) and not layout.in_order(t, ("b",))
    assert not layout.in_order(t, ("a",))  # "x", "x": not strictly increasing
    s = layout.ordered(t, ("a", "b"))
    assert s.column("b").to_pylist() == ["1", "2", "0"] and layout.in_order(s, ("a", "b"))
    assert layout.ordered(s, ("a", "b")) is s  # already in order: not sorted again
    assert layout.in_order(pa.table({"a": ["z"]}), ("a",))
    assert not layout.in_order(pa.table({"a": ["b", "b"]}), ("a",))  # the last key must increase strictly
