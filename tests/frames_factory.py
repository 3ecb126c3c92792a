"""Small hand-made frame tables for tests (imported by test modules; tests/ is on sys.path under pytest)."""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from lsi_tools.core.schema import build_frames


def grid_frames(n_loc: int = 4, cams: int = 2, spacing: float = 1.0, seq: str = "s1",
                q: np.ndarray | None = None, t: np.ndarray | None = None) -> pa.Table:
    """n_loc locations on a line along x, ``cams`` cameras each (by default identity rotation, centre at
    the location; ``q``/``t`` replace the poses)."""
    n = n_loc * cams
    loc = np.repeat(np.arange(n_loc), cams)
    cam = np.tile(np.arange(cams), n_loc)
    if t is None:
        t = np.zeros((n, 3))
        t[:, 0] = loc * spacing
    if q is None:
        q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    return build_frames({
        "image_id": [f"{seq}/{i:05d}-cam{k}" for i, k in zip(loc, cam, strict=True)],
        "dataset": ["test"] * n, "scene": ["scene"] * n, "sequence": [seq] * n,
        "location_id": [f"{seq}/{i:05d}" for i in loc], "camera_id": [f"cam{k}" for k in cam],
        "world_from_cam_q": q, "world_from_cam_t": t,
        "is_ceiling": np.zeros(n, bool),
    })


def minimal_manifest() -> dict:
    return {"name": "test", "source": {"format": "test"}, "licence": "CC0", "world_frame": {"name": "w"},
            "georef": None}
