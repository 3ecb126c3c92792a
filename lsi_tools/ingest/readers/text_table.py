"""Columns of a whitespace- or comma-separated text table, read fast and refused precisely.

A parse goes through pyarrow's CSV reader first (fast); when that refuses the text, a line-by-line reader
finds the exact line and says what was expected, or accepts layouts the fast path cannot (several spaces,
tabs, spaces in paths). Lines that are empty or start with ``#`` are skipped. Column kinds: ``f`` float64,
``i`` int64, ``s`` string, ``r`` the rest of the line (a string), ``t`` decimal seconds -> exact int64
nanoseconds (digit by digit: epoch seconds in a float64 keep only about 0.2 us), ``x`` a column that is
present but not read (no array is returned for it).

Text is UTF-8, strictly: a byte that is not refuses the file at its line, in both paths; a BOM at the start is
dropped (the rule of ``readers.text``). Numbers follow ``core.numbers``, on the whole field, in both paths:
ASCII digits, no underscores, scientific notation read exactly for timestamps (never cut); float columns
also read 'nan'/'inf'/'infinity' as such, for the caller to refuse by the column's meaning at its line;
the fast path only accepts what the line reader accepts, with the same values (pyarrow also reads 'inf',
'0x10' as an int, ...: such a table goes to the line reader, which refuses it at its line). Integers and
timestamps must fit int64 (nanoseconds: within about 292 years of 1970); one that does not is refused at
its line, never wrapped.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import numpy as np

from lsi_tools.core import numbers
from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.ingest.readers.text import strip_bom

_COMMENT = re.compile(rb"(?m)^[ \t]*#[^\n]*")
_RUN_WS = re.compile(rb"[ \t]+")
_EDGE_WS = re.compile(rb"(?m)^ | (?=\r?$)")
_MAX_WHOLE_S = numbers.MAX_WHOLE_S
_BLANKS = " \t\v\f"
_BLANK_RUN = re.compile(r"[ \t\v\f]+")
_LINE_END = re.compile(r"\r\n|\r|\n")   # as bytes.splitlines (row_line): not str's \x1c, \x85, U+2028, ...
_INT_FIELD = r"^[ \t]*[+-]?[0-9]+[ \t]*$"   # pyarrow's int64 also reads '0x10': checked when an 'x' is there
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
    for n, line in enumerate(strip_bom(data).splitlines(), 1):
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
    hex_like = "i" in kinds and (b"x" in text or b"X" in text)
    types = {"f": pa.float64(), "i": pa.string() if hex_like else pa.int64(), "s": pa.string(), "t": pa.string()}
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
        elif k == "i" and hex_like:
            if not pc.all(pc.match_substring_regex(c, _INT_FIELD)).as_py():
                return None
            try:
                cols.append(pc.cast(pc.utf8_trim(c, " \t"), pa.int64()).to_numpy())
            except (pa.ArrowInvalid, pa.ArrowTypeError):
                return None
        else:
            cols.append(c.to_numpy())  # 'f': pyarrow's grammar is the line reader's (inf words included)
    return cols


def _slow_table(path: Path, data: bytes, kinds: str, sep: str, what: str, extra_ok: bool) -> list[np.ndarray]:
    """Line-by-line reader: the reference behaviour, with the exact line of the first bad row."""
    conv: dict[str, Callable[[str], object]] = {"f": numbers.to_float_or_non_finite, "i": numbers.to_int,
                                                "s": str, "r": str, "t": numbers.to_ns, "x": str}
    read = [j for j, k in enumerate(kinds) if k != "x"]
    rows: list[list[object]] = []
    for n, raw in enumerate(_LINE_END.split(decode_utf8(path, data)), 1):
        s = raw.strip(_BLANKS)  # ASCII blanks only: a no-break or ideographic space is not a separator
        if not s or s.startswith("#"):
            continue
        if kinds.endswith("r"):
            parts = _BLANK_RUN.split(s, len(kinds) - 1)
        else:
            parts = [p.strip(_BLANKS) for p in (s.split(",") if sep == "," else _BLANK_RUN.split(s))]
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


def _decimal_seconds_to_ns(col: object) -> np.ndarray | None:
    """Vectorised ``numbers.to_ns`` for plain decimals ('123.456', '123.', '123'); None if any value is another
    shape (a sign, an exponent, '.5': the line reader reads those exactly). Every character of both parts is
    checked to be an ASCII digit: the fraction is read to 10 digits (the 10th rounds), the rest only checked."""
    import pyarrow as pa
    import pyarrow.compute as pc

    s = col  # from a single-space table: no whitespace inside a field (anything odd fails the casts below)
    if pc.any(pc.match_substring(s, "-")).as_py():  # the split below would get the sign of the fraction wrong
        return None
    dotted = pc.match_substring(s, ".")
    if not pc.all(dotted).as_py():
        s = pc.if_else(dotted, s, pc.binary_join_element_wise(s, ".", ""))
    parts = pc.split_pattern(s, ".", max_splits=1)
    whole_s, frac_s = pc.list_element(parts, 0), pc.list_element(parts, 1)
    frac_ok = pc.or_(pc.equal(pc.utf8_length(frac_s), 0), pc.ascii_is_decimal(frac_s))
    if not (pc.all(pc.ascii_is_decimal(whole_s)).as_py() and pc.all(frac_ok).as_py()):
        return None  # '1e9', '', '1.0e+02', '100.5JUNK', a Unicode digit: the line reader decides
    try:
        whole = pc.cast(whole_s, pa.int64()).to_numpy()
        frac = pc.utf8_slice_codeunits(pc.utf8_rpad(frac_s, 10, "0"), 0, 10)
        tenth_ns = pc.cast(frac, pa.int64()).to_numpy()   # 10 digits: round the 10th like Decimal does
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return None  # more than 18 whole digits
    if (whole > _MAX_WHOLE_S).any():  # too late for int64 ns: the line reader names the line
        return None
    return whole * 1_000_000_000 + (tenth_ns + 5) // 10


def read_table(path: Path, data: bytes, kinds: str, sep: str, what: str, extra: int = 0) -> list[np.ndarray]:
    """The columns of a text table whose kind is not ``x``, from the first ``len(kinds)``; ``extra`` optional
    trailing columns are ignored (the fast path is only tried for the exact width, then for each extra width)."""
    data = strip_bom(data)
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
    start, data = 0, strip_bom(data)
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
