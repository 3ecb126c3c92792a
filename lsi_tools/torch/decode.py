"""Decoding images at reduced size, the upright rotation and the PoseNet resize rule.

A 4592x3448 JPEG holds 16 megapixels, but the regressor sees 224x224. libjpeg can scale by 1/2, 1/4 or
1/8 inside the inverse DCT, which skips most of the work; OpenCV exposes this as
``cv2.IMREAD_REDUCED_COLOR_{2,4,8}``. :func:`reduction_factor` picks the largest factor that keeps the
shorter side at or above the size the caller resizes to next, so the final resize only ever shrinks.
For PNG (no DCT) OpenCV decodes fully and shrinks; the result has the same size rule.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.core.imagesize import image_size
from lsi_tools.core.limits import check_pixels

_FLAGS = {1: cv2.IMREAD_COLOR, 2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4,
          8: cv2.IMREAD_REDUCED_COLOR_8}


def reduction_factor(width: int, height: int, short_side: int | None) -> int:
    """Largest f in (1, 2, 4, 8) with ceil(min(width, height) / f) >= short_side (1 if short_side is None)."""
    if short_side is None:
        return 1
    short = min(width, height)
    for f in (8, 4, 2):
        if -(-short // f) >= short_side:
            return f
    return 1


def resized_shape(height: int, width: int, short_side: int) -> tuple[int, int]:
    """(height, width) after scaling the shorter side to ``short_side`` (longer side rounded)."""
    if height <= width:
        return short_side, max(1, int(round(width * short_side / height)))
    return max(1, int(round(height * short_side / width))), short_side


def read_rgb(path: str | Path, short_side: int | None = None, size: tuple[int, int] | None = None) -> np.ndarray:
    """(H, W, 3) uint8 RGB of an image file, decoded at the coarsest scale whose shorter side is still
    >= ``short_side``. ``size`` = (width, height) of the stored image if known (else read from the header).
    """
    path = Path(path)
    if not path.is_file():  # (OpenCV would print a warning of its own before returning nothing)
        raise SourceLayoutError(path, None, "an image OpenCV can decode (JPEG or PNG)", "no such file")
    hw, hh = image_size(path)  # the header, never the table, says how much a decode takes: checked first
    check_pixels(path, hw, hh)
    factor = 1
    if short_side is not None:
        w, h = size if size is not None else (hw, hh)
        factor = reduction_factor(w, h, short_side)
    try:
        bgr = cv2.imread(str(path), _FLAGS[factor])
    except cv2.error as e:
        why = " ".join(str(e).split())[-120:]
        raise SourceLayoutError(path, None, "an image OpenCV can decode (JPEG or PNG)", why) from None
    if bgr is None:
        raise SourceLayoutError(path, None, "an image OpenCV can decode (JPEG or PNG)", "undecodable data")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def upright(img: np.ndarray, quarter_turns: int | None) -> np.ndarray:
    """The image turned ``quarter_turns`` times counter-clockwise (np.rot90 k, the schema's convention)."""
    k = int(quarter_turns or 0) % 4
    return np.ascontiguousarray(np.rot90(img, k)) if k else img


def resize_short(img: np.ndarray, short_side: int) -> np.ndarray:
    """Scale (H, W, C) uint8 so the shorter side is ``short_side``; area averaging when shrinking."""
    h, w = img.shape[:2]
    nh, nw = resized_shape(h, w, short_side)
    if (nh, nw) == (h, w):
        return img
    interp = cv2.INTER_AREA if nh < h else cv2.INTER_LINEAR
    return cv2.resize(img, (nw, nh), interpolation=interp)


def load_upright(path: str | Path, short_side: int | None, quarter_turns: int | None = 0,
                 size: tuple[int, int] | None = None) -> np.ndarray:
    """Reduced decode, upright rotation and exact resize: the image as the regressor's protocol wants it."""
    img = upright(read_rgb(path, short_side, size), quarter_turns)
    return resize_short(img, short_side) if short_side is not None else img
