"""The kapture 1.1 text files under ``sensors/`` (FORMATS.md "kapture text layout"), read strictly.

- ``sensors.txt``: ``sensor_id, name, sensor_type, [params]``; a ``camera``'s params are the COLMAP model name,
  width, height, then the model's parameters (``UNKNOWN_CAMERA``: width and height only). Other sensor types
  (gnss, lidar, wifi, depth, ...) are kept by id only.
- ``rigs.txt``: ``rig_id, sensor_id, qw, qx, qy, qz, tx, ty, tz`` = **sensor_from_rig**.
- ``trajectories.txt``: ``timestamp, device_id, qw, qx, qy, qz, tx, ty, tz`` = **device_from_world**; the
  device is a sensor or a rig.
- ``records_camera.txt``: ``timestamp, device_id, image_path`` (relative to ``sensors/records_data/``).

Lines starting with ``#`` are comments; fields are separated by a comma and optional spaces; timestamps are
integers of a unit the dataset chooses (``to_ns`` converts them, refusing at its line one whose nanoseconds, or
differences of two, would not fit int64: |t| <= 2**62 ns, about 146 years either side of 1970; negative times
are kept). ``rigs.txt`` is a rig configuration and has limit ``yaml_bytes`` (core.limits). Every id must be
known, every key listed once; rotations are unit quaternions within 1e-3 (then normalised), translations and
intrinsics finite, focal lengths and sizes positive.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.core.limits import check_file_size
from lsi_tools.core.numbers import to_float
from lsi_tools.ingest.kit import unit_quaternions
from lsi_tools.ingest.readers.rig_model import COLMAP_PARAMS
from lsi_tools.ingest.readers.text import decode_lines, read_text
from lsi_tools.ingest.readers.text_table import read_table, row_line

QUAT_TOL = 1e-3
MAX_ABS_NS = 1 << 62  # |t| in ns: t * unit and t1 - t2 then both fit int64
ONE_FOCAL = {"SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL", "SIMPLE_RADIAL_FISHEYE", "RADIAL_FISHEYE",
             "SIMPLE_DIVISION", "SIMPLE_FISHEYE"}
CAMERA_TYPES = ("camera", "depth")  # kapture's camera-like sensor types (both carry a camera model)


@dataclass(frozen=True)
class KaptureCamera:
    id: str
    model: str | None            # COLMAP model name; None for UNKNOWN_CAMERA
    width: int
    height: int
    params: tuple[float, ...] | None
    line: int


@dataclass(frozen=True)
class Sensors:
    path: Path
    cameras: dict[str, KaptureCamera]     # sensor_type 'camera' only
    types: dict[str, str]                 # every sensor id -> its sensor_type


@dataclass(frozen=True)
class Poses:
    """Rows of rigs.txt or trajectories.txt: keys, unit quaternions and translations of ``a_from_b``."""

    path: Path
    data: bytes
    key: np.ndarray       # rigs: rig ids; trajectories: int64 timestamps
    device: np.ndarray    # rigs: sensor ids; trajectories: device ids (object arrays)
    q: np.ndarray         # (N, 4) w, x, y, z, unit
    t: np.ndarray         # (N, 3)

    def line(self, i: int) -> int:
        return row_line(self.data, i)


@dataclass(frozen=True)
class RecordsCamera:
    path: Path
    data: bytes
    timestamp: np.ndarray   # (N,) int64
    device: np.ndarray      # (N,) object
    image: np.ndarray       # (N,) object, as written

    def line(self, i: int) -> int:
        return row_line(self.data, i)


def to_ns(path: Path, line: Callable[[int], int], ticks: np.ndarray, unit: str, ns_per_unit: int,
          chosen_by: str) -> np.ndarray:
    """Integer timestamps of ``unit`` -> int64 ns; a value out of range is refused at its line, naming what chose
    the unit (``chosen_by``, e.g. the option: a wrong unit is the usual cause, seconds asked of microseconds)."""
    bound = MAX_ABS_NS // ns_per_unit
    bad = np.flatnonzero((ticks > bound) | (ticks < -bound))
    if len(bad):
        i = int(bad[0])
        raise SourceLayoutError(path, line(i), f"a timestamp within +-{bound:,} {unit} (2**62 ns, about 146 years "
                                f"either side of 1970; the unit {unit} {chosen_by})", f"{int(ticks[i])}")
    return ticks * ns_per_unit


def _size(path: Path, n: int, tok: str, what: str) -> int:
    try:
        v = to_float(tok)  # the one number grammar: '1_0', full-width digits and 'inf' are not sizes
    except ValueError:
        v = float("nan")
    if not (np.isfinite(v) and v > 0 and v == int(v)):
        raise SourceLayoutError(path, n, f"a positive whole {what}", repr(tok))
    return int(v)


def _camera(path: Path, n: int, sid: str, params: list[str]) -> KaptureCamera:
    model = params[0] if params else ""
    if model != "UNKNOWN_CAMERA" and model not in COLMAP_PARAMS:
        raise SourceLayoutError(path, n, "a COLMAP camera model name (PINHOLE, OPENCV, ...) or UNKNOWN_CAMERA",
                                repr(model))
    count = 0 if model == "UNKNOWN_CAMERA" else COLMAP_PARAMS[model]
    if len(params) != 3 + count:
        raise SourceLayoutError(path, n, f"'{model}, width, height' and {count} parameters", f"{len(params) - 3}")
    width, height = _size(path, n, params[1], "width"), _size(path, n, params[2], "height")
    try:
        vals = np.array([to_float(p, finite=False) for p in params[3:]], dtype=np.float64)
    except ValueError:
        raise SourceLayoutError(path, n, f"{count} numbers for {model}", ", ".join(params[3:])) from None
    focals = 1 if model in ONE_FOCAL else 2
    if not np.isfinite(vals).all() or not (vals[:focals] > 0).all():
        raise SourceLayoutError(path, n, f"finite {model} parameters with positive focal length(s)",
                                ", ".join(params[3:]))
    if model == "UNKNOWN_CAMERA":
        return KaptureCamera(sid, None, width, height, None, n)
    return KaptureCamera(sid, model, width, height, tuple(vals.tolist()), n)


def read_sensors(path: Path) -> Sensors:
    if not path.is_file():
        raise SourceLayoutError(path, None, "kapture's sensors/sensors.txt", "no such file")
    cameras: dict[str, KaptureCamera] = {}
    types: dict[str, str] = {}
    first: dict[str, int] = {}
    for n, raw in enumerate(decode_lines(path, read_text(path, "kapture's sensors.txt")), 1):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        fields = [f.strip() for f in s.split(",")]
        if len(fields) < 3 or not fields[0] or not fields[2]:
            raise SourceLayoutError(path, n, "'sensor_id, name, sensor_type, [params]'", repr(s[:80]))
        sid, stype = fields[0], fields[2]
        if any(ord(c) < 32 or ord(c) == 127 for c in sid + stype):
            raise SourceLayoutError(path, n, "a sensor id and type without control characters", repr(s[:80]))
        if sid in first:
            raise SourceLayoutError(path, n, "each sensor id once", f"{sid}, also at line {first[sid]}")
        first[sid] = n
        types[sid] = stype
        if stype in CAMERA_TYPES:
            cam = _camera(path, n, sid, fields[3:])
            if stype == "camera":
                cameras[sid] = cam
    if not types:
        raise SourceLayoutError(path, None, "at least one sensor", "no sensor lines")
    return Sensors(path, cameras, types)


def _poses(path: Path, what: str, kinds: str) -> Poses:
    data = read_text(path, what)
    key, dev, qw, qx, qy, qz, tx, ty, tz = read_table(path, data, kinds, ",", what)
    pose = Poses(path, data, key, dev, np.zeros((len(key), 4)), np.stack([tx, ty, tz], 1))
    norms = unit_quaternions(np.stack([qw, qx, qy, qz], 1), lambda i: (path, pose.line(i)), refuse_above=QUAT_TOL)
    bad = np.flatnonzero(~np.isfinite(pose.t).all(1))
    if len(bad):
        raise SourceLayoutError(path, pose.line(int(bad[0])), "a finite translation tx, ty, tz", "NaN or infinity")
    pose.q[:] = norms.q
    return pose


def _codes(a: np.ndarray) -> np.ndarray:
    """Integer codes of a column (strings dictionary-encoded; integers as they are)."""
    if a.dtype != object:
        return a
    import pyarrow as pa
    import pyarrow.compute as pc

    return pc.dictionary_encode(pa.array(a, pa.string())).indices.to_numpy(zero_copy_only=False).astype(np.int64)


def _refuse_repeats(path: Path, a: np.ndarray, b: np.ndarray, line: Callable[[int], int], what: str) -> None:
    """No (a, b) pair twice; the error names the later line and the first one."""
    ca, cb = _codes(a), _codes(b)
    order = np.lexsort((np.arange(len(ca)), cb, ca))
    same = (ca[order][1:] == ca[order][:-1]) & (cb[order][1:] == cb[order][:-1])
    if not same.any():
        return
    pairs = [(int(order[k]), int(order[k + 1])) for k in np.flatnonzero(same)]
    first, second = min(pairs, key=lambda p: p[1])
    raise SourceLayoutError(path, line(second), what, f"{a[second]}, {b[second]} also at line {line(first)}")


def read_rigs(path: Path, sensors: Sensors | None) -> Poses:
    """sensor_from_rig rows; rig ids must not be sensor ids, members must be sensors (of ``sensors`` when
    given), each in one rig."""
    check_file_size(path, "yaml_bytes", "a kapture rigs.txt (a rig configuration)")
    rigs = _poses(path, "'rig_id, sensor_id, qw, qx, qy, qz, tx, ty, tz' (kapture rigs.txt)", "ssfffffff")
    rig_ids = set(rigs.key.tolist())
    types = sensors.types if sensors is not None else dict.fromkeys(rigs.device.tolist(), "camera")
    clash = [i for i, rig in enumerate(rigs.key.tolist()) if rig in types]
    if clash:
        raise SourceLayoutError(path, rigs.line(clash[0]), "a rig id that is not a sensor id", repr(rigs.key[clash[0]]))
    for i, sid in enumerate(rigs.device.tolist()):
        if sid in rig_ids:
            raise SourceLayoutError(path, rigs.line(i), "a sensor of sensors.txt (nested rigs are not supported)",
                                    f"rig {sid!r}")
        if sid not in types:
            raise SourceLayoutError(path, rigs.line(i), "a sensor id of sensors.txt", repr(sid))
    _refuse_repeats(path, np.zeros(len(rigs.key)), rigs.device, rigs.line, "each sensor in one rig, once")
    return rigs


def read_trajectories(path: Path, devices: set[str]) -> Poses:
    """device_from_world rows; devices must be sensors or rigs, (timestamp, device) listed once."""
    if not path.is_file():
        raise SourceLayoutError(path, None, "kapture's sensors/trajectories.txt", "no such file")
    traj = _poses(path, "'timestamp, device_id, qw, qx, qy, qz, tx, ty, tz' (kapture trajectories.txt)",
                  "isfffffff")
    _known(path, traj.device, devices, traj.line, "a sensor or rig id")
    _refuse_repeats(path, traj.key, traj.device, traj.line, "one pose per timestamp and device")
    return traj


def read_records_camera(path: Path, sensors: Sensors) -> RecordsCamera:
    if not path.is_file():
        raise SourceLayoutError(path, None, "kapture's sensors/records_camera.txt", "no such file")
    data = read_text(path, "kapture's sensors/records_camera.txt")
    ts, dev, image = read_table(path, data, "iss", ",", "'timestamp, device_id, image_path' (kapture)")
    rec = RecordsCamera(path, data, ts, dev, image)
    _known(path, dev, set(sensors.cameras), rec.line, "a camera id of sensors.txt")
    _refuse_repeats(path, ts, dev, rec.line, "one image per timestamp and camera")
    return rec


def _known(path: Path, ids: np.ndarray, known: set[str], line: Callable[[int], int], what: str) -> None:
    import pyarrow as pa
    import pyarrow.compute as pc

    col = pa.array(ids, pa.string())
    if set(pc.unique(col).to_pylist()) <= known:
        return
    i = int(np.flatnonzero(~pc.is_in(col, value_set=pa.array(sorted(known), pa.string())).to_numpy(
        zero_copy_only=False))[0])
    raise SourceLayoutError(path, line(i), what, repr(ids[i]))
