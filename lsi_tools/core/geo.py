"""Geo-reference: a CRS plus a ``crs_from_world`` similarity, and WGS84 coordinates of world points.

``p_crs = crs_from_world.apply(p_world)`` gives coordinates in the CRS, which is one of

- projected (metres): (easting, northing, height); the horizontal part goes through pyproj to
  longitude/latitude, the height is passed through in the recorded vertical datum (pyproj cannot convert
  a datum nobody stated);
- geocentric (ECEF, e.g. EPSG:4978, metres): (X, Y, Z); pyproj turns them into latitude, longitude and
  ellipsoidal height on WGS84 (EPSG:4979), so the vertical datum is the ellipsoid.

Geographic CRSs (degrees) cannot be the target of a similarity and are refused by the readers.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from lsi_tools.core.errors import LsiError
from lsi_tools.core.geometry import Sim3, matrix_to_quat, quat_multiply

WGS84_2D, WGS84_3D = 4326, 4979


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
        """(lat, lon, height) of (N, 3) world points; for a geocentric CRS the height is ellipsoidal."""
        p = self.crs_from_world.apply(points_world)
        if crs_kind(self.crs) == "geocentric":
            lon, lat, h = _transformer(self.crs, WGS84_3D).transform(p[:, 0], p[:, 1], p[:, 2])
            return np.asarray(lat, float), np.asarray(lon, float), np.asarray(h, float)
        lon, lat = crs_to_lonlat(self.crs, p[:, 0], p[:, 1])
        return lat, lon, p[:, 2].copy()

    def level_from_world_q(self, points_world: np.ndarray) -> np.ndarray:
        """(N, 4) rotations from the world frame into a local level frame at each point (z = local up, x and y
        horizontal): the CRS axes for a projected CRS, east-north-up at the point for a geocentric one."""
        n = len(points_world)
        q = np.broadcast_to(self.crs_from_world.q, (n, 4))
        if crs_kind(self.crs) != "geocentric":
            return np.array(q)
        lat, lon, _ = self.wgs84(points_world)
        return quat_multiply(matrix_to_quat(enu_from_ecef(lat, lon)), q)


def first_off_earth(lat: np.ndarray, lon: np.ndarray, height: np.ndarray) -> int | None:
    """Index of the first point whose latitude, longitude or height is not finite or out of range (a camera
    centre far beyond the planet, from a huge coordinate in a pose or geo-reference file), else None."""
    lat, lon, height = (np.asarray(a, float) for a in (lat, lon, height))
    ok = np.isfinite(lat) & np.isfinite(lon) & np.isfinite(height) & (np.abs(lat) <= 90) & (np.abs(lon) <= 180)
    bad = np.flatnonzero(~ok)
    return int(bad[0]) if len(bad) else None


def enu_from_ecef(lat_deg: np.ndarray, lon_deg: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations from ECEF axes to east-north-up at geodetic latitude/longitude (degrees)."""
    la, lo = np.radians(np.asarray(lat_deg, float)), np.radians(np.asarray(lon_deg, float))
    sla, cla, slo, clo = np.sin(la), np.cos(la), np.sin(lo), np.cos(lo)
    zero = np.zeros_like(la)
    return np.stack([np.stack([-slo, clo, zero], -1),
                     np.stack([-sla * clo, -sla * slo, cla], -1),
                     np.stack([cla * clo, cla * slo, sla], -1)], -2)


@functools.lru_cache(maxsize=16)
def crs_kind(crs: str) -> str:
    """'projected', 'geocentric', 'geographic' or 'other' (pyproj's reading of the CRS)."""
    c = _crs(crs)
    if c.is_geocentric:
        return "geocentric"
    if c.is_projected:
        return "projected"
    if c.is_geographic:
        return "geographic"
    return "other"


def _crs(crs: str) -> Any:
    from pyproj import CRS
    from pyproj.exceptions import CRSError

    try:
        return CRS.from_user_input(crs)
    except CRSError as e:
        raise LsiError(f"not a usable CRS {crs!r}: {e}") from None


@functools.lru_cache(maxsize=16)
def _transformer(crs: str, epsg: int = WGS84_2D, to_crs: bool = False) -> Any:
    """Building a pyproj Transformer costs ~10 ms; a release converts hundreds of scans with one CRS."""
    from pyproj import CRS, Transformer

    src, wgs = _crs(crs), CRS.from_epsg(epsg)
    if to_crs:
        return Transformer.from_crs(wgs, src, always_xy=True)
    return Transformer.from_crs(src, wgs, always_xy=True)


def crs_to_lonlat(crs: str, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lon, lat = _transformer(crs).transform(np.asarray(x, float), np.asarray(y, float))
    return np.asarray(lon, float), np.asarray(lat, float)


def lonlat_to_crs(crs: str, lon: np.ndarray, lat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x, y = _transformer(crs, to_crs=True).transform(np.asarray(lon, float), np.asarray(lat, float))
    return np.asarray(x, float), np.asarray(y, float)


def lla_to_crs(crs: str, lat: np.ndarray, lon: np.ndarray, h: np.ndarray) -> np.ndarray:
    """(N, 3) CRS coordinates of latitude, longitude (degrees) and height: a geocentric CRS takes the height
    as ellipsoidal (WGS84) and gives (X, Y, Z); a projected one gives (E, N) and passes the height through."""
    lat, lon, h = (np.asarray(v, float) for v in (lat, lon, h))
    if crs_kind(crs) == "geocentric":
        x, y, z = _transformer(crs, WGS84_3D, to_crs=True).transform(lon, lat, h)
        return np.stack([x, y, z], -1).astype(float)
    e, n = lonlat_to_crs(crs, lon, lat)
    return np.stack([e, n, h], -1)
