"""Public short name of ``lsi_tools.core.schema``: the frame table, the manifest and their version."""

from lsi_tools.core.schema import (
    COLUMNS_BY_NAME,
    FRAME_COLUMNS,
    MANIFEST_FIELDS,
    POSE_CONVENTION,
    SCHEMA_VERSION,
    SPLIT_NAMES,
    Column,
    build_frames,
    column_array,
    frame_schema,
    pose_arrays,
    schema_json,
    split_schema,
)

__all__ = ["COLUMNS_BY_NAME", "FRAME_COLUMNS", "MANIFEST_FIELDS", "POSE_CONVENTION", "SCHEMA_VERSION",
           "SPLIT_NAMES", "Column", "build_frames", "column_array", "frame_schema", "pose_arrays", "schema_json",
           "split_schema"]
