"""Fast, strict parsing of the small whitespace-separated text files that PoseNet-era datasets ship, and the one
way every text reader opens its input.

The hot path (thousands of tiny files) joins every file's bytes and hands them to Arrow once: lines, tokens
per line and the float conversion are vectorised over all files; only when something is wrong does a slow,
line-by-line pass in Python run to find the exact file, line and token to name in the error. Tabs and runs
of spaces are equivalent, CRLF and CR line ends are accepted, and long exponents such as ``1.0e+000`` read.
Numbers follow ``core.numbers`` (one grammar, whole token, in both paths).

Opening (``read_text``, ``read_all``, ``optional_file``): only a regular file is read; a FIFO, a device or a
socket is refused by name (opened without blocking, checked with ``fstat`` before any read, so ``/dev/zero``
or a FIFO nobody writes never hangs). Limits (``core.limits``) hold before the bytes are held: the file size
by ``fstat`` (``text_bytes``, ``xml_bytes``), and the longest line (``line_bytes``) by a scan that hops from
line end to line end (one ``rfind`` per ``line_bytes`` of text); files above ``_SCAN_FIRST`` are scanned in
chunks before they are read, so a 2 GB file of one line is refused holding a few MiB.

BOM rule, for every text reader in ``ingest/readers`` that goes through here or ``text_table``: a UTF-8 byte
order mark at the very start of a file is dropped (Windows editors write one; it is unambiguous); anywhere
else U+FEFF is an ordinary character, refused where a number or a name is expected.
"""

from __future__ import annotations

import errno
import itertools
import math
import os
import re
import stat
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from lsi_tools.core import numbers
from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.core.limits import limit, refusal

BOM = b"\xef\xbb\xbf"
_CHUNK = 1 << 16
_SCAN_CHUNK = 16 << 20
_SCAN_FIRST = 64 << 20   # larger files get their lines scanned in chunks before the whole file is read
_NEWLINE = re.compile(r"\r\n|\r|\n")
_BLANKS = " \t\v\f\r\n"
_BLANK_RUN = re.compile(r"[ \t\v\f\r\n]+")
_NEWLINE_B = re.compile(rb"\r\n|\r")
_KINDS = ((stat.S_ISDIR, "a folder (directory)"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def strip_bom(data: bytes) -> bytes:
    """``data`` without a UTF-8 byte order mark at its start (the BOM rule of the module docstring)."""
    return data[3:] if data.startswith(BOM) else data


def _not_regular(mode: int) -> str:
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def _open_error(p: str | Path, e: OSError) -> str:
    if e.errno == errno.ENOENT:
        return "a dangling link" if os.path.islink(p) else "no such file"
    if e.errno == errno.ELOOP:
        return "a link loop"
    return e.strerror or str(e)


def _open_regular(p: str | Path, what: str) -> tuple[int, int]:
    """(fd, size) of a regular file; anything else refused before a byte is read. O_NONBLOCK: opening a FIFO
    with no writer would otherwise wait forever (it has no effect on regular files)."""
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_BINARY", 0) | getattr(os, "O_NONBLOCK", 0))
    except OSError as e:
        raise SourceLayoutError(p, None, what, _open_error(p, e)) from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        raise SourceLayoutError(p, None, f"{what} (a regular file)", _not_regular(st.st_mode))
    return fd, st.st_size


def _read_fd(fd: int, size: int) -> bytes:
    data = os.read(fd, max(size, _CHUNK))
    if len(data) >= _CHUNK:  # a large file, or one that grew: read the rest
        parts = [data]
        while chunk := os.read(fd, max(size - len(data), _CHUNK)):
            parts.append(chunk)
        data = b"".join(parts)
    return data


def _long_line(buf: bytes, start: int, cap: int) -> tuple[int | None, int]:
    """(offset in ``buf`` of the start of the first line longer than ``cap`` bytes that ends inside ``buf``
    or None, start of the line still open at the end of ``buf``). ``start`` may be negative: the open line
    began before ``buf``. One rfind per ``cap`` bytes: a line of at most ``cap`` bytes ends within ``cap + 1``
    bytes of its start."""
    while start + cap + 1 <= len(buf):
        lo, hi = max(start, 0), start + cap + 1
        k = buf.rfind(b"\n", lo, hi)
        if k < 0:
            k = buf.rfind(b"\r", lo, hi)  # old Mac line ends
            if k < 0:
                return start, start
        start = k + 1
    tail = max(buf.rfind(b"\n", max(start, 0)), buf.rfind(b"\r", max(start, 0)))  # lines ending before the end
    return None, (tail + 1 if tail >= 0 else start)


def _line_at(fd: int | None, data: bytes | None, offset: int) -> int:
    """1-based line number of the byte at ``offset`` (counted in chunks when the file is not held)."""
    if data is not None:
        return data.count(b"\n", 0, offset) + 1
    n, pos = 1, 0
    os.lseek(fd, 0, os.SEEK_SET)  # type: ignore[arg-type]
    while pos < offset and (chunk := os.read(fd, min(_SCAN_CHUNK, offset - pos))):  # type: ignore[arg-type]
        n += chunk.count(b"\n")
        pos += len(chunk)
    return n


def _check_lines(p: str | Path, fd: int | None, data: bytes | None, what: str, cap: int) -> None:
    """Refuse the first line longer than ``cap`` bytes (limit ``line_bytes``), in ``data`` or streamed from
    ``fd`` in chunks (the file is never held)."""
    base, start, bad = 0, 0, None
    if data is not None:
        bad, start = _long_line(data, 0, cap)
        size = len(data)
    else:
        while bad is None and (chunk := os.read(fd, _SCAN_CHUNK)):  # type: ignore[arg-type]
            bad, start = _long_line(chunk, start, cap)
            bad = None if bad is None else base + bad
            start -= len(chunk)
            base += len(chunk)
        size, start = base, base + start
    if bad is None and size - start > cap:
        bad = start
    if bad is not None:
        raise SourceLayoutError(p, _line_at(fd, data, bad), f"{what} with lines of at most {cap:,} bytes",
                                refusal("line_bytes", "a longer line"))


def _read_checked(path: str | Path, what: str, size_limit: str, size_cap: int, line_cap: int | None) -> bytes:
    fd, size = _open_regular(path, what)
    try:
        if size > size_cap:
            raise SourceLayoutError(path, None, f"{what} of at most {size_cap:,} bytes",
                                    refusal(size_limit, f"{size:,} bytes"))
        if line_cap is not None and size > _SCAN_FIRST:
            _check_lines(path, fd, None, what, line_cap)
            os.lseek(fd, 0, os.SEEK_SET)
        data = _read_fd(fd, size)
        if len(data) > size_cap:  # it grew while read
            raise SourceLayoutError(path, None, f"{what} of at most {size_cap:,} bytes",
                                    refusal(size_limit, f"{len(data):,} bytes"))
        if line_cap is not None and size <= _SCAN_FIRST and len(data) > line_cap:  # shorter: no line can be over
            _check_lines(path, None, data, what, line_cap)
    finally:
        os.close(fd)
    return data


def read_text(path: str | Path, what: str, size_limit: str = "text_bytes", lines: bool = True) -> bytes:
    """The bytes of one text source file, after the checks of the module docstring: a regular file, at most
    limit ``size_limit`` bytes, and (``lines``) no line over limit ``line_bytes``."""
    return _read_checked(path, what, size_limit, limit(size_limit), limit("line_bytes") if lines else None)


def optional_file(path: str | Path) -> bool:
    """Whether an optional source file is there: True for a readable regular file, False when nothing at all is
    at ``path``; anything else there (a folder, a dangling or looping link, a FIFO) is refused, not taken as
    "absent": a release whose optional file became a folder is broken, and silently skipping it loses data."""
    p = Path(path)
    if not os.path.lexists(p):
        return False
    try:
        mode = os.stat(p).st_mode
    except OSError as e:
        raise SourceLayoutError(p, None, "a readable file (or nothing there: the file is optional)",
                                _open_error(p, e)) from None
    if not stat.S_ISREG(mode):
        raise SourceLayoutError(p, None, "a readable file, regular (or nothing there: the file is optional)",
                                _not_regular(mode))
    return True


def read_all(paths: Sequence[str | Path], what: str = "a readable file",
             regular: Sequence[bool] | None = None) -> list[bytes]:
    """The bytes of every file, in order, each checked as ``read_text`` checks one (the limits looked up once:
    there can be tens of thousands of tiny files, so the common case, a small regular file, is one tight loop:
    ``os.open``/``fstat``/``os.read`` skip the buffered file object that ``open()`` builds, and a file no longer
    than a line may be needs no line scan). ``regular[i]`` True says a folder listing already typed path i as a
    regular file (no link): its fstat is skipped (43,000 of them are 7 % of a 7-Scenes conversion); opened without
    blocking, a file swapped for a FIFO meanwhile still cannot hang the read."""
    size_cap, line_cap = limit("text_bytes"), limit("line_bytes")
    small = min(_CHUNK, line_cap, size_cap)
    flags = os.O_RDONLY | getattr(os, "O_BINARY", 0) | getattr(os, "O_NONBLOCK", 0)
    out = []
    for k, p in enumerate(paths):
        try:
            fd = os.open(p, flags)
        except OSError:
            fd = -1
        if fd >= 0:
            try:
                if (regular is not None and regular[k]) or (stat.S_ISREG((st := os.fstat(fd)).st_mode)
                                                             and st.st_size < small):
                    data = os.read(fd, small)
                    if len(data) < small:  # the whole file (it did not grow past the checks meanwhile)
                        out.append(data)
                        continue
            finally:
                os.close(fd)
        out.append(_read_checked(p, what, "text_bytes", size_cap, line_cap))  # the checks, or the refusal
    return out


def decode_lines(path: str | Path, data: bytes) -> list[str]:
    """Text lines of a file (UTF-8, an optional BOM, LF, CRLF or CR line ends), or a SourceLayoutError
    naming the line and byte offset of the first byte that is not UTF-8.

    Only LF, CRLF and CR end a line (``str.splitlines`` would also split at form feeds, U+2028 and other
    characters, so its line numbers would disagree with an editor's).
    """
    bom = 3 if data.startswith(BOM) else 0
    try:
        text = data[bom:].decode("utf-8")
    except UnicodeDecodeError as e:
        at = bom + e.start
        line = _NEWLINE_B.sub(b"\n", data[:at]).count(b"\n") + 1
        raise SourceLayoutError(path, line, "UTF-8 text", f"byte 0x{data[at]:02x} at offset {at}") from None
    lines = _NEWLINE.split(text)
    if lines and lines[-1] == "":
        lines.pop()  # the text ended with a line end
    return lines


def split_fields(line: str) -> list[str]:
    """The fields of a line split at runs of ASCII blanks only: ``str.split()`` also splits at no-break,
    ideographic and other Unicode spaces, which no format means as a separator (such a field is then refused
    where a number is expected). An ASCII line takes the fast built-in split."""
    if line.isascii():
        return line.split()
    return [f for f in _BLANK_RUN.split(line.strip(_BLANKS)) if f]


def parse_number(tok: str, path: str | Path, line: int, what: str) -> float:
    """One finite float of the ``core.numbers`` grammar, or an error saying which field of which line is wrong."""
    if not numbers.is_float(tok):
        finite = "finite " if numbers.non_finite_word(tok) else ""
        raise SourceLayoutError(path, line, f"a {finite}number for {what}", repr(tok[:60]))
    v = float(tok)
    if not math.isfinite(v):
        raise SourceLayoutError(path, line, f"a finite number for {what}", repr(tok[:60]))
    return v


def matrix_files(datas: Sequence[bytes], paths: Sequence[str | Path], rows: int, cols: int) -> np.ndarray:
    """Parse files that each hold one ``rows`` x ``cols`` matrix of finite numbers -> (N, rows, cols) float64.

    Every non-blank line must hold exactly ``cols`` numbers and every file exactly ``rows`` such lines (16
    numbers on 2 lines are not a 4x4 matrix). The fast path does all files in a few Arrow calls: split the
    joined bytes into lines, trim and split each line at ASCII whitespace, count, and cast the tokens to
    float64 (Arrow's number grammar is a strict subset of Python's ``float``). When anything there fails, a
    slow pass per file in Python names the first bad file, line and token, or, when Python's ``float``
    accepts what Arrow did not (``1_0``, a Unicode digit), gives the values it reads.
    """
    if not datas:
        return np.zeros((0, rows, cols))
    vals = _matrix_fast(datas, rows, cols)
    if vals is None:
        vals = np.array([_matrix_slow(p, d, rows, cols) for p, d in zip(paths, datas, strict=True)])
    return vals.reshape(-1, rows, cols)


def _matrix_fast(datas: Sequence[bytes], rows: int, cols: int) -> np.ndarray | None:
    try:
        joined = pa.array([b"\n".join(datas)], pa.large_binary())
        lines = pc.split_pattern(joined, b"\n").flatten().cast(pa.large_string())
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return None  # not UTF-8
    trimmed = pc.ascii_trim_whitespace(lines)
    filled = pc.not_equal(trimmed, "")
    per_line = pc.list_value_length(pc.ascii_split_whitespace(trimmed)).to_numpy() * filled.to_numpy(
        zero_copy_only=False)
    if not ((per_line == 0) | (per_line == cols)).all():
        return None
    ends = np.cumsum(np.fromiter(map(bytes.count, datas, itertools.repeat(b"\n")), np.int64, len(datas)) + 1)
    per_file = np.add.reduceat(per_line, np.concatenate(([0], ends[:-1])))
    if not (per_file == rows * cols).all():
        return None
    try:
        vals = pc.cast(pc.ascii_split_whitespace(trimmed.filter(filled)).flatten(), pa.float64()).to_numpy()
    except pa.ArrowInvalid:
        return None
    return vals if np.isfinite(vals).all() else None


def _matrix_slow(path: str | Path, data: bytes, rows: int, cols: int) -> list[float]:
    """The numbers of one matrix file read with Python's ``float``, or the precise error for it."""
    lines = [(n, split_fields(ln)) for n, ln in enumerate(decode_lines(path, data), start=1)]
    lines = [(n, t) for n, t in lines if t]
    for n, toks in lines[:rows]:
        if len(toks) != cols:
            raise SourceLayoutError(path, n, f"{cols} numbers on the line", f"{len(toks)} fields")
    if len(lines) != rows:
        where = lines[rows][0] if len(lines) > rows else (lines[-1][0] if lines else 1)
        raise SourceLayoutError(path, where, f"{rows} lines of {cols} numbers", f"{len(lines)} non-empty lines")
    return [parse_number(tok, path, n, f"column {k + 1}") for n, toks in lines for k, tok in enumerate(toks)]
