"""``--georef FILE``: how a SLAM world frame is placed in a projected CRS.

Two forms (YAML or JSON; see converters/rig.md)::

    crs: "+proj=utm +zone=32 +datum=WGS84"          # PROJ string or "EPSG:xxxx", must be projected (metres)
    vertical_datum: "ellipsoid"                      # optional, recorded as given
    crs_from_world: {scale: 1.0, q_wxyz: [w, x, y, z], t: [E, N, h]}   # p_crs = s R p_world + t

    crs: "EPSG:25832"
    fit_scale: true                                  # optional; false fits a rigid transform (metric SLAM)
    control_points:                                  # >= 3, not collinear
      - {world: [x, y, z], crs: [E, N, h]}
      - {world: [x, y, z], lla: [lat, lon, alt]}     # converted to the CRS by pyproj, height passed through

From control points the ``crs_from_world`` similarity is the Umeyama least-squares fit; every point's
residual is kept so the report can show how well the SLAM frame matches the survey.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.core.geo import Georef, lonlat_to_crs
from lsi_tools.core.geometry import DegenerateInputError, Sim3, quat_normalize, umeyama
from lsi_tools.ingest.readers.lined import get_field, get_numbers, line_of, load_lined
from lsi_tools.ingest.readers.rig_model import QUAT_TOL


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


def _check_crs(path: Path, doc: Any) -> str:
    from pyproj import CRS
    from pyproj.exceptions import CRSError

    crs = get_field(path, doc, "crs", str, "a PROJ string or 'EPSG:xxxx'")
    try:
        c = CRS.from_user_input(crs)
    except CRSError as e:
        raise SourceLayoutError(path, line_of(doc, "crs"), "a CRS pyproj understands", f"{crs!r} ({e})") from None
    if not c.is_projected:
        raise SourceLayoutError(path, line_of(doc, "crs"), "a projected CRS in metres (a Sim3 cannot map into "
                                "degrees)", crs)
    return crs


def read_georef_file(path: Path) -> GeorefFile:
    path = Path(path)
    if not path.is_file():
        raise SourceLayoutError(path, None, "a geo-reference file", "no such file")
    doc = load_lined(path)
    crs = _check_crs(path, doc)
    datum = str(get_field(path, doc, "vertical_datum", str, "a name", "unknown"))
    if "crs_from_world" in doc:
        sim = get_field(path, doc, "crs_from_world", dict, "{scale, q_wxyz, t}")
        scale = float(get_field(path, sim, "scale", (int, float), "a positive number"))
        if not scale > 0:
            raise SourceLayoutError(path, line_of(sim, "scale"), "a positive scale", repr(scale))
        q = get_numbers(path, sim, "q_wxyz", 4, "4 numbers (w, x, y, z)")
        if not abs(np.linalg.norm(q) - 1.0) <= QUAT_TOL:
            raise SourceLayoutError(path, line_of(sim, "q_wxyz"), "a rotation quaternion (unit norm)",
                                    f"norm {np.linalg.norm(q):.6g}")
        t = get_numbers(path, sim, "t", 3, "(E, N, h)")
        crs_from_world = Sim3(scale, quat_normalize(q)[0], t)
        doc_txt = "crs_from_world given in the geo-reference file"
        return GeorefFile(Georef(crs, crs_from_world, datum, doc_txt), "crs_from_world")
    pts = get_field(path, doc, "control_points", list, "a list of {world, crs|lla} pairs")
    world, target = _control_points(path, crs, pts)
    fit_scale = bool(get_field(path, doc, "fit_scale", bool, "true or false", True))
    try:
        crs_from_world, residuals = umeyama(world, target, with_scale=fit_scale)
    except DegenerateInputError as e:
        raise SourceLayoutError(path, line_of(doc, "control_points"), "at least 3 control points that are not "
                                "collinear", str(e)) from None
    doc_txt = (f"crs_from_world fitted to {len(world)} control points (Umeyama, "
               f"{'similarity' if fit_scale else 'rigid'}); max residual {residuals.max():.4f} m")
    return GeorefFile(Georef(crs, crs_from_world, datum, doc_txt), "control_points", residuals)


def _control_points(path: Path, crs: str, pts: list[Any]) -> tuple[np.ndarray, np.ndarray]:
    world, target = np.empty((len(pts), 3)), np.empty((len(pts), 3))
    lla_rows = []
    for i, p in enumerate(pts):
        world[i] = get_numbers(path, p, "world", 3, "(x, y, z) in the SLAM world frame")
        if "crs" in p:
            target[i] = get_numbers(path, p, "crs", 3, "(E, N, h) in the CRS")
        elif "lla" in p:
            lat, lon, alt = get_numbers(path, p, "lla", 3, "(lat, lon, alt) in degrees and metres")
            if not (-90 <= lat <= 90 and -180 <= lon <= 360):
                raise SourceLayoutError(path, line_of(p, "lla"), "latitude in [-90, 90] and longitude in degrees",
                                        f"{lat}, {lon}")
            target[i] = (lon, lat, alt)
            lla_rows.append(i)
        else:
            raise SourceLayoutError(path, line_of(p), "crs (E, N, h) or lla (lat, lon, alt)", "neither")
    if lla_rows:
        e, n = lonlat_to_crs(crs, target[lla_rows, 0], target[lla_rows, 1])
        target[lla_rows, 0], target[lla_rows, 1] = e, n
    return world, target
