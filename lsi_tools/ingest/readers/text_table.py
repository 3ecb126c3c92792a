"""Columns of a whitespace- or comma-separated text table, read fast and refused precisely.

A parse goes through pyarrow's CSV reader first (fast); when that refuses the text, a line-by-line reader
finds the exact line and says what was expected, or accepts layouts the fast path cannot (several spaces,
tabs, spaces in paths). Lines that are empty or start with ``#`` are skipped. Column kinds: ``f`` float64,
``i`` int64, ``s`` string, ``r`` the rest of the line (a string), ``t`` decimal seconds -> exact int64
nanoseconds (digit by digit: epoch seconds in a float64 keep only about 0.2 us), ``x`` a column that is
present but not read (no array is returned for it).

Text is UTF-8, strictly: a byte that is not refuses the file at its line, in both paths. Integers and
timestamps must fit int64 (nanoseconds: within about 292 years of 1970); one that does not is refused at
its line, never wrapped.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import numpy as np

from lsi_tools.core.errors import SourceLayoutError

_COMMENT = re.compile(rb"(?m)^[ \t]*#[^\n]*")
_RUN_WS = re.compile(rb"[ \t]+")
_EDGE_WS = re.compile(rb"(?m)^ | (?=\r?$)")
_INT64 = (-(1 << 63), (1 << 63) - 1)
_MAX_WHOLE_S = 9_223_372_035  # whole seconds whose nanoseconds (plus a fraction) surely fit int64
_RANGE = "a value within the int64 range (timestamps: within about 292 years of 1970 in nanoseconds)"


def decode_utf8(path: Path, data: bytes) -> str:
    """``data`` as UTF-8, strictly; a byte that is not UTF-8 is refused at its line."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        col = e.start - data.rfind(b"\n", 0, e.start)
        raise SourceLayoutError(path, line, "UTF-8 text", f"the byte 0x{data[e.start]:02x} at column {col}") from None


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
    read = [(n, k) for n, k in zip(names, kinds, strict=True) if k != "x"]
    try:
        t = pcsv.read_csv(pa.py_buffer(text),
                          read_options=pcsv.ReadOptions(column_names=names, block_size=1 << 24),
                          parse_options=pcsv.ParseOptions(delimiter=sep, quote_char=False),
                          convert_options=pcsv.ConvertOptions(column_types={n: types[k] for n, k in read},
                                                              include_columns=[n for n, _ in read]))
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return None
    cols = []
    for name, k in read:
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


def _float(text: str) -> float:
    """A float as the fast path reads one: Python's own float() also takes '1_0' (as 10), which no format means."""
    if "_" in text:
        raise ValueError(text)
    return float(text)


def _slow_table(path: Path, data: bytes, kinds: str, sep: str, what: str, extra_ok: bool) -> list[np.ndarray]:
    """Line-by-line reader: the reference behaviour, with the exact line of the first bad row."""
    conv: dict[str, Callable[[str], object]] = {"f": _float, "i": _int64, "s": str, "r": str, "t": _seconds_to_ns,
                                                "x": str}
    read = [j for j, k in enumerate(kinds) if k != "x"]
    rows: list[list[object]] = []
    for n, raw in enumerate(decode_utf8(path, data).splitlines(), 1):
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
        except OverflowError:
            bad = next(p for k, p in zip(kinds, parts, strict=False) if k in "it" and _overflows(conv[k], p))
            raise SourceLayoutError(path, n, _RANGE, repr(bad.strip()[:40])) from None
    if not rows:
        raise SourceLayoutError(path, None, what, "no data rows")
    dtypes = {"f": np.float64, "i": np.int64, "s": object, "r": object, "t": np.int64}
    return [np.array([r[j] for r in rows], dtype=dtypes[kinds[j]]) for j in read]


def _overflows(fn: Callable[[str], object], text: str) -> bool:
    try:
        fn(text)
    except OverflowError:
        return True
    except ValueError:
        return False
    return False


def _int64(text: str) -> int:
    v = int(text)
    if not _INT64[0] <= v <= _INT64[1]:
        raise OverflowError(text)
    return v


def _seconds_to_ns(text: str) -> int:
    """Decimal seconds -> integer nanoseconds, exactly (a float64 of epoch seconds keeps only ~0.2 us);
    OverflowError when the nanoseconds do not fit int64 (checked before multiplying: '1e999999' is finite)."""
    from decimal import ROUND_HALF_UP, Decimal, InvalidOperation

    try:
        d = Decimal(text.strip())
    except InvalidOperation:
        raise ValueError(text) from None
    if not d.is_finite():
        raise ValueError(text)
    if abs(d) > _MAX_WHOLE_S + 1:
        raise OverflowError(text)
    ns = int((d * 1_000_000_000).to_integral_value(rounding=ROUND_HALF_UP))
    if not _INT64[0] <= ns <= _INT64[1]:
        raise OverflowError(text)
    return ns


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
    if (tenth_ns < 0).any() or (whole > _MAX_WHOLE_S).any():  # '1.+5': a sign after the point; too late
        return None
    return whole * 1_000_000_000 + (tenth_ns + 5) // 10


def read_table(path: Path, data: bytes, kinds: str, sep: str, what: str, extra: int = 0) -> list[np.ndarray]:
    """The columns of a text table whose kind is not ``x``, from the first ``len(kinds)``; ``extra`` optional
    trailing columns are ignored (the fast path is only tried for the exact width, then for each extra width)."""
    if not data.isascii():
        decode_utf8(path, data)  # both paths refuse the same bytes (the fast one would skip '#' lines unread)
    if (nul := data.find(b"\x00")) >= 0:  # a NUL is never text: a corrupt file, or a name no folder can hold
        raise SourceLayoutError(path, data.count(b"\n", 0, nul) + 1, "text without NUL bytes",
                                f"a NUL byte at offset {nul}")
    if "r" not in kinds:
        for width in range(len(kinds), len(kinds) + extra + 1):
            cols = _fast_table(data, kinds + "x" * (width - len(kinds)), sep)
            if cols is not None and len(cols[0]):
                return cols
    elif sep == " ":
        cols = _fast_table(data, kinds.replace("r", "s"), sep)
        if cols is not None and len(cols[0]):
            return cols
    return _slow_table(path, data, kinds, sep, what, extra_ok=extra > 0)


def header_fields(path: Path, data: bytes, sep: str) -> tuple[list[str], int, bytes]:
    """The column names on a table's first line that is neither empty nor a '#' comment, its line number, and
    the data with that line turned into a comment (so ``read_table`` and ``row_line`` see data rows only)."""
    start = 0
    for n, line in enumerate(data.splitlines(keepends=True), 1):
        s = line.strip()
        if s and not s.startswith(b"#"):
            try:
                text = s.decode("utf-8")
            except UnicodeDecodeError:
                raise SourceLayoutError(path, n, "a UTF-8 header line naming the columns", repr(s[:60])) from None
            names = [f.strip().lower() for f in (text.split(sep) if sep != " " else text.split())]
            if len(set(names)) != len(names) or not all(names):
                raise SourceLayoutError(path, n, "a header line naming each column once", repr(text[:80]))
            return names, n, data[:start] + b"#" + data[start:]
        start += len(line)
    raise SourceLayoutError(path, None, "a header line naming the columns", "an empty file")
