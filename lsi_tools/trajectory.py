"""Readers of SLAM trajectories and timestamped image lists (text formats, read fast, refused precisely).

Trajectories, always returned as ``world_from_device`` (rotation + device centre in the world):

- ``tum``: ``t tx ty tz qx qy qz qw`` per line, seconds, world_from_device, quaternion w LAST.
- ``euroc``: ground-truth CSV ``t_ns, p_x, p_y, p_z, q_w, q_x, q_y, q_z[, ...]``, world_from_body, w first.
- ``kapture``: ``trajectories.txt`` rows ``timestamp, device_id, qw, qx, qy, qz, tx, ty, tz`` holding
  **device_from_world**; inverted here.
- ``lamar``: the same file name and columns (plus optional covariance columns) holding **world_from_device**.

kapture and LaMAR timestamps are integers whose unit the file does not state (LaMAR uses microseconds);
the caller passes the unit. Image lists:

- ``timestamp_s camera_id path`` per line (path = the rest of the line, relative to the list's folder);
- EuRoC ``cam*/data.csv`` rows ``t_ns,filename``; the image is ``cam*/data/filename`` and the camera id
  is the ``cam*`` folder name. Pass one data.csv or the folder holding the cam* folders.

Timestamps are kept as exact int64 nanoseconds (decimal seconds are parsed digit by digit): epoch
seconds in a float64 keep only about 0.2 us. Lines that are empty or start with ``#`` are skipped
everywhere. A parse goes through pyarrow's CSV reader first (fast); when that refuses the text, a
line-by-line reader finds the exact line and says what was expected, or accepts layouts the fast path
cannot (several spaces, tabs, spaces in paths).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lsi_tools.errors import SourceLayoutError
from lsi_tools.geometry import invert, quat_normalize

TRAJECTORY_FORMATS = ("tum", "euroc", "kapture", "lamar")
NS_PER_UNIT = {"s": 1_000_000_000, "ms": 1_000_000, "us": 1_000, "ns": 1}
QUAT_NORM_TOL = 1e-3  # |norm - 1| above this is not a rounded unit quaternion but a wrong value
_COMMENT = re.compile(rb"(?m)^[ \t]*#[^\n]*")
_RUN_WS = re.compile(rb"[ \t]+")
_EDGE_WS = re.compile(rb"(?m)^ | (?=\r?$)")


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


@dataclass(frozen=True)
class ImageList:
    times_ns: np.ndarray    # (M,) int64, image clock, nanoseconds
    camera: np.ndarray      # (M,) camera ids (object array of str)
    rel_path: np.ndarray    # (M,) paths relative to ``root`` (object array of str)
    root: Path
    files: tuple[Path, ...]  # the list file(s)
    file_index: np.ndarray  # (M,) which of ``files`` each row came from
    row: np.ndarray         # (M,) data-row index inside that file (``line_of`` turns it into a line)

    @property
    def times_s(self) -> np.ndarray:
        return self.times_ns / 1e9

    def line_of(self, i: int) -> tuple[Path, int]:
        path = self.files[int(self.file_index[i])]
        return path, row_line(path.read_bytes(), int(self.row[i]))


# --------------------------------------------------------------------------- generic table parsing
def row_line(data: bytes, row: int) -> int:
    """1-based line number of data row ``row`` (rows skip empty and '#' lines). Used only on errors."""
    seen = -1
    for n, line in enumerate(data.splitlines(), 1):
        s = line.strip()
        if s and not s.startswith(b"#"):
            seen += 1
            if seen == row:
                return n
    return n if data else 1


def _strip_comments(data: bytes) -> bytes:
    """Drop '#' lines. Headers are the common case and are cut off directly; a regex over a whole
    60 MB file costs more than parsing it."""
    start = 0
    while data.startswith(b"#", start) or data.startswith(b"\n", start):
        nl = data.find(b"\n", start)
        start = len(data) if nl < 0 else nl + 1
    body = data[start:] if start else data
    return _COMMENT.sub(b"", body) if b"#" in body else body


def _fast_table(data: bytes, kinds: str, sep: str) -> list[np.ndarray] | None:
    """Columns by pyarrow (kinds: f float64, i int64, s string, t decimal seconds -> int64 ns), or None
    when it cannot read the text."""
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.csv as pcsv

    text = _strip_comments(data)
    if sep == " " and (b"\t" in text or b"  " in text or b" \n" in text or text.startswith(b" ")):
        if "s" in kinds:  # a string field (a path) may hold spaces of its own: leave it to the line reader
            return None
        text = _EDGE_WS.sub(b"", _RUN_WS.sub(b" ", text))   # numbers only: any run of blanks is one separator
    types = {"f": pa.float64(), "i": pa.int64(), "s": pa.string(), "t": pa.string()}
    names = [f"c{i}" for i in range(len(kinds))]
    try:
        t = pcsv.read_csv(pa.py_buffer(text),
                          read_options=pcsv.ReadOptions(column_names=names, block_size=1 << 24),
                          parse_options=pcsv.ParseOptions(delimiter=sep, quote_char=False),
                          convert_options=pcsv.ConvertOptions(column_types=dict(zip(names, map(types.get, kinds),
                                                                                       strict=True))))
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return None
    cols = []
    for name, k in zip(names, kinds, strict=True):
        c = t.column(name)
        if c.null_count:
            return None
        if k == "s":
            cols.append(pc.utf8_trim_whitespace(c).to_numpy(zero_copy_only=False))
        elif k == "t":
            ns = _decimal_seconds_to_ns(c)
            if ns is None:
                return None
            cols.append(ns)
        else:
            cols.append(c.to_numpy())
    return cols


def _slow_table(path: Path, data: bytes, kinds: str, sep: str, what: str, extra_ok: bool) -> list[np.ndarray]:
    """Line-by-line reader: the reference behaviour, with the exact line of the first bad row."""
    conv: dict[str, Callable[[str], object]] = {"f": float, "i": int, "s": str, "r": str, "t": _seconds_to_ns}
    rows: list[list[object]] = []
    for n, raw in enumerate(data.decode("utf-8", errors="replace").splitlines(), 1):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        if kinds.endswith("r"):
            parts = s.split(None, len(kinds) - 1)
        else:
            parts = [p.strip() for p in (s.split(",") if sep == "," else s.split())]
        if len(parts) < len(kinds) or (len(parts) > len(kinds) and not extra_ok):
            raise SourceLayoutError(path, n, what, f"{len(parts)} fields: {s[:80]!r}")
        try:
            rows.append([conv[k](p) for k, p in zip(kinds, parts, strict=False)])
        except ValueError:
            raise SourceLayoutError(path, n, what, repr(s[:80])) from None
    if not rows:
        raise SourceLayoutError(path, None, what, "no data rows")
    dtypes = {"f": np.float64, "i": np.int64, "s": object, "r": object, "t": np.int64}
    return [np.array([r[j] for r in rows], dtype=dtypes[k]) for j, k in enumerate(kinds)]


def _seconds_to_ns(text: str) -> int:
    """Decimal seconds -> integer nanoseconds, exactly (a float64 of epoch seconds keeps only ~0.2 us)."""
    from decimal import ROUND_HALF_UP, Decimal, InvalidOperation

    try:
        d = Decimal(text.strip())
    except InvalidOperation:
        raise ValueError(text) from None
    if not d.is_finite():
        raise ValueError(text)
    return int((d * 1_000_000_000).to_integral_value(rounding=ROUND_HALF_UP))


def _decimal_seconds_to_ns(col: object) -> np.ndarray | None:
    """Vectorised ``_seconds_to_ns`` for plain decimals ('123.456'); None if any value is another shape."""
    import pyarrow as pa
    import pyarrow.compute as pc

    s = col  # from a single-space table: no whitespace inside a field (anything odd fails the casts below)
    if pc.any(pc.match_substring(s, "-")).as_py():  # the split below would get the sign of the fraction wrong
        return None
    dotted = pc.match_substring(s, ".")
    if not pc.all(dotted).as_py():
        s = pc.if_else(dotted, s, pc.binary_join_element_wise(s, ".", ""))
    parts = pc.split_pattern(s, ".", max_splits=1)
    try:  # a cast refuses anything but digits ('1e9', '', 'nan'): the line-by-line reader takes over
        whole = pc.cast(pc.list_element(parts, 0), pa.int64()).to_numpy()
        frac = pc.utf8_slice_codeunits(pc.utf8_rpad(pc.list_element(parts, 1), 10, "0"), 0, 10)
        tenth_ns = pc.cast(frac, pa.int64()).to_numpy()   # 10 digits: round the 10th like Decimal does
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return None
    if (tenth_ns < 0).any():  # '1.+5': a sign after the point
        return None
    return whole * 1_000_000_000 + (tenth_ns + 5) // 10


def read_table(path: Path, data: bytes, kinds: str, sep: str, what: str, extra: int = 0) -> list[np.ndarray]:
    """The first ``len(kinds)`` columns of a text table; ``extra`` optional trailing columns are ignored
    (the fast path is only tried for the exact width, then for each extra width)."""
    if "r" not in kinds:
        for width in range(len(kinds), len(kinds) + extra + 1):
            cols = _fast_table(data, kinds + "f" * (width - len(kinds)), sep)
            if cols is not None and len(cols[0]):
                return cols[: len(kinds)]
    elif sep == " ":
        cols = _fast_table(data, kinds.replace("r", "s"), sep)
        if cols is not None and len(cols[0]):
            return cols
    return _slow_table(path, data, kinds, sep, what, extra_ok=extra > 0)


# --------------------------------------------------------------------------- trajectories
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


# --------------------------------------------------------------------------- image lists
def read_image_list(path: Path) -> ImageList:
    """``timestamp_s camera_id path`` lines, an EuRoC ``cam*/data.csv``, or a folder of ``cam*/data.csv``."""
    path = Path(path)
    if path.is_dir():
        files = sorted(path.glob("cam*/data.csv"))
        if not files:
            raise SourceLayoutError(path, None, "an image list file or a folder with cam*/data.csv", "neither")
        return _read_euroc_lists(path, tuple(files))
    if not path.is_file():
        raise SourceLayoutError(path, None, "an image list file", "no such file")
    if path.name == "data.csv":
        return _read_euroc_lists(path.parent.parent, (path,))
    data = path.read_bytes()
    t, cam, rel = read_table(path, data, "tsr", " ", "'timestamp_s camera_id path'")
    n = len(t)
    return ImageList(t, cam, rel, path.parent, (path,), np.zeros(n, np.int32), np.arange(n))


def _read_euroc_lists(root: Path, files: tuple[Path, ...]) -> ImageList:
    ts, cams, rels, fidx, rows = [], [], [], [], []
    for k, f in enumerate(files):
        ns, name = read_table(f, f.read_bytes(), "is", ",", "'t_ns,filename' (EuRoC data.csv)")
        cam = f.parent.name
        ts.append(ns)
        cams.append(np.full(len(ns), cam, dtype=object))
        rels.append(np.array([f"{cam}/data/{x}" for x in name.tolist()], dtype=object))
        fidx.append(np.full(len(ns), k, np.int32))
        rows.append(np.arange(len(ns)))
    return ImageList(np.concatenate(ts), np.concatenate(cams), np.concatenate(rels), root, files,
                     np.concatenate(fidx), np.concatenate(rows))
