"""Intrinsics of a frame table against their COLMAP camera model and image size: parameter count, finite
values, positive focal lengths, principal point inside the image. A pure table check: io runs it before
writing a dataset and ``lsi validate`` reports it."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from lsi_tools.core.checks import MAX_LISTED, Finding, rows_finding
from lsi_tools.core.columns import StringColumn

_MODELS = {  # COLMAP camera model -> (number of params, number of focal lengths); cx, cy follow the focals
    "SIMPLE_PINHOLE": (3, 1), "PINHOLE": (4, 2), "SIMPLE_RADIAL": (4, 1), "SIMPLE_RADIAL_FISHEYE": (4, 1),
    "RADIAL": (5, 1), "RADIAL_FISHEYE": (5, 1), "OPENCV": (8, 2), "OPENCV_FISHEYE": (8, 2),
    "FULL_OPENCV": (12, 2), "FOV": (5, 2), "THIN_PRISM_FISHEYE": (12, 2), "SIMPLE_DIVISION": (4, 1),
    "DIVISION": (5, 2), "SIMPLE_FISHEYE": (3, 1), "FISHEYE": (4, 2), "EUCM": (6, 2),
}


def _padded_params(frames: pa.Table) -> tuple[np.ndarray, np.ndarray]:
    """The params lists as an (N, longest) float64 matrix padded with NaN, and each row's length."""
    params = frames.column("params").combine_chunks()
    lens = pc.fill_null(pc.list_value_length(params), 0).to_numpy(zero_copy_only=False).astype(np.int64)
    flat = params.flatten().to_numpy(zero_copy_only=False).astype(np.float64)  # null lists hold no values
    longest = int(lens.max(initial=0))
    mat = np.full((len(lens), max(longest, 2)), np.nan)
    starts = np.cumsum(lens) - lens
    for j in range(longest):  # column by column: no index arrays as long as all the values together
        rows = np.flatnonzero(lens > j)
        mat[rows, j] = flat[starts[rows] + j]
    return mat, lens


def check_intrinsics(frames: pa.Table) -> list[Finding]:
    """camera_model, params and size must agree: param count, positive focals, principal point inside."""
    model = StringColumn(frames.column("camera_model"))  # strings made only for the rows a message names
    has_p = ~frames.column("params").is_null().to_numpy(zero_copy_only=False)
    has = pc.is_valid(frames.column("camera_model")).to_numpy(zero_copy_only=False) | has_p
    if not has.any():
        return []
    p, lens = _padded_params(frames)
    enc = pc.dictionary_encode(frames.column("camera_model")).combine_chunks()
    per_name = np.array([_MODELS.get(m, (-1, 0)) for m in enc.dictionary.to_pylist()] + [(-1, 0)])
    spec = per_name[pc.fill_null(enc.indices, len(enc.dictionary)).to_numpy(zero_copy_only=False)]
    n_exp, nf = spec[:, 0], np.maximum(spec[:, 1], 1)
    w = frames.column("width").to_numpy(zero_copy_only=False).astype(float)
    h = frames.column("height").to_numpy(zero_copy_only=False).astype(float)
    unknown = has & (n_exp < 0)
    count = has & ~unknown & (lens != n_exp)
    ok = has & ~unknown & ~count
    cols = np.arange(p.shape[1])
    finite = np.where(cols < np.maximum(n_exp, 0)[:, None], np.isfinite(p), True).all(1)
    focal_pos = np.where(cols < nf[:, None], p > 0, True).all(1)
    focal = ok & ~(finite & focal_pos)
    r = np.arange(len(p))
    cx, cy = p[r, np.minimum(nf, p.shape[1] - 2)], p[r, np.minimum(nf + 1, p.shape[1] - 1)]
    pp = ok & ~focal & ~((cx > 0) & (cx < w) & (cy > 0) & (cy < h))  # NaN size fails the test too
    ids = StringColumn(frames.column("image_id"))
    detail = {  # text only for the rows that get listed
        "unknown-camera-model": lambda i: f"model {model[i]!r}",
        "params-count": lambda i: f"{model[i]} needs {n_exp[i]} params, found {lens[i]}",
        "bad-focal": lambda i: f"{model[i]} params {p[i, :lens[i]].tolist()}",
        "principal-point-outside": lambda i: f"cx {cx[i]:g}, cy {cy[i]:g}, image {w[i]:.0f}x{h[i]:.0f}"}
    what = {"unknown-camera-model": (unknown, "camera_model unknown (expected a COLMAP model name)"),
            "params-count": (count, "wrong number of intrinsics params"),
            "bad-focal": (focal, "non-finite params or non-positive focal length"),
            "principal-point-outside": (pp, "principal point outside the image (or size unknown)")}
    out = []
    for code, (mask, text) in what.items():
        rows = np.flatnonzero(mask)
        if len(rows):
            out.append(rows_finding("error", code, text, rows, ids, [detail[code](i) for i in rows[:MAX_LISTED]]))
    return out
