"""Undistortion for ``lsi prepare --undistort``: the stored images resampled to an ideal pinhole camera.

Models (COLMAP parameter orders, FORMATS.md): SIMPLE_RADIAL ``f, cx, cy, k``; RADIAL ``f, cx, cy, k1, k2``;
OPENCV ``fx, fy, cx, cy, k1, k2, p1, p2``; FULL_OPENCV ``fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6``
(OpenCV's rational model, same order); OPENCV_FISHEYE ``fx, fy, cx, cy, k1, k2, k3, k4`` (equidistant, Kalibr's
"equidistant"). PINHOLE and SIMPLE_PINHOLE have nothing to undo: their pixels pass through unchanged.

The new camera (a choice the issue left open): **the same image size and the same fx, fy, cx, cy** as the
stored camera, as a PINHOLE model. Near the principal point the undistorted image has the scale of the stored
one, the pose does not change, and the intrinsics are known without a search. For barrel distortion (k1 < 0,
every fisheye) the undistorted view is slightly narrower than the stored one and has no empty pixels; for
pincushion distortion the corners that no stored pixel reaches are black.

Pixel conventions: params are COLMAP's (the centre of the top-left pixel is (0.5, 0.5), so scaling an image
by 1/f scales the intrinsics by 1/f exactly); OpenCV counts pixel centres from 0, so the principal point is
moved by 0.5 on the way into OpenCV. The images are undistorted at the size they are decoded at (libjpeg's
reduced decode, factor f), with the intrinsics divided by f: the same geometry at 1/f^2 of the work. The
remap tables are built once per (camera, decoded size) and kept (``undistort_maps`` is memoised), in
OpenCV's fixed-point form (1/32 pixel), bilinear, black outside the stored image.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import cv2
import numpy as np

# model -> (number of params, number of focal lengths); cx, cy follow the focals, distortion the rest
MODELS = {"SIMPLE_PINHOLE": (3, 1), "PINHOLE": (4, 2), "SIMPLE_RADIAL": (4, 1), "RADIAL": (5, 1),
          "OPENCV": (8, 2), "FULL_OPENCV": (12, 2), "OPENCV_FISHEYE": (8, 2)}
NEW_CAMERA = "PINHOLE with the stored camera's fx, fy, cx, cy and size (lsi_tools.torch.undistort)"


def pinhole_params(model: str, params: Sequence[float]) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) of the undistorted image, at the stored size (the new-camera rule above)."""
    nf = MODELS[model][1]
    fx, fy = (params[0], params[0]) if nf == 1 else (params[0], params[1])
    return float(fx), float(fy), float(params[nf]), float(params[nf + 1])


def opencv_distortion(model: str, params: Sequence[float]) -> tuple[np.ndarray, bool] | None:
    """OpenCV's distortion coefficients of a camera and whether it is the fisheye model; None for pinholes."""
    p = [float(v) for v in params]
    if model in ("PINHOLE", "SIMPLE_PINHOLE"):
        return None
    if model == "SIMPLE_RADIAL":
        return np.array([p[3], 0.0, 0.0, 0.0]), False
    if model == "RADIAL":
        return np.array([p[3], p[4], 0.0, 0.0]), False
    if model == "OPENCV":
        return np.array(p[4:8]), False
    if model == "FULL_OPENCV":
        return np.array(p[4:12]), False
    if model == "OPENCV_FISHEYE":
        return np.array(p[4:8]).reshape(4, 1), True
    raise KeyError(model)


@lru_cache(maxsize=64)
def undistort_maps(model: str, params: tuple[float, ...], factor: int,
                   shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray] | None:
    """Fixed-point remap tables for a (height, width) decode at 1/``factor`` of the stored camera."""
    dist = opencv_distortion(model, params)
    if dist is None:
        return None
    coeffs, fisheye = dist
    fx, fy, cx, cy = pinhole_params(model, params)
    K = np.array([[fx / factor, 0.0, cx / factor - 0.5], [0.0, fy / factor, cy / factor - 0.5], [0.0, 0.0, 1.0]])
    size = (int(shape[1]), int(shape[0]))
    if fisheye:
        m1, m2 = cv2.fisheye.initUndistortRectifyMap(K, coeffs, np.eye(3), K, size, cv2.CV_32FC1)
    else:
        m1, m2 = cv2.initUndistortRectifyMap(K, coeffs, None, K, size, cv2.CV_32FC1)
    fixed1, fixed2 = cv2.convertMaps(m1, m2, cv2.CV_16SC2)
    return fixed1, fixed2


def undistort(img: np.ndarray, model: str, params: Sequence[float], factor: int = 1) -> np.ndarray:
    """``img`` (a decode of the stored image at 1/``factor``) resampled to the new pinhole camera."""
    maps = undistort_maps(model, tuple(float(v) for v in params), int(factor), img.shape[:2])
    if maps is None:
        return img
    return cv2.remap(img, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


__all__ = ["MODELS", "NEW_CAMERA", "opencv_distortion", "pinhole_params", "undistort", "undistort_maps"]
