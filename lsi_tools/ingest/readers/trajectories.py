"""Readers of SLAM trajectories (text formats, read fast, refused precisely).

Trajectories, always returned as ``world_from_device`` (rotation + device centre in the world):

- ``tum``: ``t tx ty tz qx qy qz qw`` per line, seconds, world_from_device, quaternion w LAST.
- ``euroc``: ground-truth CSV ``t_ns, p_x, p_y, p_z, q_w, q_x, q_y, q_z[, ...]``, world_from_body, w first.
- ``kapture``: ``trajectories.txt`` rows ``timestamp, device_id, qw, qx, qy, qz, tx, ty, tz`` holding
  **device_from_world**; inverted here.
- ``lamar``: the same file name and columns (plus optional covariance columns) holding **world_from_device**.
- ``4seasons``: ``GNSSPoses.txt``, ``timestamp_ns, tran_x, tran_y, tran_z, quat_x, quat_y, quat_z, quat_w,
  scale, fusion_quality, v3``: world_from_cam0 (SLAM world), w LAST, commas, integer ns. The scale column is
  not applied here (the poses are returned as the file gives them).

Which format a file is comes from its header, by name (``trajectory_header``): columns are read by name in
any order, and a file whose header or shape fits another format than the chosen one, or several formats,
is refused, never guessed. kapture and LaMAR timestamps are integers whose unit the file does not state
(LaMAR uses microseconds); the caller passes the unit.

Timestamps are kept as exact int64 nanoseconds; the table parsing is ``text_table``'s.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lsi_tools.core.errors import SourceLayoutError, UsageError
from lsi_tools.core.geometry import invert, quat_normalize
from lsi_tools.ingest.readers.text import read_text
from lsi_tools.ingest.readers.text_table import read_table, row_line
from lsi_tools.ingest.readers.trajectory_header import FORMATS, WITH_DEVICE, Layout, trajectory_layout

TRAJECTORY_FORMATS = FORMATS
NS_PER_UNIT = {"s": 1_000_000_000, "ms": 1_000_000, "us": 1_000, "ns": 1}
QUAT_NORM_TOL = 1e-3  # |norm - 1| above this is not a rounded unit quaternion but a wrong value


@dataclass(frozen=True)
class Trajectory:
    times_ns: np.ndarray               # (N,) int64, strictly increasing, nanoseconds on the trajectory clock
    q_world_from_device: np.ndarray    # (N, 4) w, x, y, z, unit
    centre_world: np.ndarray           # (N, 3) device centre = translation of world_from_device
    path: Path
    format: str
    device_id: str | None = None

    @property
    def times_s(self) -> np.ndarray:
        return self.times_ns / 1e9


def _checked(path: Path, data: bytes, times: np.ndarray, q: np.ndarray, c: np.ndarray,
             rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Refuse a non-unit quaternion, a non-finite value or a timestamp that does not increase, naming
    the line (``rows`` maps selected rows back to the file's data rows); returns unit quaternions."""
    def line(i: int) -> int:
        return row_line(data, int(rows[i]) if rows is not None else i)

    norm = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(~(np.abs(norm - 1.0) <= QUAT_NORM_TOL) | ~np.isfinite(c).all(axis=1))
    if len(bad):
        i = int(bad[0])
        raise SourceLayoutError(path, line(i), f"a rotation: a unit quaternion (|norm - 1| <= {QUAT_NORM_TOL:g}) "
                                "and a finite position", f"quaternion norm {norm[i]:.6g}")
    back = np.flatnonzero(~(np.diff(times) > 0))
    if len(back):
        i = int(back[0]) + 1
        raise SourceLayoutError(path, line(i), "timestamps strictly increasing",
                                f"{int(times[i]) / 1e9!r} s after {int(times[i - 1]) / 1e9!r} s")
    return quat_normalize(q), c


def read_tum(path: Path, data: bytes | None = None) -> Trajectory:
    return read_trajectory(path, "tum", data=data)


def read_euroc(path: Path, data: bytes | None = None) -> Trajectory:
    return read_trajectory(path, "euroc", data=data)


def _describe(layout: Layout) -> str:
    names = [""] * layout.width
    for role, i in layout.columns.items():
        names[i] = {"device": "device_id"}.get(role, role)
    shown = (", " if layout.sep == "," else " ").join(n or "_" for n in names)
    return f"{layout.width} columns '{shown}' ({layout.format}" + (
        f", by the header at line {layout.header_line})" if layout.header_line is not None else ")")


def _columns(path: Path, layout: Layout) -> dict[str, np.ndarray]:
    """Every role's column, read as its kind: time 't' (TUM decimal seconds) or 'i', device 's', the rest
    'f'; columns without a role are skipped."""
    kinds = ["x"] * layout.width
    for role, i in layout.columns.items():
        kinds[i] = ("t" if layout.format == "tum" else "i") if role == "t" else "s" if role == "device" else "f"
    cols = read_table(path, layout.data, "".join(kinds), layout.sep, _describe(layout), extra=layout.extra)
    order = sorted(layout.columns, key=layout.columns.__getitem__)
    return dict(zip(order, cols, strict=True))


def _times_ns(path: Path, data: bytes, ticks: np.ndarray, unit: str) -> np.ndarray:
    """Integer ticks of ``unit`` -> int64 ns, refusing (at its line) a value that would wrap."""
    factor = NS_PER_UNIT[unit]
    if factor == 1:
        return ticks
    bad = np.flatnonzero(np.abs(ticks) > np.iinfo(np.int64).max // factor)
    if len(bad):
        i = int(bad[0])
        raise SourceLayoutError(path, row_line(data, i), f"a timestamp in {unit} within the int64 nanosecond "
                                "range (about 292 years of 1970)", str(int(ticks[i])))
    return ticks * factor


def read_trajectory(path: Path, fmt: str = "auto", device: str | None = None, unit: str = "us",
                    data: bytes | None = None) -> Trajectory:
    """Read a trajectory in ``fmt`` (or the one format its header or shape fits: ``trajectory_header``);
    columns named by a header are read by name; a file that another format fits better is refused."""
    path = Path(path)
    if data is None:
        data = read_text(path, "a trajectory file")
    if unit not in NS_PER_UNIT:
        raise SourceLayoutError(path, None, f"a time unit among {', '.join(NS_PER_UNIT)}", unit)
    layout = trajectory_layout(path, data, fmt, unit)
    data = layout.data
    c = _columns(path, layout)
    q = np.stack([c["qw"], c["qx"], c["qy"], c["qz"]], 1)
    xyz = np.stack([c["x"], c["y"], c["z"]], 1)
    if layout.format not in WITH_DEVICE:
        if device is not None:  # a device id only selects rows of kapture/LaMAR files: do not ignore it
            raise UsageError(f"--device {device!r}: {path} is a {layout.format} trajectory of one device; "
                             "--device is for kapture and LaMAR trajectories")
        q, xyz = _checked(path, data, c["t"], q, xyz)
        return Trajectory(c["t"], q, xyz, path, layout.format)
    dev = c["device"]
    devices = list(dict.fromkeys(dev.tolist()))
    if device is None:
        if len(devices) > 1:
            raise SourceLayoutError(path, None, "one device (or name one with --device)",
                                    f"devices {', '.join(devices[:6])}")
        device = devices[0]
    rows = np.flatnonzero(dev == device)
    if not len(rows):
        raise SourceLayoutError(path, None, f"poses of device {device!r}", f"devices {', '.join(devices[:6])}")
    times = _times_ns(path, data, c["t"], unit)[rows]
    q_file, t_file = _checked(path, data, times, q[rows], xyz[rows], rows)
    if layout.format == "kapture":
        q_device_from_world, t_device_from_world = q_file, t_file
        q_world_from_device, centre = invert(q_device_from_world, t_device_from_world)
    else:  # LaMAR: the same columns already hold world_from_device
        q_world_from_device, centre = q_file, t_file
    return Trajectory(times, q_world_from_device, centre, path, layout.format, device)


def detect_trajectory_format(path: Path, data: bytes, unit: str = "us") -> str:
    """The one format ``data`` fits by its header or shape, or a refusal listing the candidates."""
    return trajectory_layout(Path(path), data, "auto", unit).format
