"""The checked way in: every command that uses a dataset (split, export, prepare, train, evaluate) reads it
here, so a broken or foreign file is refused with its name before any work, never half-used.

``open_dataset`` = ``read_dataset`` + the manifest's keys and types + the frame table's schema and values
(the same checks that make ``lsi validate`` fail). With ``columns`` it reads only those (and image_id, which
every message names) and checks exactly what it read: their types and values, and the intrinsics when all
of their columns are among them. ``open_split`` = ``read_split`` + a split table of string
ids and known labels, every id a frame, and the frames.parquet it was made for (its recorded checksum).
``lsi validate`` itself reads without these checks: it reports them instead.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from lsi_tools.core.checks import check_frames, check_manifest, check_split_info, split_rows
from lsi_tools.core.errors import LsiError, ValidationError
from lsi_tools.core.intrinsics import check_intrinsics
from lsi_tools.core.io import FRAMES, Dataset, file_sha256, read_dataset, read_split

log = logging.getLogger(__name__)


INTRINSICS_COLUMNS = ("camera_model", "params", "width", "height")


def open_dataset(root: str | Path, columns: Sequence[str] | None = None) -> Dataset:
    """The dataset at ``root``, refused (ValidationError naming the folder) if its manifest or frames are broken.

    ``columns``: read only these frame columns (plus image_id) and check only them.
    """
    if columns is not None:
        columns = list(dict.fromkeys(["image_id", *columns]))
    ds = read_dataset(root, columns)
    found = check_manifest(ds.manifest)
    if not any(f.level == "error" for f in found):
        found += check_frames(ds.frames, columns)
        if not any(f.code in ("missing-column", "column-type") for f in found) and (
                columns is None or set(INTRINSICS_COLUMNS) <= set(columns)):
            found += check_intrinsics(ds.frames)
    problems = [f.message for f in found if f.level == "error"]
    if not problems and not ds.frames.num_rows:
        problems.append("frames.parquet: no frames")
    if problems:  # one line: the first problem, and where to see them all
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise LsiError(f"{ds.root}: not a valid dataset: {problems[0]}{more}; 'lsi validate {ds.root}' lists "
                       "every problem")
    log.info("read %s: %d frames, %d columns (checked)", ds.root, ds.frames.num_rows, ds.frames.num_columns)
    return ds


def open_split(ds: Dataset, name: str) -> tuple[pa.Table, dict[str, Any]]:
    """Split ``name`` of ``ds``: refused if foreign, broken, naming unknown images, or made for other frames."""
    table, info, _ = open_split_rows(ds, name)
    return table, info


def open_split_rows(ds: Dataset, name: str) -> tuple[pa.Table, dict[str, Any], np.ndarray]:
    """``open_split`` and, from the same lookup, the row in ``ds.frames`` of every split row."""
    table, info = read_split(ds.root, name)
    where = f"{ds.root}/splits/{name}.parquet"
    problems, rows = split_rows(table, ds.frames)
    problems = problems + (check_split_info(info) if info is not None else [])
    if problems or rows is None:
        raise ValidationError([f"{where}: {p}" for p in problems])
    if not isinstance(info, dict) or info.get("name") != name:
        raise LsiError(f"{where}: not a split lsi wrote (no lsi_split metadata naming it {name!r}); make it with "
                       f"'lsi split {ds.root} --name {name} ...'")
    if made_for_other_frames(ds.root, info):
        raise LsiError(f"{where}: made for another frames.parquet than the one in {ds.root} (converted again "
                       f"since?); make the split again with 'lsi split {ds.root} --name {name} ...'")
    log.info("read %s: %d images (checked)", where, table.num_rows)
    return table, info, rows


def made_for_other_frames(root: str | Path, info: dict[str, Any]) -> bool:
    """Whether split metadata ``info`` records a frames.parquet checksum that is not that of ``root``'s."""
    dataset = info.get("dataset")
    made_for = dataset.get("frames_sha256") if isinstance(dataset, dict) else None
    return made_for is not None and made_for != file_sha256(Path(root, FRAMES))


def frame_rows(frames: pa.Table, split_table: pa.Table) -> np.ndarray:
    """For every row of the split table, its row in ``frames`` (one hash lookup of all ids)."""
    import pyarrow.compute as pc

    rows = pc.index_in(split_table.column("image_id"), value_set=frames.column("image_id"))
    if rows.null_count:
        raise LsiError(f"the split names {rows.null_count} image_id(s) that frames.parquet does not have "
                       "(was the dataset converted again after the split was made?)")
    return rows.to_numpy(zero_copy_only=False).astype(np.int64)


def select_split(frames: pa.Table, split_table: pa.Table, parts: Sequence[str]) -> np.ndarray:
    """Row indices into ``frames`` of the images whose split label is in ``parts`` (in frames order)."""
    import pyarrow.compute as pc

    labels = split_table.filter(pc.is_in(split_table.column("split"), value_set=pa.array(list(parts))))
    return np.sort(frame_rows(frames, labels))
