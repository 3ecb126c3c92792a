"""Readers of SLAM trajectories (text formats, read fast, refused precisely).

Trajectories, always returned as ``world_from_device`` (rotation + device centre in the world):

- ``tum``: ``t tx ty tz qx qy qz qw`` per line, seconds, world_from_device, quaternion w LAST.
- ``euroc``: ground-truth CSV ``t_ns, p_x, p_y, p_z, q_w, q_x, q_y, q_z[, ...]``, world_from_body, w first.
- ``kapture``: ``trajectories.txt`` rows ``timestamp, device_id, qw, qx, qy, qz, tx, ty, tz`` holding
  **device_from_world**; inverted here.
- ``lamar``: the same file name and columns (plus optional covariance columns) holding **world_from_device**.

kapture and LaMAR timestamps are integers whose unit the file does not state (LaMAR uses microseconds);
the caller passes the unit.

Timestamps are kept as exact int64 nanoseconds; the table parsing is ``text_table``'s.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.core.geometry import invert, quat_normalize
from lsi_tools.ingest.readers.text_table import read_table, row_line

TRAJECTORY_FORMATS = ("tum", "euroc", "kapture", "lamar")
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
    data = Path(path).read_bytes() if data is None else data
    t, x, y, z, qx, qy, qz, qw = read_table(path, data, "tfffffff", " ", "'t tx ty tz qx qy qz qw' (TUM)")
    q, c = _checked(path, data, t, np.stack([qw, qx, qy, qz], 1), np.stack([x, y, z], 1))
    return Trajectory(t, q, c, path, "tum")


def read_euroc(path: Path, data: bytes | None = None) -> Trajectory:
    data = Path(path).read_bytes() if data is None else data
    cols = read_table(path, data, "ifffffff", ",", "'t_ns, px, py, pz, qw, qx, qy, qz, ...' (EuRoC)", extra=12)
    t, x, y, z, qw, qx, qy, qz = cols
    q, c = _checked(path, data, t, np.stack([qw, qx, qy, qz], 1), np.stack([x, y, z], 1))
    return Trajectory(t, q, c, path, "euroc")


def _read_kapture_like(path: Path, data: bytes, fmt: str, device: str | None, unit: str) -> Trajectory:
    what = f"'timestamp, device_id, qw, qx, qy, qz, tx, ty, tz' ({fmt})"
    ts, dev, qw, qx, qy, qz, tx, ty, tz = read_table(path, data, "isfffffff", ",", what, extra=36)
    devices = list(dict.fromkeys(dev.tolist()))
    if device is None:
        if len(devices) > 1:
            raise SourceLayoutError(path, None, "one device (or name one with --device)",
                                    f"devices {', '.join(devices[:6])}")
        device = devices[0]
    rows = np.flatnonzero(dev == device)
    if not len(rows):
        raise SourceLayoutError(path, None, f"poses of device {device!r}", f"devices {', '.join(devices[:6])}")
    times = ts[rows] * NS_PER_UNIT[unit]
    q_file, t_file = np.stack([qw, qx, qy, qz], 1)[rows], np.stack([tx, ty, tz], 1)[rows]
    q_file, t_file = _checked(path, data, times, q_file, t_file, rows)
    if fmt == "kapture":
        q_device_from_world, t_device_from_world = q_file, t_file
        q_world_from_device, centre = invert(q_device_from_world, t_device_from_world)
    else:  # LaMAR: the same columns already hold world_from_device
        q_world_from_device, centre = q_file, t_file
    return Trajectory(times, q_world_from_device, centre, path, fmt, device)


def read_trajectory(path: Path, fmt: str = "auto", device: str | None = None, unit: str = "us") -> Trajectory:
    """Read a trajectory in ``fmt`` (or detect it: see ``detect_trajectory_format``)."""
    path = Path(path)
    if not path.is_file():
        raise SourceLayoutError(path, None, "a trajectory file", "no such file")
    data = path.read_bytes()
    fmt = detect_trajectory_format(path, data) if fmt == "auto" else fmt
    if fmt == "tum":
        return read_tum(path, data)
    if fmt == "euroc":
        return read_euroc(path, data)
    if fmt in ("kapture", "lamar"):
        return _read_kapture_like(path, data, fmt, device, unit)
    raise SourceLayoutError(path, None, f"a trajectory format among {', '.join(TRAJECTORY_FORMATS)}", fmt)


def detect_trajectory_format(path: Path, data: bytes) -> str:
    """kapture files announce themselves ('# kapture format: ...'); a LaMAR trajectories.txt looks the same
    without that line, so a comma file named trajectories.txt without it is ambiguous and refused."""
    lines = data[:4096].splitlines()
    if lines and b"kapture format" in lines[0]:
        return "kapture"
    first = next((ln.strip() for ln in lines if ln.strip() and not ln.lstrip().startswith(b"#")), b"")
    if b"," in first:
        fields = first.split(b",")
        if len(fields) > 1 and not re.fullmatch(rb"\s*[-+0-9.eE]+\s*", fields[1]):
            raise SourceLayoutError(path, None, "--trajectory-format kapture (device_from_world) or lamar "
                                    "(world_from_device): the file does not say which", "a device-id column")
        return "euroc"
    return "tum"
