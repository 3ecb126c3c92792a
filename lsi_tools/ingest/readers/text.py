"""Fast, strict parsing of the small whitespace-separated text files that PoseNet-era datasets ship.

The hot path (thousands of tiny files) joins every file's bytes and hands them to Arrow once: lines, tokens
per line and the float conversion are vectorised over all files; only when something is wrong does a slow,
line-by-line pass in Python run to find the exact file, line and token to name in the error. Tabs and runs
of spaces are equivalent, CRLF and CR line ends are accepted, and long exponents such as ``1.0e+000`` read."""

from __future__ import annotations

import itertools
import math
import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from lsi_tools.core.errors import SourceLayoutError

_CHUNK = 1 << 16
_NEWLINE = re.compile(r"\r\n|\r|\n")
_NEWLINE_B = re.compile(rb"\r\n|\r")


def optional_file(path: str | Path) -> bool:
    """Whether an optional source file is there: True for a readable regular file, False when nothing at all is
    at ``path``; anything else there (a folder, a dangling or looping link, a FIFO) is refused, not taken as
    "absent": a release whose optional file became a folder is broken, and silently skipping it loses data."""
    p = Path(path)
    if p.is_file():
        return True
    if not os.path.lexists(p):
        return False
    if p.is_symlink() and not p.exists():
        try:
            p.stat()
            found = "a dangling link"
        except OSError as e:
            found = "a link loop" if e.errno == 40 else "a dangling link"
    else:
        found = "a folder" if p.is_dir() else "not a regular file"
    raise SourceLayoutError(p, None, "a readable file (or nothing there: the file is optional)", found)


def read_all(paths: Sequence[str | Path]) -> list[bytes]:
    """The bytes of every file, in order.

    ``os.open``/``os.read`` skip the buffered file object that ``open()`` builds, which halves the cost
    per file when there are tens of thousands of tiny files.
    """
    out = []
    flags = os.O_RDONLY | getattr(os, "O_BINARY", 0)
    for p in paths:
        try:
            fd = os.open(p, flags)
            try:
                data = os.read(fd, _CHUNK)
                if len(data) == _CHUNK:  # a large file: read the rest
                    parts = [data]
                    while chunk := os.read(fd, _CHUNK):
                        parts.append(chunk)
                    data = b"".join(parts)
            finally:
                os.close(fd)
        except OSError as e:  # a folder, a dangling link, no permission
            found = "a dangling link" if os.path.islink(p) and not os.path.exists(p) else (e.strerror or str(e))
            raise SourceLayoutError(p, None, "a readable file", found) from None
        out.append(data)
    return out


def decode_lines(path: str | Path, data: bytes) -> list[str]:
    """Text lines of a file (UTF-8, an optional BOM, LF, CRLF or CR line ends), or a SourceLayoutError
    naming the line and byte offset of the first byte that is not UTF-8.

    Only LF, CRLF and CR end a line (``str.splitlines`` would also split at form feeds, U+2028 and other
    characters, so its line numbers would disagree with an editor's).
    """
    bom = 3 if data.startswith(b"\xef\xbb\xbf") else 0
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


def parse_number(tok: str, path: str | Path, line: int, what: str) -> float:
    """One finite float, or an error saying which field of which line is wrong."""
    try:
        v = float(tok)
    except ValueError:
        raise SourceLayoutError(path, line, f"a number for {what}", repr(tok)) from None
    if not math.isfinite(v):
        raise SourceLayoutError(path, line, f"a finite number for {what}", repr(tok))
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
    lines = [(n, ln.split()) for n, ln in enumerate(decode_lines(path, data), start=1)]
    lines = [(n, t) for n, t in lines if t]
    for n, toks in lines[:rows]:
        if len(toks) != cols:
            raise SourceLayoutError(path, n, f"{cols} numbers on the line", f"{len(toks)} fields")
    if len(lines) != rows:
        where = lines[rows][0] if len(lines) > rows else (lines[-1][0] if lines else 1)
        raise SourceLayoutError(path, where, f"{rows} lines of {cols} numbers", f"{len(lines)} non-empty lines")
    return [parse_number(tok, path, n, f"column {k + 1}") for n, toks in lines for k, tok in enumerate(toks)]
