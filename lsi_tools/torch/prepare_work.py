"""The per-image work of ``lsi prepare``, shared by its engines: where cached files live, the jobs of a
block of frame rows, and the function that renders one cached PNG (see ``prepare`` for the layout).

Every cached file is checkable on its own: a PNG carries a CRC-32 per chunk, so a file is kept on a rerun only
when its chunks all check out, it ends with IEND and its shorter side is the cache's size (``cached_ok``);
anything else (truncated, damaged, of another size) is rendered again. Before an image is decoded its header
gives its size: more pixels than limit ``pixels`` is refused, and the pixels decoded at once by all threads
stay within one such image (``DecodeBudget``), so the memory of a run does not grow with its workers.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import struct
import threading
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa

from lsi_tools.core.atomic import atomic_file
from lsi_tools.core.checks import path_escapes
from lsi_tools.core.errors import LsiError, SourceLayoutError
from lsi_tools.core.imagesize import image_size
from lsi_tools.core.io import FRAMES
from lsi_tools.core.limits import check_pixels, limit

CACHE = "cache"
# the frame columns the per-image work reads (the Ray engine reads only these)
WORK_COLUMNS = ["image_id", "image_path", "upright_quarter_turns", "width", "height", "camera_model", "params"]


def cache_dir(root: str | Path, size: int, undistorted: bool = False) -> Path:
    return Path(root) / CACHE / (f"images-{int(size)}" + ("-undistorted" if undistorted else ""))


NAME_MAX = 255  # bytes of one file name on the file systems lsi writes to
_KEEP = 200     # bytes of a long name kept before its hash


def cache_name(name: str) -> str:
    """The cached file's name for an image file named ``name``: ``name + '.png'``, or, when that would pass
    NAME_MAX bytes, the name's first 200 bytes (cut at a character) + '~' + 16 hex digits of its SHA-256 + '.png'
    (222 bytes at most; distinct long names stay distinct)."""
    raw = name.encode("utf-8", "surrogateescape")
    if len(raw) + 4 <= NAME_MAX:
        return f"{name}.png"
    head = raw[:_KEEP].decode("utf-8", "ignore")  # 'ignore' drops a character cut in half
    return f"{head}~{hashlib.sha256(raw).hexdigest()[:16]}.png"


def cached_path(root: str | Path, size: int, image_path: str, undistorted: bool = False) -> Path:
    """Where the cached copy of ``image_path`` (relative to the dataset folder) lives."""
    rel = Path(image_path)
    return cache_dir(root, size, undistorted) / rel.parent / cache_name(rel.name)


def relative_inside(rel: str, where: Path, image_id: str) -> str:
    """``rel`` normalised, or a SourceLayoutError if it is absolute or climbs out of the dataset folder.

    The check is lexical on purpose: with ``--images link`` the files are symlinks that point outside
    the folder by design; only the *name* in frames.parquet must stay inside.
    """
    norm = os.path.normpath(rel)
    if path_escapes(rel):
        raise SourceLayoutError(where, image_id, "an image_path inside the dataset folder", repr(rel))
    return norm


# One image's work: (source, destination, size, quarter turns, stored (w, h) or None, (model, params) or None)
Job = tuple[Path, Path, int, int, "tuple[int, int] | None", "tuple[str, tuple[float, ...]] | None"]


def render(src: Path, size: int, turns: int, wh: tuple[int, int] | None,
           camera: tuple[str, tuple[float, ...]] | None) -> bytes:
    """The cached PNG's bytes: reduced decode, [undistortion,] upright rotation, exact resize."""
    from lsi_tools.torch.decode import load_upright, read_rgb, reduction_factor, resize_short, upright
    from lsi_tools.torch.undistort import undistort

    if camera is None:
        img = load_upright(src, size, turns, wh)
    else:
        w, h = wh if wh is not None else (0, 0)  # the checks make sure a camera comes with its size
        f = reduction_factor(w, h, size)
        img = read_rgb(src, size, wh)
        if abs(img.shape[1] - w / f) >= 1 or abs(img.shape[0] - h / f) >= 1:
            raise SourceLayoutError(src, None, f"a {w}x{h} image (as frames.parquet says)",
                                    f"{img.shape[1] * f}x{img.shape[0] * f}")
        img = resize_short(upright(undistort(img, camera[0], camera[1], f), turns), size)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise LsiError(f"{src}: OpenCV could not encode the cached PNG")
    return bytes(buf.tobytes())


class DecodeBudget:
    """Pixels being decoded at once by all threads, at most ``capacity`` (one image of limit ``pixels``): a
    thread whose image does not fit waits until others are done. A larger image alone takes it all."""

    def __init__(self, capacity: int | None = None) -> None:
        self.capacity = capacity or limit("pixels")
        self.free = self.capacity
        self._cond = threading.Condition()

    @contextmanager
    def hold(self, pixels: int) -> Iterator[None]:
        need = max(1, min(int(pixels), self.capacity))
        with self._cond:
            self._cond.wait_for(lambda: self.free >= need)
            self.free -= need
        try:
            yield
        finally:
            with self._cond:
                self.free += need
                self._cond.notify_all()


def cached_ok(path: Path, size: int) -> bool:
    """Whether ``path`` is a whole PNG (every chunk's CRC right, IEND last) whose shorter side is ``size``."""
    try:
        data = path.read_bytes()
    except OSError:
        return False
    if data[:8] != b"\x89PNG\r\n\x1a\n" or data[12:16] != b"IHDR" or len(data) < 33:
        return False
    w, h = struct.unpack(">II", data[16:24])
    return min(w, h) == size and _png_whole(data)


def check_whole(src: Path) -> bool:
    """Refuse a source image that was cut short or damaged, before the decoder sees it (libjpeg would fill a
    truncated JPEG with grey and libpng would print its complaint to the terminal): a PNG's chunks must all
    check out; a JPEG must end its last scan with an EOI marker (0xFFD9 cannot occur inside coded data).
    Returns whether it is a JPEG (read from the bytes already in hand)."""
    try:
        data = src.read_bytes()
    except OSError as e:
        raise SourceLayoutError(src, None, "a readable image file", e.strerror or str(e)) from None
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        if not _png_whole(data):
            raise SourceLayoutError(src, None, "a whole PNG (each chunk's CRC right, IEND last)",
                                    "a truncated or damaged file")
    elif data[:2] == b"\xff\xd8" and data.rfind(b"\xff\xd9") < data.rfind(b"\xff\xda"):
        raise SourceLayoutError(src, None, "a whole JPEG (an end-of-image marker after its last scan)",
                                "a truncated file")
    return data[:2] == b"\xff\xd8"


def _png_whole(data: bytes) -> bool:
    at, end = 8, len(data)
    while at + 12 <= end:
        (n,) = struct.unpack(">I", data[at:at + 4])
        stop = at + 12 + n
        if stop > end or zlib.crc32(data[at + 4:at + 8 + n]) != struct.unpack(">I", data[stop - 4:stop])[0]:
            return False
        if data[at + 4:at + 8] == b"IEND":
            return stop == end
        at = stop
    return False


def _decoded_pixels(jpeg: bool, w: int, h: int, size: int) -> int:
    """Pixels the decoder holds for this image: JPEG decodes at 1/f scale (``decode.reduction_factor``)."""
    from lsi_tools.torch.decode import reduction_factor

    f_ = reduction_factor(w, h, size) if jpeg else 1
    return -(-w // f_) * -(-h // f_)


def write_one(job: Job, budget: DecodeBudget | None = None) -> bool:
    """Write one cached image unless a whole one is there already; True if written. The header is read and
    checked (limit ``pixels``) before decoding; a decoder's own error becomes one SourceLayoutError."""
    src, dest, size, turns, wh, camera = job
    if dest.is_file() and cached_ok(dest, size):
        return False
    w, h = image_size(src)
    check_pixels(src, w, h)
    jpeg = check_whole(src)
    with budget.hold(_decoded_pixels(jpeg, w, h, size)) if budget is not None else contextlib.nullcontext():
        try:
            data = render(src, size, turns, wh, camera)
        except cv2.error as e:
            why = " ".join(str(e).split())[-120:]
            raise SourceLayoutError(src, None, "an image OpenCV can decode (JPEG or PNG)", why) from None
        except MemoryError:
            raise SourceLayoutError(src, None, "an image that fits in memory when decoded", f"{w}x{h}") from None
    with atomic_file(dest) as tmp:
        tmp.write_bytes(data)
    return True


def jobs_of(root: Path, frames: pa.Table, size: int, undistort: bool) -> list[Job]:
    """The jobs of the rows of ``frames`` (WORK_COLUMNS) that have an image; paths checked (SourceLayoutError)."""
    paths = frames.column("image_path").to_pylist()
    ids = frames.column("image_id").to_pylist()
    turns = np.nan_to_num(np.asarray(frames.column("upright_quarter_turns").to_numpy(zero_copy_only=False),
                                     float), nan=0).astype(int)
    w = np.asarray(frames.column("width").to_numpy(zero_copy_only=False), float)
    h = np.asarray(frames.column("height").to_numpy(zero_copy_only=False), float)
    models = frames.column("camera_model").to_pylist() if undistort else None
    params = frames.column("params").to_pylist() if undistort else None
    jobs: list[Job] = []
    for i, p in enumerate(paths):
        if p is None:
            continue
        rel = relative_inside(p, root / FRAMES, ids[i])
        wh = (int(w[i]), int(h[i])) if np.isfinite(w[i]) and np.isfinite(h[i]) else None
        cam = (models[i], tuple(params[i])) if models is not None and params is not None else None
        jobs.append((root / rel, cached_path(root, size, rel, undistort), size, int(turns[i]), wh, cam))
    return jobs
