"""THE schema of an lsi_tools dataset folder: the frame table and the manifest.

One row of ``frames.parquet`` per image. Poses are ``world_from_cam``: a point ``p_cam`` in the camera's
OpenCV frame (x right, y down, z forward) maps to ``p_world = R(q) @ p_cam + t``, so ``t`` is the camera
centre in the world frame. Quaternions are (w, x, y, z), unit norm, canonical sign w >= 0. Everything
numeric is float64 so that a round trip through Parquet is bit-exact.

Naming choice: the design guide suggests ``height`` for both the image height and the geodetic height.
A column name cannot mean two things, so the image keeps ``width``/``height`` (as COLMAP's cameras do)
and the geodetic value is ``geo_height``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa

SCHEMA_VERSION = "1.0"

SPLIT_NAMES = ("train", "val", "test", "buffer")

POSE_CONVENTION = (
    "world_from_cam: p_world = R(world_from_cam_q) @ p_cam + world_from_cam_t; camera axes OpenCV "
    "(x right, y down, z forward); quaternion (w, x, y, z), unit, w >= 0; world_from_cam_t is the "
    "camera centre in metres"
)


@dataclass(frozen=True)
class Column:
    name: str
    type: pa.DataType
    unit: str
    doc: str
    nullable: bool = True


QUAT = pa.list_(pa.float64(), 4)
VEC3 = pa.list_(pa.float64(), 3)

FRAME_COLUMNS: tuple[Column, ...] = (
    Column("image_id", pa.string(), "",
           "Stable unique id built from the source's own names: '<scan>/<loc>-cam<k>' (NavVis), "
           "'<scene>/<seq>/<frame>' (Cambridge, 7-Scenes), '<rig id>/<image list path without suffix>' (rig).",
           False),
    Column("image_path", pa.string(), "", "Image path relative to the dataset folder; null if poses only."),
    Column("dataset", pa.string(), "", "Source dataset, e.g. 'navvis-indoor', 'cambridge', '7scenes'.", False),
    Column("scene", pa.string(), "", "Scene or building the image belongs to.", False),
    Column("sequence", pa.string(), "", "Capture run (scan, seqN, seq-XX) inside the scene.", False),
    Column("location_id", pa.string(), "", "Capture location: all cameras of one rig shot share it.", False),
    Column("camera_id", pa.string(), "", "Physical camera, e.g. 'cam0'; unique within a rig.", False),
    Column("timestamp_us", pa.int64(), "us", "Capture time in microseconds; null if unknown."),
    Column("world_from_cam_q", QUAT, "", "Rotation world_from_cam as quaternion (w, x, y, z), w >= 0.", False),
    Column("world_from_cam_t", VEC3, "m", "Camera centre in the world frame.", False),
    Column("camera_model", pa.string(), "", "COLMAP camera model name (PINHOLE, ...); null if unknown."),
    Column("width", pa.int32(), "px", "Image width as stored on disk; null if unknown."),
    Column("height", pa.int32(), "px", "Image height as stored on disk; null if unknown."),
    Column("params", pa.list_(pa.float64()), "px", "Intrinsics in the order of camera_model; null if none."),
    Column("lat", pa.float64(), "deg", "WGS84 latitude of the camera centre; null if not geo-referenced."),
    Column("lon", pa.float64(), "deg", "WGS84 longitude of the camera centre; null if not geo-referenced."),
    Column("geo_height", pa.float64(), "m", "Height of the camera centre in the manifest's vertical datum."),
    Column("is_ceiling", pa.bool_(), "", "Camera looks up (optical-axis elevation above the threshold).", False),
    Column("upright_quarter_turns", pa.int8(), "quarter turns",
           "Counter-clockwise 90-degree turns (np.rot90 k) that make the stored image upright; null if n/a."),
    Column("source_split", pa.string(), "", "The source's own split ('train'/'test'); null if none."),
    Column("depth_path", pa.string(), "", "Depth image path relative to the dataset folder; null if none."),
    Column("interp_interval_ms", pa.float64(), "ms",
           "Length of the trajectory interval the pose was interpolated in; 0 at a sample; null if n/a."),
)

COLUMNS_BY_NAME = {c.name: c for c in FRAME_COLUMNS}

# The manifest (dataset.json). Each entry: (key, JSON type, required, doc).
MANIFEST_FIELDS: tuple[tuple[str, str, bool, str], ...] = (
    ("schema_version", "string", True, "SCHEMA_VERSION of the writer."),
    ("name", "string", True, "Dataset name."),
    ("source", "object", True, "{format, version, root, files: {relative path: sha256}} of the input."),
    ("licence", "string", True, "Licence of the source data."),
    ("citation", "string", False, "What to cite when using the data."),
    ("pose_convention", "string", True, "The pose convention of frames.parquet (always POSE_CONVENTION)."),
    ("world_frame", "object", True, "{name, doc}: what the world frame is and how it was built."),
    ("georef", "object|null", True,
     "{crs (PROJ or EPSG string), crs_from_world {scale, q_wxyz, t}, vertical_datum, doc} or null."),
    ("sequences", "object", False, "Per sequence: {world_from_sequence {q_wxyz, t}, ...}."),
    ("rigs", "object", False, "Per rig: {cameras: {camera_id: {rig_from_cam_q, rig_from_cam_t, ...}}, ...}."),
    ("images", "object", True, "{mode: link|copy|none|source, count}: how images were brought in."),
    ("created", "object", True, "{tool, tool_version, command, time_utc}."),
    ("counts", "object", True, "{frames, locations, sequences, cameras}."),
    ("notes", "array", False, "Findings of the converter worth keeping (warnings, faulty inputs)."),
)


def frame_schema() -> pa.Schema:
    """The Arrow schema of frames.parquet, with units and docs as field metadata."""
    fields = [
        pa.field(c.name, c.type, nullable=c.nullable, metadata={"unit": c.unit, "doc": c.doc})
        for c in FRAME_COLUMNS
    ]
    return pa.schema(fields, metadata={"lsi_schema_version": SCHEMA_VERSION})


def split_schema() -> pa.Schema:
    return pa.schema([
        pa.field("image_id", pa.string(), nullable=False),
        pa.field("split", pa.string(), nullable=False),
    ])


def schema_json() -> dict[str, Any]:
    """Language-neutral form of the schema (what ``lsi schema --json`` prints and schemas/ holds)."""
    return {
        "schema_version": SCHEMA_VERSION,
        "pose_convention": POSE_CONVENTION,
        "frames": [
            {"name": c.name, "arrow_type": str(c.type), "nullable": c.nullable, "unit": c.unit, "doc": c.doc}
            for c in FRAME_COLUMNS
        ],
        "manifest": [
            {"key": k, "json_type": t, "required": r, "doc": d} for k, t, r, d in MANIFEST_FIELDS
        ],
        "splits": {
            "values": list(SPLIT_NAMES),
            "columns": [{"name": f.name, "arrow_type": str(f.type)} for f in split_schema()],
        },
    }


def _fixed_list(arr: np.ndarray, width: int) -> pa.Array:
    arr = np.ascontiguousarray(arr, dtype=np.float64).reshape(-1, width)
    return pa.FixedSizeListArray.from_arrays(pa.array(arr.ravel(), pa.float64()), width)


def build_frames(columns: dict[str, Any], n: int | None = None) -> pa.Table:
    """Build a schema-conforming frame table from a dict of columns.

    Pose columns may be (N, 4) / (N, 3) numpy arrays; other columns any sequence pyarrow accepts.
    Missing nullable columns become null; unknown or missing required columns raise ``KeyError``.
    """
    unknown = set(columns) - set(COLUMNS_BY_NAME)
    if unknown:
        raise KeyError(f"unknown frame columns: {sorted(unknown)}")
    if n is None:
        n = len(next(iter(columns.values()))) if columns else 0
    arrays = []
    for c in FRAME_COLUMNS:
        if c.name not in columns:
            if not c.nullable:
                raise KeyError(f"required frame column missing: {c.name}")
            arrays.append(pa.nulls(n, c.type))
            continue
        value = columns[c.name]
        if c.type == QUAT:
            arr = _fixed_list(np.asarray(value), 4)
        elif c.type == VEC3:
            arr = _fixed_list(np.asarray(value), 3)
        elif isinstance(value, pa.Array | pa.ChunkedArray):
            arr = value.cast(c.type)
        else:
            arr = pa.array(value, c.type)
        if len(arr) != n:
            raise ValueError(f"column {c.name} has {len(arr)} rows, expected {n}")
        arrays.append(arr)
    return pa.Table.from_arrays(arrays, schema=frame_schema())


def pose_arrays(frames: pa.Table) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4) quaternions and (N, 3) centres of a frame table, as float64 numpy arrays (no copy of values)."""
    q = frames.column("world_from_cam_q").combine_chunks().flatten().to_numpy(zero_copy_only=False)
    return q.reshape(-1, 4), centre_array(frames)


def centre_array(frames: pa.Table) -> np.ndarray:
    """(N, 3) camera centres (world_from_cam_t) as float64 numpy; needs no other column."""
    t = frames.column("world_from_cam_t").combine_chunks().flatten().to_numpy(zero_copy_only=False)
    return t.reshape(-1, 3)


def column_array(frames: pa.Table, name: str) -> np.ndarray:
    """A scalar column as numpy (object array for strings, NaN-free only if the column has no nulls)."""
    return frames.column(name).to_numpy(zero_copy_only=False)
