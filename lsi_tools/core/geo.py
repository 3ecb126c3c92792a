"""Geo-reference: a CRS plus a ``crs_from_world`` similarity, and WGS84 coordinates of world points.

``p_crs = crs_from_world.apply(p_world)`` gives (easting, northing, height) in the CRS; the horizontal
part goes through pyproj to longitude/latitude, the height is passed through in the recorded vertical
datum (pyproj cannot convert a datum nobody stated).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from lsi_tools.core.errors import LsiError
from lsi_tools.core.geometry import Sim3


@dataclass(frozen=True)
class Georef:
    crs: str                 # PROJ string or "EPSG:xxxx"
    crs_from_world: Sim3
    vertical_datum: str = "unknown"
    doc: str = ""

    def to_json(self) -> dict[str, Any]:
        return {"crs": self.crs, "crs_from_world": self.crs_from_world.to_json(),
                "vertical_datum": self.vertical_datum, "doc": self.doc}

    @staticmethod
    def from_json(d: dict[str, Any]) -> Georef:
        return Georef(d["crs"], Sim3.from_json(d["crs_from_world"]), d.get("vertical_datum", "unknown"),
                      d.get("doc", ""))

    def wgs84(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lat, lon, height) of (N, 3) world points."""
        p = self.crs_from_world.apply(points_world)
        lon, lat = crs_to_lonlat(self.crs, p[:, 0], p[:, 1])
        return lat, lon, p[:, 2].copy()


@functools.lru_cache(maxsize=16)
def _transformer(crs: str, to_crs: bool = False) -> Any:
    """Building a pyproj Transformer costs ~10 ms; a release converts hundreds of scans with one CRS."""
    from pyproj import CRS, Transformer
    from pyproj.exceptions import CRSError

    try:
        src = CRS.from_user_input(crs)
    except CRSError as e:
        raise LsiError(f"not a usable CRS {crs!r}: {e}") from None
    wgs = CRS.from_epsg(4326)
    if to_crs:
        return Transformer.from_crs(wgs, src, always_xy=True)
    return Transformer.from_crs(src, wgs, always_xy=True)


def crs_to_lonlat(crs: str, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lon, lat = _transformer(crs).transform(np.asarray(x, float), np.asarray(y, float))
    return np.asarray(lon, float), np.asarray(lat, float)


def lonlat_to_crs(crs: str, lon: np.ndarray, lat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x, y = _transformer(crs, to_crs=True).transform(np.asarray(lon, float), np.asarray(lat, float))
    return np.asarray(x, float), np.asarray(y, float)
