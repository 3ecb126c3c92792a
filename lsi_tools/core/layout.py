"""How the tables of a dataset folder lie on disk, so that query engines (DuckDB, Polars, Spark) can skip data.

- ``frames.parquet``: rows sorted by ``FRAME_ORDER`` = (scene, sequence, location_id, camera_id, image_id);
  image_id is unique, so the order is total and the same frames always give the same file. Row groups of at
  most ``ROW_GROUP_ROWS`` (128Ki) rows, each with min/max statistics of every column, and the sort recorded in
  the row-group metadata (Parquet ``sorting_columns``). A filter on scene or sequence then reads only the row
  groups that can hold them, and a filter on location_id within one sequence likewise.
- ``splits/NAME.parquet``: rows sorted by image_id (a split file stands alone: it is written without needing
  the frame table's order, and a lookup or join by image_id prunes on it); the same row-group size.

Sorting is skipped when the rows are already in order (a linear check), which is the common case: the
converters emit rows scene by scene and sequence by sequence. Writing a table read back from a dataset
folder gives the same bytes again (same order, same row groups, same options).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

FRAME_ORDER = ("scene", "sequence", "location_id", "camera_id", "image_id")
SPLIT_ORDER = ("image_id",)
ROW_GROUP_ROWS = 131_072


def in_order(table: pa.Table, keys: tuple[str, ...]) -> bool:
    """Whether the rows are in strictly increasing lexicographic order of ``keys`` (byte order of the UTF-8
    strings, as Arrow and DuckDB sort them); the last key must be unique for this to hold."""
    n = table.num_rows
    if n < 2:
        return True
    ok: pa.ChunkedArray | pa.Array | None = None
    for name in reversed(keys):  # ok_k = a_k < b_k or (a_k == b_k and ok_{k+1}); the last key must increase
        col = table.column(name).combine_chunks()
        a, b = col.slice(0, n - 1), col.slice(1)
        lt = pc.less(a, b)
        ok = lt if ok is None else pc.or_(lt, pc.and_(pc.equal(a, b), ok))
    return bool(pc.all(pc.fill_null(ok, False)).as_py())


def ordered(table: pa.Table, keys: tuple[str, ...]) -> pa.Table:
    """``table`` sorted by ``keys`` (ascending), or ``table`` itself when it already is."""
    if in_order(table, keys):
        return table
    order = pc.sort_indices(table, sort_keys=[(k, "ascending") for k in keys])
    return table.take(order)


def write_table(table: pa.Table, path: str | Path, keys: tuple[str, ...], **options: object) -> None:
    """Write ``table`` (already ``ordered``) in row groups of ``ROW_GROUP_ROWS`` with statistics and its sort
    order recorded."""
    names = table.column_names
    sorting = [pq.SortingColumn(names.index(k)) for k in keys]
    pq.write_table(table, path, row_group_size=ROW_GROUP_ROWS, write_statistics=True, sorting_columns=sorting,
                   **options)  # type: ignore[arg-type]


def row_group_rows(path: str | Path) -> np.ndarray:
    """Rows of each row group of a Parquet file (for tests and benchmarks)."""
    md = pq.ParquetFile(path).metadata
    return np.array([md.row_group(i).num_rows for i in range(md.num_row_groups)], dtype=np.int64)
