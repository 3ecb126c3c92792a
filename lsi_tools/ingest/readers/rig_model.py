"""The rig every rig reader returns: cameras with ``rig_from_cam``, intrinsics and time offsets, plus the checks
the readers share (a rounded unit quaternion, a rigid 4x4 matrix, unique camera ids)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.core.geometry import matrix_to_quat, orthonormalize, quat_normalize
from lsi_tools.core.limits import limit, refusal
from lsi_tools.ingest.readers.lined import get_field, line_of

QUAT_TOL = 1e-3
MAX_SIDE = 2**31 - 1  # image sides are int32 in the frame table
MATRIX_TOL = 1e-3
COLMAP_PARAMS = {"SIMPLE_PINHOLE": 3, "PINHOLE": 4, "SIMPLE_RADIAL": 4, "RADIAL": 5, "OPENCV": 8,
                 "OPENCV_FISHEYE": 8, "FULL_OPENCV": 12, "FOV": 5, "SIMPLE_RADIAL_FISHEYE": 4,
                 "RADIAL_FISHEYE": 5, "THIN_PRISM_FISHEYE": 12, "RAD_TAN_THIN_PRISM_FISHEYE": 16,
                 "SIMPLE_DIVISION": 4, "DIVISION": 5, "SIMPLE_FISHEYE": 3, "FISHEYE": 4}


@dataclass(frozen=True)
class RigCamera:
    id: str
    q_rig_from_cam: np.ndarray   # (4,) w, x, y, z
    t_rig_from_cam: np.ndarray   # (3,) camera centre in the rig frame, m
    model: str | None = None
    width: int | None = None
    height: int | None = None
    params: tuple[float, ...] | None = None
    time_offset_ms: float = 0.0
    is_ceiling: bool | None = None


@dataclass(frozen=True)
class Rig:
    rig_id: str
    cameras: tuple[RigCamera, ...]
    path: Path
    format: str
    rig_frame: str
    notes: list[str] = field(default_factory=list)

    def camera_ids(self) -> list[str]:
        return [c.id for c in self.cameras]

    def to_json(self) -> dict[str, Any]:
        return {"rig_id": self.rig_id, "source_format": self.format, "rig_frame": self.rig_frame,
                "cameras": {c.id: {"rig_from_cam_q": c.q_rig_from_cam.tolist(),
                                   "rig_from_cam_t": c.t_rig_from_cam.tolist(), "model": c.model,
                                   "width": c.width, "height": c.height,
                                   "params": list(c.params) if c.params is not None else None,
                                   "time_offset_ms": c.time_offset_ms, "is_ceiling": c.is_ceiling}
                            for c in self.cameras}}


def unit_quat(path: Path, line: int | None, q: np.ndarray) -> np.ndarray:
    norm = float(np.linalg.norm(q))
    if not abs(norm - 1.0) <= QUAT_TOL:
        raise SourceLayoutError(path, line, f"a rotation quaternion (|norm - 1| <= {QUAT_TOL:g})", f"norm {norm:.6g}")
    return quat_normalize(q)[0]


def rigid_matrix(path: Path, obj: Any, key: str) -> tuple[np.ndarray, np.ndarray]:
    """(q, t) of a 4x4 row-major rigid transform (Kalibr's T_*), refusing a non-rotation."""
    q, t = rigid_matrices(path, [obj], key)
    return q[0], t[0]


def rigid_matrices(path: Path, objs: list[Any], key: str) -> tuple[np.ndarray, np.ndarray]:
    """(q (N, 4), t (N, 3)) of the 4x4 transform ``key`` of each mapping in ``objs``, checked in one batch (a rig
    of a thousand cameras is one SVD call, not a thousand); the first bad one is refused at its line."""
    mats = np.empty((len(objs), 4, 4))
    for i, obj in enumerate(objs):
        rows = get_field(path, obj, key, list, "a 4x4 matrix")
        if len(rows) != 4 or not all(isinstance(r, list) and len(r) == 4 and all(
                isinstance(x, int | float) for x in r) for r in rows):
            raise SourceLayoutError(path, line_of(obj, key), f"{key!r}: a 4x4 matrix of numbers", repr(rows)[:60])
        mats[i] = rows
    bad = np.flatnonzero(~np.isfinite(mats).all(axis=(1, 2)))
    if len(bad):
        obj = objs[int(bad[0])]
        rows = obj[key]
        r = int(np.flatnonzero(~np.isfinite(mats[bad[0]]).all(axis=1))[0])
        raise SourceLayoutError(path, line_of(rows, r), f"{key!r}: a 4x4 matrix of finite numbers",
                                f"row {r + 1} {rows[r]!r}"[:60])
    rot, dev = orthonormalize(mats[:, :3, :3])
    bad = np.flatnonzero(~(dev <= MATRIX_TOL) | ~np.isclose(mats[:, 3], [0, 0, 0, 1]).all(axis=1))
    if len(bad):
        i = int(bad[0])
        raise SourceLayoutError(path, line_of(objs[i], key), f"{key!r}: a rotation (entries within {MATRIX_TOL:g} "
                                "of an orthonormal matrix with det +1) and a last row 0 0 0 1",
                                f"deviation {dev[i]:.3g}")
    return matrix_to_quat(rot), mats[:, :3, 3].copy()


def check_camera_count(path: Path, line: int | None, n: int) -> None:
    """Refuse a rig of more cameras than limit ``cameras`` before any work is done per camera."""
    if n > limit("cameras"):
        raise SourceLayoutError(path, line, f"a rig of at most {limit('cameras'):,} cameras",
                                refusal("cameras", f"{n:,} cameras"))


def check_unique_ids(path: Path, ids: list[str], lines: list[int | None]) -> None:
    seen: set[str] = set()
    for i, line in zip(ids, lines, strict=True):
        if i in seen:
            raise SourceLayoutError(path, line, "unique camera ids", f"{i!r} twice")
        seen.add(i)
