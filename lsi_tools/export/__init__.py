"""``lsi export``: a dataset folder written in other tools' formats, one module per format (``posenet``,
``tum``, ``colmap``, ``kapture``). The whole DEST is written to a temporary sibling and renamed into place;
nothing is replaced unless ``overwrite``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lsi_tools.core.atomic import atomic_dir
from lsi_tools.core.errors import LsiError
from lsi_tools.core.io import Dataset
from lsi_tools.export.colmap import write_colmap
from lsi_tools.export.common import safe_name, safe_relative, source_names, split_groups
from lsi_tools.export.kapture import write_kapture
from lsi_tools.export.posenet import write_posenet
from lsi_tools.export.tum import write_tum

FORMATS = ("posenet", "tum", "colmap", "kapture")


def _sfm(ds: Dataset, tmp: Path, split: str | None, fmt: str) -> list[Path]:
    writer = write_colmap if fmt == "colmap" else write_kapture
    groups, names = split_groups(ds, split), [safe_relative(n) for n in source_names(ds)]
    none_named = all(g is None for g in groups)
    written: list[Path] = []
    for g in dict.fromkeys(groups):
        rows = np.flatnonzero(groups == g)
        label = "all" if none_named else (g or "unassigned")
        written += [p.relative_to(tmp) for p in writer(ds, tmp / safe_name(label, "split"), rows, names)]
    return written


def export_dataset(ds: Dataset, fmt: str, dest: str | Path, split: str | None = None,
                   overwrite: bool = False) -> list[Path]:
    """Write ``ds`` in format ``fmt`` under ``dest``; returns the files written (their final paths)."""
    if fmt not in FORMATS:
        raise LsiError(f"unknown export format {fmt!r} (expected one of {', '.join(FORMATS)})")
    dest = Path(dest)
    with atomic_dir(dest, overwrite) as tmp:
        if fmt == "posenet":
            rels = write_posenet(ds, tmp, split)
        elif fmt == "tum":
            rels = write_tum(ds, tmp, split)
        else:
            rels = _sfm(ds, tmp, split, fmt)
    return [dest / r for r in rels]
