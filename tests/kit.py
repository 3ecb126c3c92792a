"""The tests' fake-data kit: image files, a CLI runner, and the assertions of the bad-input contract.

    from kit import write_png, lsi, assert_refused, snapshot
    res = lsi("convert", "cambridge", src, out)          # (code, stdout, stderr), nothing printed
    assert_refused(res, "dataset_test.txt:4", "expected")  # exit 1, one line, names it, no traceback
    assert snapshot(src) == before                          # input byte-identical after the run
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import struct
from dataclasses import dataclass
from pathlib import Path

from lsi_tools.cli import main


def png_bytes(w: int, h: int) -> bytes:
    """The first bytes of a PNG file (signature + IHDR with width and height): enough for header readers."""
    return b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + b"IHDR" + struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)


def jpeg_bytes(w: int, h: int) -> bytes:
    """SOI, an APP0 segment to skip, then a baseline SOF0 segment (precision, height, width, 1 component)."""
    app0 = b"\xff\xe0" + struct.pack(">H", 6) + b"JFIF"
    sof = b"\xff\xc0" + struct.pack(">HBHHB", 11, 8, h, w, 1) + b"\x01\x11\x00"
    return b"\xff\xd8" + app0 + sof + b"\xff\xd9"


def write_png(path: Path, w: int, h: int) -> Path:
    """A header-only PNG of the given size (converters and validate read headers only)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(png_bytes(w, h))
    return path


def write_jpeg(path: Path, w: int, h: int) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(jpeg_bytes(w, h))
    return path


@dataclass(frozen=True)
class Result:
    code: int
    out: str
    err: str


def lsi(*args: object) -> Result:
    """Run ``lsi ARGS`` in this process and capture what it prints."""
    o, e = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(o), contextlib.redirect_stderr(e):  # rich consoles look sys.std* up per call
        try:
            code = main([str(a) for a in args])
        except SystemExit as exit_:  # argparse: bad usage (2) or --help (0)
            code = int(exit_.code or 0)
    return Result(code, o.getvalue(), e.getvalue())


def convert(fmt: str, *args: object) -> Result:
    """``lsi convert FMT ARGS -q``."""
    return lsi("convert", fmt, *args, "-q")


def assert_refused(res: Result, *needles: str, code: int = 1) -> None:
    """The bad-input contract: the exit code, exactly one line on stderr, naming every needle, no traceback."""
    err = " ".join(res.err.split())
    assert res.code == code, f"exit {res.code}, expected {code}: {res.err}"
    assert "Traceback" not in res.err and len(res.err.strip().splitlines()) == 1, res.err
    for n in needles:
        assert n in err, f"{n!r} not in: {res.err}"


def snapshot(root: Path) -> dict[str, str]:
    """{relative path: sha256 (or '->target' for links, '/' for folders)} of everything under ``root``."""
    out: dict[str, str] = {}
    if not root.exists() and not root.is_symlink():
        return out
    if root.is_file():
        return {".": hashlib.sha256(root.read_bytes()).hexdigest()}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        if p.is_symlink():
            out[rel] = "->" + str(p.readlink())
        elif p.is_dir():
            out[rel] = "/"
        else:
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out
