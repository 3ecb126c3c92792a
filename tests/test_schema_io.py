"""Schema file drift, frame-table round trips and the dataset-folder writer's guarantees."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from frames_factory import grid_frames, minimal_manifest

from lsi_tools.core import io
from lsi_tools.core.errors import OutputExistsError, ValidationError
from lsi_tools.core.schema import FRAME_COLUMNS, frame_schema, pose_arrays, schema_json

REPO = Path(__file__).resolve().parents[1]


def test_committed_schema_json_matches_code():
    committed = json.loads((REPO / "schemas" / "lsi-schema.json").read_text())
    assert committed == schema_json(), "schemas/lsi-schema.json is stale: run 'lsi schema --json'"


def test_every_column_has_unit_and_doc_in_arrow_metadata():
    for f, c in zip(frame_schema(), FRAME_COLUMNS, strict=True):
        assert f.metadata[b"doc"].decode() == c.doc and c.doc
        assert f.metadata[b"unit"].decode() == c.unit
    assert frame_schema().field("world_from_cam_q").type == pa.list_(pa.float64(), 4)


def test_frames_round_trip_bit_exact(tmp_path):
    rng = np.random.default_rng(0)
    q = rng.normal(size=(150, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    t = rng.normal(size=(150, 3)) * 1e3 + np.pi  # values whose decimal form would not survive text
    frames = grid_frames(50, 3, q=q, t=t)
    io.write_dataset(tmp_path / "ds", frames, minimal_manifest(), command="test")
    back = io.read_dataset(tmp_path / "ds")
    qb, tb = pose_arrays(back.frames)
    assert qb.tobytes() == q.tobytes() and tb.tobytes() == t.tobytes()
    assert back.frames.equals(frames.cast(frame_schema()))
    assert back.manifest["created"]["command"] == "test"
    assert back.manifest["counts"] == {"frames": 150, "locations": 50, "sequences": 1, "cameras": 3}


def test_refuses_overwrite_and_replaces_with_flag(tmp_path):
    out = tmp_path / "ds"
    io.write_dataset(out, grid_frames(2, 1), minimal_manifest())
    with pytest.raises(OutputExistsError):
        io.write_dataset(out, grid_frames(3, 1), minimal_manifest())
    assert io.read_dataset(out).frames.num_rows == 2
    io.write_dataset(out, grid_frames(3, 1), minimal_manifest(), overwrite=True)
    assert io.read_dataset(out).frames.num_rows == 3
    assert [p.name for p in tmp_path.iterdir()] == ["ds"]  # no temporary folder left behind


def test_invalid_frames_write_nothing(tmp_path):
    q = np.tile([1.0, 0, 0, 0], (3, 1))
    q[1] = [2.0, 0, 0, 0]
    bad = grid_frames(3, 1, q=q)
    with pytest.raises(ValidationError, match="row 1 image_id 's1/00001-cam0'.*norm 2"):
        io.write_dataset(tmp_path / "ds", bad, minimal_manifest())
    assert list(tmp_path.iterdir()) == []


def test_split_write_read_and_checks(tmp_path):
    ds = io.write_dataset(tmp_path / "ds", grid_frames(2, 2), minimal_manifest())
    ids = ds.frames.column("image_id").to_pylist()
    io.write_split(ds.root, "s", ids, ["train", "train", "test", "test"], {"params": {"mode": "x"}},
                   frames=ds.frames)
    table, info = io.read_split(ds.root, "s")
    assert table.column("split").to_pylist() == ["train", "train", "test", "test"]
    sha = hashlib.sha256((ds.root / "frames.parquet").read_bytes()).hexdigest()
    assert info == {"name": "s", "params": {"mode": "x"}, "dataset": {"frames_sha256": sha}}
    with pytest.raises(OutputExistsError):
        io.write_split(ds.root, "s", ids, ["train"] * 4, {})
    with pytest.raises(ValidationError, match="unknown split values"):
        io.write_split(ds.root, "t", ids, ["train", "dev", "test", "test"], {}, frames=ds.frames)
    with pytest.raises(ValidationError, match="not in frames.parquet"):
        io.write_split(ds.root, "t", ["nope"], ["train"], {}, frames=ds.frames)
    assert not (ds.root / "splits" / "t.parquet").exists()
