"""Image width and height from the file header (JPEG SOF marker, PNG IHDR), without decoding pixels."""

from __future__ import annotations

import struct
from pathlib import Path

from lsi_tools.core.errors import SourceLayoutError

_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def image_size(path: str | Path) -> tuple[int, int]:
    """(width, height) of a JPEG or PNG file; SourceLayoutError if the header is not readable."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(26)
            if head[:8] == b"\x89PNG\r\n\x1a\n":
                if len(head) < 24 or head[12:16] != b"IHDR":
                    raise SourceLayoutError(path, None, "a PNG IHDR chunk (width, height) after the signature",
                                            f"{len(head)} bytes" if len(head) < 24 else "another chunk")
                w, h = struct.unpack(">II", head[16:24])
                return _checked(path, int(w), int(h), "PNG")
            if head[:2] == b"\xff\xd8":
                w, h = _jpeg_size(f, path)
                return _checked(path, w, h, "JPEG")
    except OSError as e:
        raise SourceLayoutError(path, None, "a readable image file", e.strerror or str(e)) from None
    raise SourceLayoutError(path, None, "a JPEG or PNG file", "an unknown header")


def _checked(path: Path, w: int, h: int, kind: str) -> tuple[int, int]:
    """PNG allows 1 .. 2**31 - 1 pixels a side, JPEG 1 .. 65535 (a 0 height would need a DNL marker)."""
    if not (0 < w < 2**31 and 0 < h < 2**31):
        raise SourceLayoutError(path, None, f"a {kind} width and height above 0", f"{w}x{h}")
    return w, h


def _jpeg_size(f, path: Path) -> tuple[int, int]:  # type: ignore[no-untyped-def]
    f.seek(2)
    while True:
        b = f.read(1)
        while b and b != b"\xff":
            b = f.read(1)
        while b == b"\xff":
            b = f.read(1)
        if not b:
            break
        marker = b[0]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            continue
        seg = f.read(2)
        if len(seg) < 2:
            break
        (length,) = struct.unpack(">H", seg)
        if length < 2:  # the length counts its own two bytes: anything less would loop on the same segment
            raise SourceLayoutError(path, None, "JPEG segment lengths of at least 2",
                                    f"{length} (marker 0x{marker:02X})")
        if marker in _SOF:
            data = f.read(5)
            if len(data) < 5:
                break
            h, w = struct.unpack(">HH", data[1:5])
            return int(w), int(h)
        f.seek(length - 2, 1)
    raise SourceLayoutError(path, None, "a JPEG frame header (SOF marker)", "none before the end of the file")
