"""--georef files: a given crs_from_world, and a Sim3 fitted to control points (Umeyama) that must recover
a transform chosen by hand."""

from __future__ import annotations

import numpy as np
import pytest
from pyproj import Transformer
from rig_fakes import S, camera, two_sample_capture, write_georef

from lsi_tools.cli import main
from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.core.io import read_dataset
from lsi_tools.core.schema import column_array
from lsi_tools.ingest.readers.georef_file import read_georef_file

UTM32 = "EPSG:32632"
T0 = np.array([690000.0, 5330000.0, 500.0])
WORLD = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]]
# crs = 2 * Rz(90) @ world + T0, with Rz(90)(x, y, z) = (-y, x, z), worked out point by point:
CRS = (T0 + np.array([[0, 0, 0], [0, 2, 0], [-2, 0, 0], [0, 0, 2], [-2, 2, 2]])).tolist()


def test_given_crs_from_world(tmp_path):
    g = read_georef_file(write_georef(tmp_path / "g.yaml", {
        "crs": UTM32, "vertical_datum": "ellipsoid",
        "crs_from_world": {"scale": 1.0, "q_wxyz": [S, 0, 0, S], "t": T0.tolist()}}))
    assert g.method == "crs_from_world" and g.georef.vertical_datum == "ellipsoid"
    assert np.allclose(g.georef.crs_from_world.apply([[1.0, 0, 0]]), T0 + [0, 1, 0])


def test_control_points_recover_a_known_sim3(tmp_path):
    g = read_georef_file(write_georef(tmp_path / "g.yaml", {
        "crs": UTM32, "control_points": [{"world": w, "crs": c} for w, c in zip(WORLD, CRS, strict=True)]}))
    sim = g.georef.crs_from_world
    assert sim.scale == pytest.approx(2.0, abs=1e-12)
    assert np.allclose(sim.q, [S, 0, 0, S], atol=1e-12)
    assert np.allclose(sim.t, T0, atol=1e-7)
    assert g.method == "control_points" and g.residuals_m.max() < 1e-7 and len(g.residuals_m) == 5


def test_control_points_in_lat_lon(tmp_path):
    to_ll = Transformer.from_crs(UTM32, "EPSG:4326", always_xy=True)
    pts = []
    for w, c in zip(WORLD, CRS, strict=True):
        lon, lat = to_ll.transform(c[0], c[1])
        pts.append({"world": w, "lla": [float(lat), float(lon), c[2]]})
    g = read_georef_file(write_georef(tmp_path / "g.yaml", {"crs": UTM32, "control_points": pts}))
    assert g.georef.crs_from_world.scale == pytest.approx(2.0, abs=1e-9)
    assert np.allclose(g.georef.crs_from_world.t, T0, atol=1e-5)


def test_rigid_fit_and_residuals_of_a_bad_point(tmp_path):
    crs = [list(c) for c in CRS]
    crs[4][2] += 0.5   # one surveyed point is 0.5 m off in height
    g = read_georef_file(write_georef(tmp_path / "g.yaml", {
        "crs": UTM32, "fit_scale": False,
        "control_points": [{"world": w, "crs": c} for w, c in zip(WORLD, crs, strict=True)]}))
    assert g.georef.crs_from_world.scale == 1.0
    assert g.residuals_m.max() > 0.1 and g.to_json()["max_m"] == pytest.approx(g.residuals_m.max())


@pytest.mark.parametrize("points,needle", [
    ([[0, 0, 0], [1, 1, 1], [2, 2, 2], [3, 3, 3]], "collinear"),
    ([[0, 0, 0], [1, 0, 0]], "at least 3"),
])
def test_degenerate_control_points(tmp_path, points, needle):
    p = write_georef(tmp_path / "g.yaml", {"crs": UTM32, "control_points": [
        {"world": w, "crs": (T0 + w).tolist()} for w in points]})
    with pytest.raises(SourceLayoutError, match=needle) as e:
        read_georef_file(p)
    assert e.value.path == str(p) and e.value.line == 2


def test_geographic_crs_is_refused(tmp_path):
    p = write_georef(tmp_path / "g.yaml", {"crs": "EPSG:4326",
                                           "crs_from_world": {"scale": 1, "q_wxyz": [1, 0, 0, 0], "t": [0, 0, 0]}})
    with pytest.raises(SourceLayoutError, match="projected"):
        read_georef_file(p)


def test_convert_with_control_points_writes_lat_lon(tmp_path):
    paths = two_sample_capture(tmp_path / "src", [camera("cam0")], [(0.0, "cam0", "a.jpg"), (1.0, "cam0", "b.jpg")])
    geo = write_georef(tmp_path / "src" / "g.yaml", {
        "crs": UTM32, "control_points": [{"world": w, "crs": c} for w, c in zip(WORLD, CRS, strict=True)]})
    rc = main(["convert", "rig", "--rig", str(paths["rig"]), "--trajectory", str(paths["trajectory"]),
               "--images", str(paths["images"]), str(tmp_path / "out"), "--georef", str(geo),
               "--max-gap-ms", "5000", "-q"])
    assert rc == 0
    ds = read_dataset(tmp_path / "out")
    # b.jpg is at world (2, 0, 0) -> crs T0 + 2 * (0, 2, 0) = T0 + (0, 4, 0); lat/lon by pyproj directly.
    lon, lat = Transformer.from_crs(UTM32, "EPSG:4326", always_xy=True).transform(T0[0], T0[1] + 4.0)
    assert column_array(ds.frames, "lat")[1] == pytest.approx(lat, abs=1e-9)
    assert column_array(ds.frames, "lon")[1] == pytest.approx(lon, abs=1e-9)
    assert column_array(ds.frames, "geo_height")[1] == pytest.approx(500.0, abs=1e-7)
    assert ds.manifest["georef"]["fit"]["method"] == "control_points"
