"""Which trajectory format a file is, from its header by name, or from its shape when it has none.

A header is a ``#`` line before the first data row, or a first line that does not start with a number,
that names at least four of the pose columns (time, x, y, z, qw, qx, qy, qz). Its names are split at commas
(or blanks), units in brackets are dropped (``p_RS_R_x [m]``), and a line ``prose: names`` keeps the names
after the colon. Such a header must name every column of the data once (a last name starting with ``*``,
LaMAR's ``*covar``, stands for any number of trailing columns) and every pose column; columns are then read
by name, in any order. Spellings (LaMAR's header is kapture's plus ``*covar``; kapture's own files start with
``# kapture format: 1.x``):

- TUM or plain: ``timestamp tx ty tz qx qy qz qw``, ``time x y z qw qx qy qz`` (any format);
- EuRoC: ``#timestamp [ns], p_RS_R_x [m], ..., q_RS_w [], ...`` (euroc only);
- 4Seasons GNSSPoses: ``# timestamp_ns, tran_x, ..., quat_x, ..., quat_w, scale, ...`` (4seasons only);
- kapture: ``# timestamp, device_id, qw, qx, qy, qz, tx, ty, tz`` (kapture or lamar);
- LaMAR: the same followed by ``*covar`` (lamar only).

A format also fixes the separator (TUM blanks, the others commas), the time unit (a unit the header states
must agree) and whether there is a device column. ``# kapture format: ...`` rules out LaMAR. Without a
header the shape decides: blanks -> tum; commas with a text second field -> kapture or LaMAR; commas, all
numbers -> EuRoC or 4Seasons (w first or w last: nothing in the file says which) unless more than 11 columns.
Where more than one format fits, or the chosen one does not, the file is refused: never a guess.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from lsi_tools.core import numbers
from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.ingest.readers.text import strip_bom

FORMATS = ("tum", "euroc", "kapture", "lamar", "4seasons")
SEPARATOR = {"tum": " ", "euroc": ",", "4seasons": ",", "kapture": ",", "lamar": ","}
WITH_DEVICE = frozenset({"kapture", "lamar"})
POSE_ROLES = ("t", "x", "y", "z", "qw", "qx", "qy", "qz")
# Positional layout of each format when the file has no header: role per column; extra trailing columns.
LAYOUT = {"tum": (("t", "x", "y", "z", "qx", "qy", "qz", "qw"), 0),
          "euroc": (("t", "x", "y", "z", "qw", "qx", "qy", "qz"), 12),
          "4seasons": (("t", "x", "y", "z", "qx", "qy", "qz", "qw"), 3),
          "kapture": (("t", "device", "qw", "qx", "qy", "qz", "x", "y", "z"), 36),
          "lamar": (("t", "device", "qw", "qx", "qy", "qz", "x", "y", "z"), 36)}
CHOOSE = "choose one with --trajectory-format"
# What tells the candidates apart, for the message that lists them.
READS_AS = {"tum": "w last, seconds", "euroc": "w first, ns", "4seasons": "w last, ns",
            "kapture": "device_from_world", "lamar": "world_from_device"}

_TIME = re.compile(r"(?:t|ts|time|timestamp|stamp)(?:_(s|ms|us|ns))?")
_UNIT_GLUE = re.compile(r"\s*([\[(])([^\])]*)([\])])")
_UNIT = re.compile(r"\[\s*([^\]]*)\]|\(\s*([^)]*)\)")
# spelling -> (role, formats it belongs to; None: any)
_SPELLINGS: dict[str, tuple[str, frozenset[str] | None]] = {}
for _a in "xyz":
    for _p in ("", "t", "p", "t_", "p_", "pos_", "position_"):
        _SPELLINGS[_p + _a] = (_a, None)
    _SPELLINGS[f"p_rs_r_{_a}"] = (_a, frozenset({"euroc"}))
    _SPELLINGS[f"tran_{_a}"] = (_a, frozenset({"4seasons"}))
for _a in "wxyz":
    for _p in ("q", "q_"):
        _SPELLINGS[_p + _a] = ("q" + _a, None)
    _SPELLINGS[f"q_rs_{_a}"] = ("q" + _a, frozenset({"euroc"}))
    _SPELLINGS[f"quat_{_a}"] = ("q" + _a, frozenset({"4seasons"}))
for _d in ("device_id", "device", "sensor_id"):
    _SPELLINGS[_d] = ("device", WITH_DEVICE)


@dataclass(frozen=True)
class Layout:
    """How to read a trajectory file: its format, the column of each role, the width and the separator."""

    format: str
    columns: dict[str, int]      # role -> column index ('t', 'x', ..., 'qz', optionally 'device')
    width: int                   # columns every row has
    extra: int                   # trailing columns allowed beyond ``width``
    sep: str
    header_line: int | None      # where the header was (None: read by position)
    data: bytes                  # the file, with a non-'#' header line turned into a comment


@dataclass(frozen=True)
class _Header:
    line: int
    roles: dict[str, int]
    families: frozenset[str]
    unit: str | None
    width: int
    open_tail: bool


def _token(raw: str) -> tuple[str, str | None]:
    """(name, unit in brackets or None) of one header field, lower case, '#' and blanks stripped."""
    unit = None
    m = _UNIT.search(raw)
    if m:
        unit = (m.group(1) if m.group(1) is not None else m.group(2)).strip() or None
        raw = _UNIT.sub("", raw)
    return raw.strip().lstrip("#").strip().lower(), unit


def _parse_header(path: Path, line: int, text: str, strict: bool) -> _Header | None:
    """The header a line holds, or None when it names fewer than four pose columns (prose). ``strict``: the
    line is not a comment, so it must be a header."""
    body = text.strip().lstrip("#")
    if ":" in body:
        body = body.rsplit(":", 1)[1]
    body = _UNIT_GLUE.sub(lambda m: m.group(1) + "".join(m.group(2).split()) + m.group(3), body)  # "t [s]" -> "t[s]"
    fields = [f for f in (body.split(",") if "," in body else body.split()) if f.strip()]
    found: list[tuple[str, int]] = []
    families: set[str] = set(FORMATS)
    unit: str | None = None
    open_tail = bool(fields) and fields[-1].strip().startswith("*")
    for i, raw in enumerate(fields):
        name, bracket = _token(raw)
        m = _TIME.fullmatch(name)
        role, fam = ("t", None) if m else _SPELLINGS.get(name, (None, None))
        if role is None:
            continue
        found.append((role, i))
        if fam is not None:
            families &= fam
        if role == "t":
            unit = (m.group(1) if m and m.group(1) else None) or bracket
    if len({r for r, _ in found if r in POSE_ROLES}) < 4 and not strict:
        return None  # prose, not a header
    roles: dict[str, int] = {}
    for role, i in found:
        if role in roles:
            raise SourceLayoutError(path, line, "a header naming each column once", f"{role!r} twice: {text[:80]!r}")
        roles[role] = i
    if open_tail and fields[-1].strip().lower().startswith("*cov"):
        families &= {"lamar"}  # LaMAR writes '*covar' last; kapture's header has no such column
    missing = [r for r in POSE_ROLES if r not in roles]
    if missing:
        raise SourceLayoutError(path, line, "a header naming the time, position (x y z) and quaternion "
                                "(qw qx qy qz) columns", f"no {', '.join(missing)} in {text.strip()[:80]!r}")
    if unit is not None and unit not in ("s", "ms", "us", "ns"):
        raise SourceLayoutError(path, line, "a time unit s, ms, us or ns", repr(unit))
    width = len(fields) - 1 if open_tail else len(fields)
    return _Header(line, roles, frozenset(families), unit, width, open_tail)


def _is_number(field: bytes) -> bool:
    """A number by ``core.numbers`` (float columns also spell nan/inf), not by Python's float ('1_0', ...)."""
    tok = field.strip()
    return numbers.is_float(tok) or (tok.isascii() and numbers.non_finite_word(tok.decode("ascii")))


def _first_lines(path: Path, data: bytes) -> tuple[list[tuple[int, str]], int, bytes, int]:
    """('#' lines before the data, first data line number, its text, its byte offset). Reads line by line
    from the start only as far as the first data row (a trajectory can be tens of megabytes)."""
    comments: list[tuple[int, str]] = []
    start, n = 0, 0
    while start < len(data):
        end = data.find(b"\n", start)
        end = len(data) if end < 0 else end + 1
        n += 1
        s = data[start:end].strip()
        if s.startswith(b"#"):
            try:
                comments.append((n, s.decode("utf-8")))
            except UnicodeDecodeError:
                raise SourceLayoutError(path, n, "UTF-8 text", repr(s[:60])) from None
        elif s:
            return comments, n, s, start
        start = end
    raise SourceLayoutError(path, None, "trajectory rows", "none")


def _why(why: dict[str, str]) -> str:
    return "; ".join(f"not {f}: {w}" for f, w in why.items())


def _misfits(header: _Header | None, first: bytes, declared_kapture: bool, unit: str) -> dict[str, str]:
    """{format: why the file does not fit it} (the formats missing from it fit)."""
    sep = "," if b"," in first else " "
    fields = first.split(b",") if sep == "," else first.split()
    units = {"tum": "s", "euroc": "ns", "4seasons": "ns", "kapture": unit, "lamar": unit}
    why: dict[str, str] = {}
    for f in FORMATS:
        if SEPARATOR[f] != sep:
            why[f] = "blank separated" if sep == " " else "comma separated"
        elif declared_kapture and f != "kapture":
            why[f] = "a '# kapture format' file"
        elif header is not None and f not in header.families:
            why[f] = f"a header of the {'/'.join(sorted(header.families))} spelling"
        elif header is not None and (("device" in header.roles) != (f in WITH_DEVICE)):
            why[f] = "a header with a device column" if "device" in header.roles else "a header without a device"
        elif header is not None and header.unit is not None and header.unit != units[f]:
            why[f] = f"timestamps in {header.unit} (header), not {units[f]}"
        elif header is None and not declared_kapture and sep == ",":
            text_second = len(fields) > 1 and not _is_number(fields[1])
            if text_second != (f in WITH_DEVICE):
                why[f] = "a text second column" if text_second else "a number in the second column"
            elif f == "4seasons" and len(fields) > 11:
                why[f] = f"{len(fields)} columns"
    return why


def trajectory_layout(path: Path, data: bytes, fmt: str, unit: str) -> Layout:
    """The layout to read ``data`` with, for ``fmt`` ('auto' or a format name), or a refusal saying why."""
    data = strip_bom(data)  # the BOM rule of readers.text: dropped at the start, as read_table drops it
    comments, n, first, offset = _first_lines(path, data)
    declared_kapture = any("kapture format" in c for _, c in comments)
    header = None
    for line, text in reversed(comments):
        header = _parse_header(path, line, text, strict=False)
        if header is not None:
            break
    if header is None and not _is_number(first.replace(b",", b" ").split()[0]):
        try:
            text = first.decode("utf-8")
        except UnicodeDecodeError:
            raise SourceLayoutError(path, n, "UTF-8 text", repr(first[:60])) from None
        header = _parse_header(path, n, text, strict=True)
        data = data[:offset] + b"#" + data[offset:]
        comments, n, first, offset = _first_lines(path, data)
    sep = "," if b"," in first else " "
    why = _misfits(header, first, declared_kapture, unit)
    fits = [f for f in FORMATS if f not in why]
    where = header.line if header is not None else n
    said = f"the header at line {where}" if header is not None else "the file (no header naming the columns)"
    if fmt == "auto":
        if len(fits) != 1:
            listed = " and ".join(f"{f} ({READS_AS[f]})" for f in fits)
            raise SourceLayoutError(path, where, f"one trajectory format ({CHOOSE})", f"{said} fits {listed}: "
                                    "the file does not say which" if fits else f"{said} fits no format ({_why(why)})")
        fmt = fits[0]
    elif fmt not in FORMATS:
        raise SourceLayoutError(path, None, f"a trajectory format among {', '.join(FORMATS)}", fmt)
    elif fmt in why:
        raise SourceLayoutError(path, where, f"a {fmt} trajectory (--trajectory-format {fmt})",
                                f"{said}: {why[fmt]}; " + (f"it fits {', '.join(fits)}" if fits else
                                                           f"it fits no format ({_why(why)})"))
    if header is not None:
        return Layout(fmt, dict(header.roles), header.width, 36 if header.open_tail else 0, sep, header.line, data)
    roles, extra = LAYOUT[fmt]
    return Layout(fmt, {r: i for i, r in enumerate(roles)}, len(roles), extra, sep, None, data)
