"""``lsi export``: a dataset folder written in other tools' formats, one module per format. The whole DEST is
written to a temporary sibling and renamed into place; nothing is replaced unless ``overwrite``.

- per split group (``DEST/<group>/``): ``colmap`` (pycolmap model with rigs + database), ``kapture`` (1.1);
  ``lamar`` (``DEST/sessions/<group>/``);
- whole dataset: ``posenet``, ``tum``, ``nerfstudio`` (``transforms.json``), ``hloc`` (lists, pairs,
  reference model), ``glb`` (``cameras.glb``).
"""

from __future__ import annotations

import os
import sqlite3
from collections.abc import Callable
from pathlib import Path

import numpy as np

from lsi_tools.core.atomic import atomic_dir
from lsi_tools.core.errors import LsiError
from lsi_tools.core.io import Dataset
from lsi_tools.export.colmap import write_colmap
from lsi_tools.export.common import export_names, safe_name, split_groups
from lsi_tools.export.glb import write_glb
from lsi_tools.export.hloc import write_hloc
from lsi_tools.export.kapture import write_kapture
from lsi_tools.export.lamar import write_lamar
from lsi_tools.export.nerfstudio import write_nerfstudio
from lsi_tools.export.posenet import write_posenet
from lsi_tools.export.tum import write_tum

GroupWriter = Callable[..., list[Path]]
PER_GROUP: dict[str, tuple[GroupWriter, str]] = {
    "colmap": (write_colmap, ""), "kapture": (write_kapture, ""), "lamar": (write_lamar, "sessions")}
WHOLE: dict[str, Callable[[Dataset, Path, str | None], list[Path]]] = {
    "posenet": write_posenet, "tum": write_tum, "nerfstudio": write_nerfstudio, "hloc": write_hloc,
    "glb": write_glb}
FORMATS = ("posenet", "tum", "colmap", "kapture", "nerfstudio", "hloc", "lamar", "glb")


def _per_group(ds: Dataset, tmp: Path, split: str | None, fmt: str, tol_m: float, tol_deg: float) -> list[Path]:
    writer, parent = PER_GROUP[fmt]
    groups, names = split_groups(ds, split), export_names(ds)
    none_named = all(g is None for g in groups)
    written: list[Path] = []
    for g in dict.fromkeys(groups):
        rows = np.flatnonzero(groups == g)
        label = "all" if none_named else (g or "unassigned")
        out = tmp / parent / safe_name(label, "split")
        written += [p.relative_to(tmp) for p in writer(ds, out, rows, names, tol_m, tol_deg)]
    return written


def export_dataset(ds: Dataset, fmt: str, dest: str | Path, split: str | None = None,
                   overwrite: bool = False, rig_tolerance_m: float = 1e-6,
                   rig_tolerance_deg: float = 1e-4) -> list[Path]:
    """Write ``ds`` in format ``fmt`` under ``dest``; returns the files written (their final paths).

    ``rig_tolerance_m`` / ``_deg``: how far a rig may miss an image's pose and still hold the images of a
    capture location in one frame (colmap, kapture, lamar; ``lsi_tools.export.rigs``)."""
    if fmt not in FORMATS:
        raise LsiError(f"unknown export format {fmt!r} (expected one of {', '.join(FORMATS)})")
    dest = Path(dest)
    try:
        with atomic_dir(dest, overwrite) as tmp:
            if fmt in WHOLE:
                rels = WHOLE[fmt](ds, tmp, split)
            else:
                rels = _per_group(ds, tmp, split, fmt, rig_tolerance_m, rig_tolerance_deg)
    except (RuntimeError, sqlite3.Error) as e:  # a native writer's failure (pycolmap's C++, SQLite): no errno
        raise LsiError(f"{dest}: writing {fmt} failed{_why(dest)}: {' '.join(str(e).split())[:300]} (nothing was "
                       "left half-written)") from None
    return [dest / r for r in rels]


def _why(dest: Path) -> str:
    """What a native library's message leaves out ("No registered database factory succeeded" is a full disk)."""
    try:
        st = os.statvfs(dest.parent if str(dest.parent) else ".")
    except OSError:
        return ""
    return " (no space left on the device)" if st.f_bavail * st.f_frsize < (1 << 20) else ""
