"""The camera block of a VisualSfM NVM_V3 model, read strictly (shared by ``lsi convert nvm`` and Cambridge).

Layout (VisualSfM's documentation; FORMATS.md "Cambridge Landmarks")::

    NVM_V3                          the header (``NVM_V3 FixedK fx cx fy cy`` is refused: one shared calibration)
    <count>                         cameras of the first model
    <file> <f> <qw> <qx> <qy> <qz> <Cx> <Cy> <Cz> <radial> 0      one line per camera
    <count>                         3D points, one line each (skipped)
    <count> ...                     further models, each in its own frame; a 0 ends the list

Per camera: ``q`` (w first) is **camera_from_world**, ``C`` the camera CENTRE in the model's world frame,
``f`` the focal length in pixels, ``radial`` VisualSfM's radial coefficient (it undistorts measured points).
Only the first model is read; further models (their own frames) are counted so a converter can say so.
Blank lines are allowed between blocks (VisualSfM writes them).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lsi_tools.core import numbers
from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.ingest.readers.text import decode_lines, parse_number, read_text, split_fields

FIELDS = "11 fields 'FILE f qw qx qy qz Cx Cy Cz radial 0'"
_NAMES = ("the focal length", "qw", "qx", "qy", "qz", "Cx", "Cy", "Cz", "the radial distortion", "the final 0")


@dataclass(frozen=True)
class NvmCameras:
    """The first model's cameras: names as written, and float64 arrays aligned with them."""

    path: Path
    names: list[str]
    focal: np.ndarray               # (N,) pixels
    q_cam_from_world: np.ndarray    # (N, 4) w, x, y, z as written (not normalised)
    centre: np.ndarray              # (N, 3) camera centres in the model's world frame
    radial: np.ndarray              # (N,) VisualSfM radial coefficient
    lines: np.ndarray               # (N,) 1-based line of each camera
    further_models: int             # models after the first that hold cameras (not read)


def _next_count(path: Path, lines: list[str], k: int, what: str) -> tuple[int, int]:
    """(count, index of its line) of the next non-blank line at or after ``k``; -1 count at the end of file."""
    while k < len(lines) and not lines[k].strip():
        k += 1
    if k >= len(lines) or (what == "camera" and lines[k].lstrip().startswith("#")):
        return -1, k
    tok = split_fields(lines[k])
    try:  # core.numbers: ASCII digits only, and no int() of thousands of digits
        if len(tok) != 1 or not tok[0].isdigit():
            raise ValueError(tok)
        return numbers.to_int(tok[0]), k
    except (ValueError, OverflowError):
        raise SourceLayoutError(path, k + 1, f"the {what} count (one integer)", repr(lines[k].strip()[:60])) from None


def _parse_block(path: Path, lines: list[str], start: int, count: int) -> tuple[list[str], np.ndarray]:
    """Names and (count, 10) numbers of the camera lines ``lines[start:start+count]``."""
    block = lines[start:start + count]
    if len(block) < count:
        raise SourceLayoutError(path, len(lines) + 1, f"{count} camera lines", f"{len(block)} before the end of file")
    toks = [split_fields(ln) for ln in block]
    bad = [i for i, t in enumerate(toks) if len(t) != 11]
    if bad:
        raise SourceLayoutError(path, start + bad[0] + 1, FIELDS, f"{len(toks[bad[0]])} fields")
    try:  # numpy reads as Python's float does ('1_0', Unicode digits): such a block takes the slow pass
        nums = None if numbers.maybe_extra("".join(block)) else np.array([t[1:] for t in toks],
                                                                          dtype=np.float64).reshape(-1, 10)
    except ValueError:
        nums = None
    if nums is None or not np.isfinite(nums).all():  # the slow pass names the line and the field
        for i, t in enumerate(toks):
            for v, what in zip(t[1:], _NAMES, strict=True):
                parse_number(v, path, start + i + 1, what)
        nums = np.array([[float(v) for v in t[1:]] for t in toks], dtype=np.float64).reshape(-1, 10)
    return [t[0] for t in toks], nums


def _count_further_models(path: Path, lines: list[str], k: int) -> int:
    """Models after the first (from line index ``k``, the first model's point count) that hold cameras; the
    model list ends at a 0, the end of the file, or the '#' comments VisualSfM writes before its PLY list."""
    more = 0
    while True:
        points, k = _next_count(path, lines, k, "3D point")
        if points < 0:
            return more
        k += 1 + points
        cams, k = _next_count(path, lines, k, "camera")
        if cams <= 0:
            return more
        more += 1
        k += 1 + cams


def read_nvm(path: Path) -> NvmCameras:
    """The first model's cameras of an NVM_V3 file; malformed lines are refused by line."""
    lines = decode_lines(path, read_text(path, "an NVM_V3 model file"))
    head = split_fields(lines[0]) if lines else []
    if not head or head[0] != "NVM_V3":
        raise SourceLayoutError(path, 1, "the header 'NVM_V3'", repr(lines[0][:40]) if lines else "an empty file")
    if len(head) > 1:
        raise SourceLayoutError(path, 1, "per-image calibration (the header 'NVM_V3' alone)", repr(lines[0][:60]))
    count, k = _next_count(path, lines, 1, "camera")
    if count < 0:
        raise SourceLayoutError(path, k + 1, "the camera count", "end of file")
    names, nums = _parse_block(path, lines, k + 1, count)
    if (nums[:, 9] != 0).any():
        i = int(np.flatnonzero(nums[:, 9] != 0)[0])
        last = split_fields(lines[k + 1 + i])[-1]
        raise SourceLayoutError(path, k + 2 + i, f"{FIELDS} (the last field 0)", repr(last))
    bad_f = ~(nums[:, 0] > 0)
    if bad_f.any():
        i = int(np.flatnonzero(bad_f)[0])
        raise SourceLayoutError(path, k + 2 + i, "a positive focal length", f"{nums[i, 0]:g}")
    seen: dict[str, int] = {}
    for i, name in enumerate(names):
        stem = name.rsplit(".", 1)[0]
        if stem in seen:
            raise SourceLayoutError(path, k + 2 + i, "each image once", f"{name!r} again (line {k + 2 + seen[stem]})")
        seen[stem] = i
    further = _count_further_models(path, lines, k + 1 + count)
    return NvmCameras(path, names, nums[:, 0].copy(), nums[:, 1:5].copy(), nums[:, 5:8].copy(), nums[:, 8].copy(),
                      np.arange(k + 2, k + 2 + count), further)


def read_nvm_cameras(path: Path) -> dict[str, tuple[float, float]]:
    """{image name without extension: (focal, radial)} of the first model (what Cambridge needs)."""
    cams = read_nvm(path)
    return {n.rsplit(".", 1)[0]: (float(f), float(r))
            for n, f, r in zip(cams.names, cams.focal.tolist(), cams.radial.tolist(), strict=True)}
