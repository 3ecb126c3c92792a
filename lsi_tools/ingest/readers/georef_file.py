"""``--georef FILE``: how a SLAM world frame is placed in a projected or geocentric CRS.

Two forms (YAML or JSON; see converters/rig.md)::

    crs: "+proj=utm +zone=32 +datum=WGS84"          # PROJ string or "EPSG:xxxx": projected (metres) or
                                                     # geocentric (ECEF, EPSG:4978, metres); not geographic
    vertical_datum: "ellipsoid"                      # optional, recorded as given (geocentric: ellipsoidal)
    crs_from_world: {scale: 1.0, q_wxyz: [w, x, y, z], t: [E, N, h]}   # p_crs = s R p_world + t

    crs: "EPSG:25832"
    fit_scale: true                                  # optional; false fits a rigid transform (metric SLAM)
    control_points:                                  # >= 3, not collinear
      - {world: [x, y, z], crs: [E, N, h]}
      - {world: [x, y, z], lla: [lat, lon, alt]}     # converted to the CRS by pyproj: projected, the height
                                                     # is passed through; geocentric, it is ellipsoidal

Every number must be finite (NaN or infinity is refused at its line) and physically sensible (``core.geo``:
coordinates and offsets within MAX_COORD_M, a projected CRS's heights within MAX_HEIGHT_M, a scale within
[1e-6, 1e6]); the CRS may name no file or grid (``core.geo.checked_crs``). From control points the
``crs_from_world`` similarity is the Umeyama least-squares fit; every point's residual is kept so the
report can show how well the SLAM frame matches the survey.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lsi_tools.core.errors import LsiError, SourceLayoutError
from lsi_tools.core.geo import MAX_COORD_M, MAX_HEIGHT_M, Georef, crs_kind, lla_to_crs, out_of_range
from lsi_tools.core.geometry import DegenerateInputError, Sim3, quat_normalize, umeyama
from lsi_tools.ingest.readers.lined import get_field, get_numbers, line_of, load_lined
from lsi_tools.ingest.readers.rig_model import QUAT_TOL
from lsi_tools.ingest.readers.text import read_text


@dataclass(frozen=True)
class GeorefFile:
    georef: Georef
    method: str                                  # "crs_from_world" | "control_points"
    residuals_m: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"method": self.method}
        if len(self.residuals_m):
            out.update(residuals_m=[float(r) for r in self.residuals_m], rms_m=float(np.sqrt(np.mean(
                self.residuals_m ** 2))), max_m=float(self.residuals_m.max()))
        return out


def _check_crs(path: Path, doc: Any) -> tuple[str, str]:
    """The CRS string and its kind ('projected' or 'geocentric'); others are refused at the line."""
    crs = get_field(path, doc, "crs", str, "a PROJ string or 'EPSG:xxxx'")
    try:
        kind = crs_kind(crs)
    except LsiError as e:
        raise SourceLayoutError(path, line_of(doc, "crs"), "a CRS pyproj understands", f"{crs!r} ({e})") from None
    if kind == "geographic":
        raise SourceLayoutError(path, line_of(doc, "crs"), "a projected CRS in metres (e.g. UTM, EPSG:32632) or a "
                                "geocentric one (ECEF, EPSG:4978)", f"{crs!r}, a geographic CRS (degrees): a "
                                "similarity cannot map metres into degrees")
    if kind not in ("projected", "geocentric"):
        raise SourceLayoutError(path, line_of(doc, "crs"), "a projected CRS in metres (e.g. UTM, EPSG:32632) or a "
                                "geocentric one (ECEF, EPSG:4978)", f"{crs!r}, neither")
    return crs, kind


def _vertical_datum(path: Path, doc: Any, kind: str) -> str:
    datum = get_field(path, doc, "vertical_datum", str, "a name", None)
    if kind != "geocentric":
        return "unknown" if datum is None else datum
    if datum is not None and "ellipsoid" not in datum.lower():
        raise SourceLayoutError(path, line_of(doc, "vertical_datum"), "an ellipsoidal vertical datum (a geocentric "
                                "CRS gives ellipsoidal heights) or none", repr(datum))
    return "ellipsoidal (WGS84, EPSG:4979; from the geocentric CRS)"


def read_georef_file(path: Path) -> GeorefFile:
    path = Path(path)
    read_text(path, "a geo-reference file", "yaml_bytes")  # a regular file within the limits, before YAML reads it
    doc = load_lined(path)
    crs, kind = _check_crs(path, doc)
    datum = _vertical_datum(path, doc, kind)
    if "crs_from_world" in doc:
        sim = get_field(path, doc, "crs_from_world", dict, "{scale, q_wxyz, t}")
        scale = float(get_field(path, sim, "scale", (int, float), "a positive number"))
        if not 1e-6 <= scale <= 1e6:
            raise SourceLayoutError(path, line_of(sim, "scale"), "a positive scale (within 1e-6 ... 1e6)",
                                    repr(scale))
        q = get_numbers(path, sim, "q_wxyz", 4, "4 numbers (w, x, y, z)")
        if not abs(np.linalg.norm(q) - 1.0) <= QUAT_TOL:
            raise SourceLayoutError(path, line_of(sim, "q_wxyz"), "a rotation quaternion (unit norm)",
                                    f"norm {np.linalg.norm(q):.6g}")
        t = get_numbers(path, sim, "t", 3, "(E, N, h)")
        _in_range(path, line_of(sim, "t"), t, kind, "(E, N, h) / (X, Y, Z)")
        crs_from_world = Sim3(scale, quat_normalize(q)[0], t)
        doc_txt = "crs_from_world given in the geo-reference file"
        return GeorefFile(Georef(crs, crs_from_world, datum, doc_txt), "crs_from_world")
    pts = get_field(path, doc, "control_points", list, "a list of {world, crs|lla} pairs")
    world, target = _control_points(path, crs, kind, pts)
    fit_scale = bool(get_field(path, doc, "fit_scale", bool, "true or false", True))
    try:
        crs_from_world, residuals = umeyama(world, target, with_scale=fit_scale)
    except DegenerateInputError as e:
        raise SourceLayoutError(path, line_of(doc, "control_points"), "at least 3 control points that are not "
                                "collinear", str(e)) from None
    doc_txt = (f"crs_from_world fitted to {len(world)} control points (Umeyama, "
               f"{'similarity' if fit_scale else 'rigid'}); max residual {residuals.max():.4f} m")
    return GeorefFile(Georef(crs, crs_from_world, datum, doc_txt), "control_points", residuals)


def _in_range(path: Path, line: int | None, v: np.ndarray, kind: str, what: str) -> None:
    if out_of_range(v, kind) is not None:
        cap = f"+-{MAX_COORD_M:g} m" + (f" (heights +-{MAX_HEIGHT_M:g} m)" if kind == "projected" else "")
        raise SourceLayoutError(path, line, f"{what} within {cap}", " ".join(f"{x:g}" for x in np.ravel(v)))


def _control_points(path: Path, crs: str, kind: str, pts: list[Any]) -> tuple[np.ndarray, np.ndarray]:
    world, target = np.empty((len(pts), 3)), np.empty((len(pts), 3))
    lla_rows = []
    for i, p in enumerate(pts):
        world[i] = get_numbers(path, p, "world", 3, "(x, y, z) in the SLAM world frame")
        _in_range(path, line_of(p, "world"), world[i], "offset", "(x, y, z)")
        if "crs" in p:
            target[i] = get_numbers(path, p, "crs", 3, "(E, N, h) in the CRS")
            _in_range(path, line_of(p, "crs"), target[i], kind, "(E, N, h) / (X, Y, Z)")
        elif "lla" in p:
            lat, lon, alt = get_numbers(path, p, "lla", 3, "(lat, lon, alt) in degrees and metres")
            if not (-90 <= lat <= 90 and -180 <= lon <= 360):
                raise SourceLayoutError(path, line_of(p, "lla"), "latitude in [-90, 90] and longitude in degrees",
                                        f"{lat}, {lon}")
            if not abs(alt) <= MAX_HEIGHT_M:
                raise SourceLayoutError(path, line_of(p, "lla"), f"an altitude within +-{MAX_HEIGHT_M:g} m", f"{alt:g}")
            target[i] = (lon, lat, alt)
            lla_rows.append(i)
        else:
            raise SourceLayoutError(path, line_of(p), "crs (E, N, h) or lla (lat, lon, alt)", "neither")
    if lla_rows:
        lon, lat, h = target[lla_rows].T
        target[lla_rows] = lla_to_crs(crs, lat, lon, h)
    return world, target
