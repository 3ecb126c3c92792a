"""Fast, strict parsing of the small whitespace-separated text files that PoseNet-era datasets ship.

The hot path (thousands of tiny files) splits each file's bytes once and converts every token of every file
in one ``map(float)`` call; only when something is wrong does a slow, line-by-line pass run to find the
exact file, line and token to name in the error. Splitting on any whitespace makes CRLF line ends, tabs
and runs of spaces all equivalent, and Python's ``float`` reads long exponents such as ``1.0e+000``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

import numpy as np

from lsi_tools.core.errors import SourceLayoutError

_CHUNK = 1 << 16


def read_all(paths: Sequence[str | Path]) -> list[bytes]:
    """The bytes of every file, in order.

    ``os.open``/``os.read`` skip the buffered file object that ``open()`` builds, which halves the cost
    per file when there are tens of thousands of tiny files.
    """
    out = []
    flags = os.O_RDONLY | getattr(os, "O_BINARY", 0)
    for p in paths:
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
        out.append(data)
    return out


def decode_lines(path: str | Path, data: bytes) -> list[str]:
    """Text lines of a file (UTF-8, any line ending), or a SourceLayoutError naming the offending line."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data[: e.start].count(b"\n") + 1
        raise SourceLayoutError(path, line, "UTF-8 text", f"byte 0x{data[e.start]:02x}") from None
    return text.splitlines()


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

    Vectorised over all files; any file with the wrong shape, a non-number or a NaN/inf is located by a
    second, slow pass and reported with its line.
    """
    count = rows * cols
    tokens: list[bytes] = []
    for i, d in enumerate(datas):
        t = d.split()
        if len(t) != count:
            _locate(paths[i], datas[i], rows, cols)
        tokens += t
    try:
        vals = np.fromiter(map(float, tokens), dtype=np.float64, count=len(tokens))
    except ValueError:
        vals = None
    if vals is None or not np.isfinite(vals).all():
        bad = _first_bad_file(tokens, count)
        _locate(paths[bad], datas[bad], rows, cols)
    return vals.reshape(-1, rows, cols)


def _first_bad_file(tokens: list[bytes], count: int) -> int:
    for i in range(0, len(tokens), count):
        for t in tokens[i: i + count]:
            try:
                if not math.isfinite(float(t)):
                    return i // count
            except ValueError:
                return i // count
    raise AssertionError("no bad token found")  # unreachable: the caller saw one


def _locate(path: str | Path, data: bytes, rows: int, cols: int) -> NoReturn:
    """Raise the precise error for one matrix file known to be malformed."""
    lines = [(n, ln.split()) for n, ln in enumerate(decode_lines(path, data), start=1)]
    lines = [(n, t) for n, t in lines if t]
    if len(lines) != rows:
        where = lines[rows][0] if len(lines) > rows else (lines[-1][0] if lines else 1)
        raise SourceLayoutError(path, where, f"{rows} lines of {cols} numbers", f"{len(lines)} non-empty lines")
    for n, toks in lines:
        if len(toks) != cols:
            raise SourceLayoutError(path, n, f"{cols} numbers on the line", f"{len(toks)} fields")
        for k, tok in enumerate(toks):
            parse_number(tok, path, n, f"column {k + 1}")
    raise SourceLayoutError(path, None, f"a {rows}x{cols} matrix of finite numbers", "something else")
