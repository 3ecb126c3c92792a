"""The text files of a 4Seasons recording and its calibration folder (FORMATS.md "4Seasons"), read strictly.

- ``undistorted_calib_0.txt`` / ``_1.txt``: ``Pinhole fx fy cx cy 0 0 0 0``, ``W H``, ``crop``, ``W H`` (the
  rectified cameras: no distortion, the same size before and after; pixels).
- ``undistorted_calib_stereo.txt``: a 4x4 rigid matrix, **cam1_from_cam0** (identity rotation, x = -0.30 m:
  cam1 sits 0.30 m to the right of cam0).
- ``Transformations.txt``: blocks ``# NAME: translation vector, rotation quaternion`` + one line
  ``tx,ty,tz,qx,qy,qz,qw`` (w LAST), and ``# GNSS scale`` + one number.
- ``GNSSPoses.txt``: comma separated, the header names the columns (``# timestamp_ns, tran_x, tran_y, tran_z,
  quat_x, quat_y, quat_z, quat_w, scale, ...``: read by name, w LAST); world_from_cam0 in the SLAM world.
- ``result.txt``: ``t_s tx ty tz qx qy qz qw`` (seconds, w LAST): VIO world_from_cam0.
- ``times.txt``: ``frame_id_ns t_s exposure``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.core.geometry import matrix_to_quat, orthonormalize
from lsi_tools.ingest.kit import unit_quaternions
from lsi_tools.ingest.readers.text import decode_lines, parse_number, read_text, split_fields
from lsi_tools.ingest.readers.text_table import read_table

QUAT_TOL = 1e-3
MATRIX_TOL = 1e-6
GNSS_COLUMNS = ("timestamp_ns", "tran_x", "tran_y", "tran_z", "quat_x", "quat_y", "quat_z", "quat_w")


@dataclass(frozen=True)
class Pinhole:
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int


@dataclass(frozen=True)
class Timed:
    """Poses keyed by integer nanoseconds: world_from_cam0 rotation (unit, w first) and the camera centre."""

    path: Path
    times_ns: np.ndarray
    q_world_from_cam0: np.ndarray
    centre: np.ndarray
    lines: np.ndarray          # 1-based line of each row
    scale: np.ndarray | None = None


def _need(path: Path) -> bytes:
    return read_text(path, f"the 4Seasons file {path.name}")


def read_pinhole(path: Path) -> Pinhole:
    lines = [split_fields(ln) for ln in decode_lines(path, _need(path))]
    lines += [[]] * (4 - len(lines))
    head = lines[0]
    if len(head) != 9 or head[0] != "Pinhole":
        raise SourceLayoutError(path, 1, "'Pinhole fx fy cx cy 0 0 0 0'", repr(" ".join(head)[:60]))
    nums = [parse_number(v, path, 1, name) for v, name in zip(head[1:], ("fx", "fy", "cx", "cy", *["k"] * 4),
                                                               strict=True)]
    if any(nums[4:]):
        raise SourceLayoutError(path, 1, "no distortion (an undistorted calibration: four zeros)", " ".join(head[5:]))
    if not (nums[0] >= 1 and nums[1] >= 1 and nums[2] > 0 and nums[3] > 0):
        raise SourceLayoutError(path, 1, "fx, fy, cx, cy in pixels (positive; fx, fy >= 1)", " ".join(head[1:5]))
    sizes = []
    for k in (1, 3):
        tok = lines[k]
        if len(tok) != 2 or not all(t.isascii() and t.isdigit() and len(t) <= 9 and int(t) > 0 for t in tok):
            raise SourceLayoutError(path, k + 1, "the image size 'W H'", repr(" ".join(tok)))
        sizes.append((int(tok[0]), int(tok[1])))
    if lines[2] != ["crop"] or sizes[0] != sizes[1]:
        raise SourceLayoutError(path, 3, "'crop' and the same size before and after (rectified images)",
                                f"{' '.join(lines[2])!r}, {sizes[0]} -> {sizes[1]}")
    return Pinhole(nums[0], nums[1], nums[2], nums[3], sizes[0][0], sizes[0][1])


def read_stereo(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """cam1_from_cam0 as (q w, x, y, z; t)."""
    lines = [(n, split_fields(ln)) for n, ln in enumerate(decode_lines(path, _need(path)), 1) if ln.strip()]
    if len(lines) != 4 or any(len(t) != 4 for _, t in lines):
        raise SourceLayoutError(path, lines[0][0] if lines else None, "a 4x4 matrix (4 lines of 4 numbers)",
                                f"{len(lines)} non-empty lines")
    m = np.array([[parse_number(v, path, n, "a matrix entry") for v in t] for n, t in lines])
    r, err = orthonormalize(m[None, :3, :3])
    if err[0] > MATRIX_TOL or np.linalg.det(m[:3, :3]) <= 0 or not np.allclose(m[3], [0, 0, 0, 1]):
        raise SourceLayoutError(path, lines[0][0], f"a rigid transform (rotation within {MATRIX_TOL:g}, last row "
                                "0 0 0 1)", f"rotation error {err[0]:.3g}")
    return matrix_to_quat(r)[0], m[:3, 3].copy()


def _at(path: Path, line: int) -> Callable[[int], tuple[Path, int]]:
    return lambda i: (path, line)


def read_transformations(path: Path) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], float]:
    """{name: (q w, x, y, z; t)} of every transform block, and the GNSS scale."""
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    first: dict[str, int] = {}
    scale: float | None = None
    name: tuple[str, int] | None = None
    for n, raw in enumerate(decode_lines(path, _need(path)), 1):
        s = raw.strip()
        if not s:
            continue
        if s.startswith("#"):
            if name is not None:
                raise SourceLayoutError(path, n, f"the values of block {name[0]!r} (line {name[1]})", repr(s[:60]))
            label = s.lstrip("#").split(":", 1)[0].strip()
            if label in first:
                raise SourceLayoutError(path, n, "each block once", f"{label}, also at line {first[label]}")
            first[label] = n
            name = (label, n)
            continue
        if name is None:
            raise SourceLayoutError(path, n, "a '# NAME: ...' line before the values", repr(s[:60]))
        vals = [parse_number(v.strip(" \t"), path, n, name[0]) for v in s.split(",")]
        if name[0] == "GNSS scale":
            if len(vals) != 1 or not vals[0] > 0:
                raise SourceLayoutError(path, n, "one positive GNSS scale", s[:60])
            scale = vals[0]
        else:
            if len(vals) != 7:
                raise SourceLayoutError(path, n, f"7 values 'tx,ty,tz,qx,qy,qz,qw' for {name[0]}", f"{len(vals)}")
            q = unit_quaternions(np.array([vals[6], *vals[3:6]]), _at(path, n), refuse_above=QUAT_TOL)
            out[name[0]] = (q.q[0], np.array(vals[:3]))
        name = None
    missing = [k for k in ("transform_S_AS", "transform_w_gpsw", "transform_e_gpsw") if k not in out]
    missing += [] if scale is not None else ["GNSS scale"]
    if missing or scale is None:
        raise SourceLayoutError(path, None, "the blocks transform_S_AS, transform_w_gpsw, transform_e_gpsw and "
                                "GNSS scale", "no " + ", ".join(missing))
    return out, scale


def _timed(path: Path, data: bytes, ts: np.ndarray, q_xyzw: np.ndarray, c: np.ndarray,
           scale: np.ndarray | None = None) -> Timed:
    lines = _data_lines(data)
    q = unit_quaternions(q_xyzw[:, [3, 0, 1, 2]], lambda i: (path, int(lines[i])), refuse_above=QUAT_TOL).q
    bad = np.flatnonzero(~np.isfinite(c).all(1))
    if len(bad):
        raise SourceLayoutError(path, int(lines[bad[0]]), "a finite position", "NaN or infinity")
    back = np.flatnonzero(np.diff(ts) <= 0)
    if len(back):
        raise SourceLayoutError(path, int(lines[back[0] + 1]), "timestamps strictly increasing",
                                f"{ts[back[0] + 1]} after {ts[back[0]]}")
    return Timed(path, ts, q, c, lines, scale)


def _data_lines(data: bytes) -> np.ndarray:
    """1-based numbers of the lines that are neither empty nor '#' comments (rows of read_table)."""
    return np.array([n for n, ln in enumerate(data.splitlines(), 1) if ln.strip() and not ln.strip().startswith(b"#")],
                    dtype=np.int64)


def read_gnss_poses(path: Path) -> Timed:
    """GNSSPoses.txt by its header (the first non-empty line, with or without a leading '#')."""
    data = _need(path)
    start = len(data) - len(data.lstrip())
    head = data[start:].split(b"\n", 1)[0]
    names = [f.strip().lower() for f in head.decode("utf-8", "replace").lstrip("# \t").split(",")]
    missing = [c for c in GNSS_COLUMNS if c not in names]
    if missing or len(set(names)) != len(names):
        raise SourceLayoutError(path, data[:start].count(b"\n") + 1, "a header naming " + ", ".join(GNSS_COLUMNS)
                                + " once each", repr(head.decode("utf-8", "replace")[:80]))
    if not head.startswith(b"#"):  # make the header a comment for the table reader
        data = data[:start] + b"#" + data[start:]
    kinds = "".join("i" if c == "timestamp_ns" else "f" if c in GNSS_COLUMNS or c == "scale" else "s"
                    for c in names)
    cols = dict(zip(names, read_table(path, data, kinds, ",", f"{len(names)} fields: {', '.join(names)}"),
                    strict=True))
    pick = [cols[c] for c in GNSS_COLUMNS]
    return _timed(path, data, pick[0], np.stack(pick[4:8], 1), np.stack(pick[1:4], 1), cols.get("scale"))


def read_vio(path: Path) -> Timed:
    data = _need(path)
    t, x, y, z, qx, qy, qz, qw = read_table(path, data, "tfffffff", " ", "'t_s tx ty tz qx qy qz qw' (result.txt)")
    return _timed(path, data, t, np.stack([qx, qy, qz, qw], 1), np.stack([x, y, z], 1))


def read_times(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(frame ids in ns, times in ns from t_s, 1-based lines); ids strictly increasing, t_s within 1 us."""
    data = _need(path)
    ids, t_ns = read_table(path, data, "it", " ", "'frame_id_ns t_s exposure' (times.txt)", extra=1)
    lines = _data_lines(data)
    bad = np.flatnonzero(np.abs(ids - t_ns) > 1000)
    if len(bad):
        raise SourceLayoutError(path, int(lines[bad[0]]), "t_s equal to frame_id_ns / 1e9 (within 1 us)",
                                f"{ids[bad[0]]} and {t_ns[bad[0]]} ns")
    back = np.flatnonzero(np.diff(ids) <= 0)
    if len(back):
        raise SourceLayoutError(path, int(lines[back[0] + 1]), "frame ids strictly increasing", str(ids[back[0] + 1]))
    return ids, t_ns, lines
