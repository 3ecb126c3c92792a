"""--georef files: a given crs_from_world, and a Sim3 fitted to control points (Umeyama) that must recover
a transform chosen by hand."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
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


# --------------------------------------------------------------------------- geocentric (ECEF) and bad numbers
A_WGS84, F_WGS84 = 6378137.0, 1 / 298.257223563
E2 = F_WGS84 * (2 - F_WGS84)


def ecef_of(lat_deg, lon_deg, h):
    """Geodetic -> ECEF by the textbook formula (prime vertical radius N)."""
    la, lo = np.radians(lat_deg), np.radians(lon_deg)
    n = A_WGS84 / np.sqrt(1 - E2 * np.sin(la) ** 2)
    return [(n + h) * np.cos(la) * np.cos(lo), (n + h) * np.cos(la) * np.sin(lo), (n * (1 - E2) + h) * np.sin(la)]


def test_ecef_points_to_lat_lon_ellipsoidal_height():
    from lsi_tools.core.geo import Georef
    from lsi_tools.core.geometry import Sim3

    g = Georef("EPSG:4978", Sim3.identity(), "ellipsoidal")
    b = A_WGS84 * (1 - F_WGS84)                       # polar radius
    pts = np.array([[A_WGS84, 0, 0],                  # equator, lon 0, on the ellipsoid
                    [0, A_WGS84 + 100.0, 0],          # equator, lon 90, 100 m up
                    [0, 0, b],                        # north pole
                    ecef_of(45.0, -30.0, 250.0)])
    lat, lon, h = g.wgs84(pts)
    np.testing.assert_allclose(lat, [0, 0, 90, 45], atol=1e-9)
    np.testing.assert_allclose(lon[[0, 1, 3]], [0, 90, -30], atol=1e-9)
    np.testing.assert_allclose(h, [0, 100, 0, 250], atol=1e-6)


# world = east-north-up at lat 0, lon 0: east -> ECEF +Y, north -> +Z, up -> +X, i.e. R = [[0,0,1],[1,0,0],
# [0,1,0]], 120 deg about (1, 1, 1): q = (cos 60, sin 60 / sqrt 3 (1, 1, 1)) = (0.5, 0.5, 0.5, 0.5).
ENU_AT_0_0 = {"scale": 1.0, "q_wxyz": [0.5, 0.5, 0.5, 0.5], "t": [A_WGS84, 0.0, 0.0]}


def test_geocentric_georef_file_and_lla_control_points(tmp_path):
    g = read_georef_file(write_georef(tmp_path / "g.yaml", {"crs": "EPSG:4978", "crs_from_world": ENU_AT_0_0}))
    assert g.georef.vertical_datum.startswith("ellipsoidal")
    np.testing.assert_allclose(g.georef.crs_from_world.apply([[0.0, 0.0, 10.0]]), [[A_WGS84 + 10, 0, 0]],
                               atol=1e-9)
    # lla control points are placed in ECEF with their height as ellipsoidal: the fit recovers ENU_AT_0_0.
    world = [[0, 0, 0], [100, 0, 0], [0, 100, 0], [0, 0, 50]]
    lla = [[0.0, 0.0, 0.0], [0.0, float(np.degrees(np.arctan2(100, A_WGS84))), float(np.hypot(A_WGS84, 100) - A_WGS84)]]
    ecef = [[A_WGS84, 0, 0], [A_WGS84, 100, 0], [A_WGS84, 0, 100], [A_WGS84 + 50, 0, 0]]
    pts = [{"world": world[0], "lla": lla[0]}, {"world": world[1], "lla": lla[1]},
           {"world": world[2], "crs": ecef[2]}, {"world": world[3], "crs": ecef[3]}]
    g = read_georef_file(write_georef(tmp_path / "p.yaml", {"crs": "EPSG:4978", "fit_scale": False,
                                                           "control_points": pts}))
    np.testing.assert_allclose(g.georef.crs_from_world.apply(world), ecef, atol=1e-6)
    assert g.residuals_m.max() < 1e-6


def test_convert_with_ecef_georef_uses_local_up(tmp_path):
    # cam0 = Rx(-90): optical axis world north (horizontal); cam1 = identity: optical axis world up.
    # In ECEF terms cam1 looks along +X and cam0 along +Z (Earth's axis): measured against ECEF z the
    # ceiling test would swap them; against local up it must not.
    cams = [camera("cam0", q=(S, -S, 0, 0)), camera("cam1")]
    paths = two_sample_capture(tmp_path / "src", cams, [(0.0, "cam0", "a.jpg"), (1.0, "cam1", "b.jpg")])
    geo = write_georef(tmp_path / "src" / "g.yaml", {"crs": "EPSG:4978", "crs_from_world": ENU_AT_0_0})
    rc = main(["convert", "rig", "--rig", str(paths["rig"]), "--trajectory", str(paths["trajectory"]),
               "--images", str(paths["images"]), str(tmp_path / "out"), "--georef", str(geo),
               "--max-gap-ms", "5000", "-q"])
    assert rc == 0
    ds = read_dataset(tmp_path / "out")
    assert column_array(ds.frames, "is_ceiling").tolist() == [False, True]
    # a.jpg at the world origin: ECEF (a, 0, 0) -> lat 0, lon 0, h 0. b.jpg: the rig at (2, 0, 0), 2 m east:
    # ECEF (a, 2, 0) -> lon = atan2(2, a), h = hypot(a, 2) - a.
    np.testing.assert_allclose(column_array(ds.frames, "lat"), [0, 0], atol=1e-12)
    np.testing.assert_allclose(column_array(ds.frames, "lon"), [0, np.degrees(np.arctan2(2, A_WGS84))], atol=1e-12)
    np.testing.assert_allclose(column_array(ds.frames, "geo_height"), [0, np.hypot(A_WGS84, 2) - A_WGS84],
                               atol=1e-6)
    assert ds.manifest["georef"]["vertical_datum"].startswith("ellipsoidal")
    assert ds.frames.column("upright_quarter_turns").to_pylist()[1] is None   # ceiling: no upright turn


@pytest.mark.parametrize("crs", ["EPSG:4326", "EPSG:4979", "+proj=longlat +datum=WGS84"])
def test_geographic_crs_is_refused_saying_so(tmp_path, crs):
    p = write_georef(tmp_path / "g.yaml", {"crs": crs, "crs_from_world": {"scale": 1, "q_wxyz": [1, 0, 0, 0],
                                                                          "t": [0, 0, 0]}})
    with pytest.raises(SourceLayoutError) as e:
        read_georef_file(p)
    msg = str(e.value)
    assert e.value.line == 1 and "geographic CRS (degrees)" in msg
    assert "projected" in msg and "geocentric" in msg and "EPSG:4978" in msg


def test_geocentric_with_another_vertical_datum_is_refused(tmp_path):
    p = write_georef(tmp_path / "g.yaml", {"crs": "EPSG:4978", "vertical_datum": "EGM96 geoid",
                                           "crs_from_world": ENU_AT_0_0})
    with pytest.raises(SourceLayoutError, match="ellipsoidal vertical datum") as e:
        read_georef_file(p)
    assert e.value.line == 2


NAN, INF = float("nan"), float("inf")


@pytest.mark.parametrize("case, key", [
    ("t-nan", "t:"), ("q-inf", "q_wxyz:"), ("scale-inf", "scale:"), ("world-nan", "world:"),
    ("crs-inf", "crs: ["), ("lla-nan", "lla:"),
])
def test_non_finite_numbers_are_refused_at_their_line(tmp_path, case, key):
    if case in ("t-nan", "q-inf", "scale-inf"):
        sim = {"scale": INF if case == "scale-inf" else 1.0, "q_wxyz": [1, 0, 0, INF if case == "q-inf" else 0],
               "t": [float(T0[0]), NAN if case == "t-nan" else float(T0[1]), float(T0[2])]}
        doc = {"crs": UTM32, "crs_from_world": sim}
    else:
        pts = [{"world": w, "crs": c} for w, c in zip(WORLD, CRS, strict=True)]
        if case == "world-nan":
            pts[2]["world"] = [0, NAN, 0]
        elif case == "crs-inf":
            pts[2]["crs"] = [INF, 0, 0]
        else:
            pts[2] = {"world": WORLD[2], "lla": [48.0, NAN, 500.0]}
        doc = {"crs": UTM32, "control_points": pts}
    p = tmp_path / "g.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
    lines = p.read_text().splitlines()
    want = [i for i, s in enumerate(lines, 1) if key in s and (".nan" in s or ".inf" in s)]
    if case == "scale-inf":
        want = [i for i, s in enumerate(lines, 1) if "scale:" in s]
    with pytest.raises(SourceLayoutError, match="finite") as e:
        read_georef_file(p)
    assert e.value.line == want[0], (e.value, lines)


def test_non_finite_georef_exits_1_in_one_line(tmp_path):
    from kit import assert_refused, convert

    paths = two_sample_capture(tmp_path / "src", [camera("cam0")], [(0.0, "cam0", "a.jpg")])
    geo = write_georef(tmp_path / "src" / "g.yaml", {"crs": UTM32, "crs_from_world": {
        "scale": 1.0, "q_wxyz": [1, 0, 0, 0], "t": [NAN, 0, 0]}})
    res = convert("rig", "--rig", paths["rig"], "--trajectory", paths["trajectory"], "--images", paths["images"],
                  tmp_path / "out", "--georef", geo)
    assert_refused(res, f"{geo}:", "finite")
    assert not (tmp_path / "out").exists()
