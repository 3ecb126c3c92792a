"""Compare a converted dataset folder with a synthetic capture's ground truth."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from lsi_tools.core.errors import LsiError
from lsi_tools.core.footer import open_parquet
from lsi_tools.core.geometry import position_error, rotation_error_deg
from lsi_tools.core.io import FRAMES


def _key(image_ids: list[str]) -> list[str]:
    """'<scan>/<loc>-cam<k>' from any image id that ends with it (converters prefix ids differently)."""
    return ["/".join(i.split("/")[-2:]) for i in image_ids]


def compare_to_ground_truth(capture: str | Path, dataset: str | Path) -> dict[str, Any]:
    """Largest pose and lat/lon/height differences between a dataset's frames and ground_truth.parquet."""
    with open_parquet(Path(capture) / "ground_truth.parquet") as g, open_parquet(Path(dataset) / FRAMES) as f:
        gt, fr = g.read(), f.read()  # both through the checked opener: they may come from anywhere
    row = {k: i for i, k in enumerate(_key(gt.column("image_id").to_pylist()))}
    keys = _key(fr.column("image_id").to_pylist())
    missing = [k for k in keys if k not in row]
    if missing:
        raise LsiError(f"{dataset}: {len(missing)} frame(s) not in the ground truth, e.g. {missing[0]}")
    idx = np.array([row[k] for k in keys], dtype=np.int64)

    def col(table: Any, name: str, sel: np.ndarray | None = None) -> np.ndarray:
        a = np.array(table.column(name).to_pylist(), dtype=np.float64)
        return a if sel is None else a[sel]

    out = {
        "frames": len(keys), "ground_truth_images": gt.num_rows,
        "max_position_error_m": float(position_error(col(fr, "world_from_cam_t"),
                                                     col(gt, "world_from_cam_t", idx)).max(initial=0.0)),
        "max_rotation_error_deg": float(rotation_error_deg(col(fr, "world_from_cam_q"),
                                                           col(gt, "world_from_cam_q", idx)).max(initial=0.0)),
    }
    for name in ("lat", "lon", "geo_height"):
        if fr.column(name).null_count < fr.num_rows:
            out[f"max_{name}_difference"] = float(np.nanmax(np.abs(col(fr, name) - col(gt, name, idx)),
                                                            initial=0.0))
    return out
