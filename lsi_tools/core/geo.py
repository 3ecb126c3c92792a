"""Geo-reference: a CRS plus a ``crs_from_world`` similarity, and WGS84 coordinates of world points.

``p_crs = crs_from_world.apply(p_world)`` gives coordinates in the CRS, which is one of

- projected (metres): (easting, northing, height); the horizontal part goes through pyproj to
  longitude/latitude, the height is passed through in the recorded vertical datum (pyproj cannot convert
  a datum nobody stated);
- geocentric (ECEF, e.g. EPSG:4978, metres): (X, Y, Z); pyproj turns them into latitude, longitude and
  ellipsoidal height on WGS84 (EPSG:4979), so the vertical datum is the ellipsoid.

Geographic CRSs (degrees) cannot be the target of a similarity and are refused by the readers.

A CRS comes from a source file, so it may name no file: it is either ``EPSG:<code>`` or a PROJ string of
``+key=value`` / ``+flag`` terms whose keys are in ``PROJ_KEYS`` and whose values are numbers (lists) or plain
names (``checked_crs``). That refuses ``+nadgrids=/etc/passwd``, ``+geoidgrids=``, ``+init=`` (which reads a
file), ``+proj=pipeline`` and its steps, and any '@', '/', '~' or '\\' in a value: PROJ would open such
files (or fetch them). Datums PROJ expands to its own bundled grids (``+datum=NAD27``) stay allowed: PROJ looks
those up in its own data folder only. pyproj's CRSError/ProjError becomes an LsiError.

``MAX_COORD_M``, ``MAX_HEIGHT_M`` and ``MAX_ANGLE_RAD`` bound the numbers a geo-reference gives (see there).
"""

from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from lsi_tools.core.errors import LsiError
from lsi_tools.core.geometry import Sim3, matrix_to_quat, quat_multiply

WGS84_2D, WGS84_3D = 4326, 4979
# Physically sensible ranges for a geo-reference's numbers, refused at their element beyond: a coordinate or frame
# offset in a projected or geocentric CRS (Earth's radius is 6.4e6 m, UTM northings stay below 1e7 m); a height or
# vertical offset (the deepest mine and the highest flight are within 1e5 m); a rotation angle in radians.
MAX_COORD_M = 5e7
MAX_HEIGHT_M = 1e5
MAX_ANGLE_RAD = 2 * math.pi
# PROJ parameters a CRS from a source file may use: projections and their numeric parameters, ellipsoid and
# datum names, units, axis order. Nothing that names a file, a grid, an init file or a pipeline.
PROJ_KEYS = frozenset({
    "proj", "zone", "south", "north", "ellps", "datum", "a", "b", "rf", "f", "es", "e", "R", "R_A",
    "lat_0", "lon_0", "lat_1", "lat_2", "lat_ts", "lonc", "alpha", "gamma", "k", "k_0", "x_0", "y_0", "h",
    "units", "vunits", "to_meter", "towgs84", "pm", "axis", "no_defs", "wktext", "type", "over", "no_uoff",
    "no_rot", "czech", "approx", "algo", "variant"})
_PROJ_TERM = re.compile(r"\+([A-Za-z_][A-Za-z0-9_]*)(?:=([A-Za-z0-9_.,+-]+))?")
_PLAIN_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
_NUMBERS = re.compile(r"[+-]?[0-9.eE+-]+(?:,[+-]?[0-9.eE+-]+)*")
_EPSG = re.compile(r"EPSG:[0-9]{1,6}", re.IGNORECASE)


def out_of_range(values: np.ndarray, kind: str = "projected") -> int | None:
    """Index of the first (E, N, h) / (X, Y, Z) row beyond the sensible ranges above (a projected CRS's height
    within MAX_HEIGHT_M, everything else within MAX_COORD_M), or None."""
    v = np.atleast_2d(np.asarray(values, float))
    cap = np.full(v.shape[1], MAX_COORD_M)
    if kind != "geocentric" and v.shape[1] == 3:
        cap[2] = MAX_HEIGHT_M
    bad = np.flatnonzero(~(np.abs(v) <= cap).all(axis=1))
    return int(bad[0]) if len(bad) else None


def checked_crs(crs: str) -> str:
    """``crs`` when it is ``EPSG:<code>`` or a PROJ string of allowed terms (module docstring), else LsiError
    saying which term is refused. Checked before pyproj sees it: pyproj would open the files it names."""
    if not isinstance(crs, str) or not crs.strip():
        raise LsiError("not a usable CRS: expected 'EPSG:<code>' or a PROJ string, found an empty one")
    text = crs.strip()
    if _EPSG.fullmatch(text):
        return crs
    if len(text) > 1000 or not text.startswith("+"):
        raise LsiError(f"not a usable CRS {text[:60]!r}: expected 'EPSG:<code>' or a PROJ string '+proj=...'")
    for term in text.split():
        m = _PROJ_TERM.fullmatch(term)
        key, value = (m.group(1), m.group(2)) if m else (None, None)
        if m is None or key not in PROJ_KEYS:
            raise LsiError(f"not a usable CRS {text[:60]!r}: the term {term[:40]!r} is not allowed (a CRS from a "
                           "source file may use only plain projection parameters: no grid, file, init or pipeline)")
        if value is not None and not (_PLAIN_NAME.fullmatch(value) or _NUMBERS.fullmatch(value)):
            raise LsiError(f"not a usable CRS {text[:60]!r}: {term[:40]!r} is neither a number nor a plain name")
        if key == "proj" and value in ("pipeline", "pop", "push", "hgridshift", "vgridshift", "xyzgridshift",
                                       "deformation", "gridshift", "tinshift"):
            raise LsiError(f"not a usable CRS {text[:60]!r}: +proj={value} reads grids or chains steps")
    return crs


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
    from pyproj.exceptions import CRSError, ProjError

    checked_crs(crs)
    try:
        return CRS.from_user_input(crs)
    except (CRSError, ProjError) as e:
        raise LsiError(f"not a usable CRS {crs[:80]!r}: {str(e)[:200]}") from None


@functools.lru_cache(maxsize=16)
def _transformer(crs: str, epsg: int = WGS84_2D, to_crs: bool = False) -> Any:
    """Building a pyproj Transformer costs ~10 ms; a release converts hundreds of scans with one CRS."""
    from pyproj import CRS, Transformer
    from pyproj.exceptions import CRSError, ProjError

    src, wgs = _crs(crs), CRS.from_epsg(epsg)
    try:
        if to_crs:
            return Transformer.from_crs(wgs, src, always_xy=True)
        return Transformer.from_crs(src, wgs, always_xy=True)
    except (CRSError, ProjError) as e:
        raise LsiError(f"not a usable CRS {crs[:80]!r}: {str(e)[:200]}") from None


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
