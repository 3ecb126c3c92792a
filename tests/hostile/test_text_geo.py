"""Issue 21 (6, 7): a CRS from a source file may name no file or grid (PROJ would open it), pyproj errors are
one line, and geo-reference numbers must be physically sensible (refused at the element)."""

from __future__ import annotations

from pathlib import Path

import pytest
from hostile_kit import assert_one_line, run_cli
from navvis_fakes import tiny_release, write_georef
from rig_fakes import camera, two_sample_capture
from rig_fakes import write_georef as write_georef_yaml

from lsi_tools.core.errors import LsiError
from lsi_tools.core.geo import Georef, crs_kind
from lsi_tools.core.geometry import Sim3

SCAN = "2020-01-01_10.00.00"
EVIL = ["+proj=tmerc +lon_0=11 +nadgrids=/etc/passwd", "+proj=utm +zone=32 +geoidgrids=/etc/shadow",
        "+init=epsg:4326", "+init=/etc/passwd:x", "+proj=pipeline +step +proj=hgridshift +grids=/etc/passwd",
        "+proj=tmerc +lon_0=11 +datum=@/etc/passwd", "+proj=hgridshift +grids=~/x.tif",
        "+proj=tmerc +lon_0=11 +ellps=../../etc/passwd", "+proj=tmerc +lon_0=11 +nadgrids=@null",
        "+proj=tmerc +lon_0=11 +file=/etc/passwd", "urn:ogc:def:crs:EPSG::4326", "/etc/passwd", ""]


@pytest.mark.parametrize("proj", EVIL)
def test_crs_naming_a_file_is_refused_before_pyproj(proj: str) -> None:
    with pytest.raises(LsiError, match="not a usable CRS"):
        crs_kind(proj)


def test_plain_crs_strings_still_work() -> None:
    for crs, kind in (("EPSG:25832", "projected"), ("epsg:4978", "geocentric"),
                      ("+proj=tmerc +ellps=WGS84 +lon_0=11.567708817421758 +lat_0=48.14895397684235", "projected"),
                      ("+proj=utm +zone=32 +datum=WGS84 +units=m +no_defs +type=crs", "projected")):
        assert crs_kind(crs) == kind


def test_manifest_crs_is_checked_too() -> None:
    """A dataset.json is a file too: a Georef read back from one goes through the same check."""
    g = Georef("+proj=tmerc +nadgrids=/etc/passwd", Sim3(1.0, [1.0, 0, 0, 0], [0.0, 0, 0]))  # type: ignore[arg-type]
    with pytest.raises(LsiError, match="nadgrids"):
        g.wgs84([[0.0, 0.0, 0.0]])  # type: ignore[arg-type]


@pytest.mark.parametrize("proj", EVIL[:3])
def test_navvis_proj_with_grid_is_one_line_at_the_element(tmp_path: Path, proj: str) -> None:
    src = tiny_release(tmp_path / "src")
    write_georef(src / "geo-reference.xml", {SCAN: ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))}, proj=proj)
    res = run_cli("convert", "navvis-indoor", src, tmp_path / "out", "-q")
    assert_one_line(res, "geo-reference.xml", "bundle/georeference/proj")


@pytest.mark.parametrize(("field", "value"), [("z", "1e300"), ("z", "-2e5"), ("angle", "1e300"), ("angle", "90"),
                                              ("tx", "1e300"), ("z", "1_0"), ("angle", "１")])
def test_navvis_georef_numbers_in_physical_range(tmp_path: Path, field: str, value: str) -> None:
    src = tiny_release(tmp_path / "src")
    write_georef(src / "geo-reference.xml", {SCAN: ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))})
    geo = src / "geo-reference.xml"
    text = geo.read_text()
    if field == "tx":
        text = text.replace("<x>0.0</x>", f"<x>{value}</x>", 1)
        where = "translation"
    else:
        text = text.replace(f"<{field}>0.0</{field}>", f"<{field}>{value}</{field}>", 1)
        where = f"bundle/georeference/{field}"
    assert value in text
    geo.write_text(text)
    res = run_cli("convert", "navvis-indoor", src, tmp_path / "out", "-q")
    assert_one_line(res, "geo-reference.xml", where)


@pytest.mark.parametrize("doc", [
    {"crs": "+proj=utm +zone=32 +nadgrids=/etc/passwd", "crs_from_world": {"scale": 1.0, "q_wxyz": [1, 0, 0, 0],
                                                                          "t": [0, 0, 0]}},
    {"crs": "EPSG:25832", "crs_from_world": {"scale": 1.0, "q_wxyz": [1, 0, 0, 0], "t": [690000.0, 5.3e6, 1e300]}},
    {"crs": "EPSG:25832", "crs_from_world": {"scale": 1e30, "q_wxyz": [1, 0, 0, 0], "t": [690000.0, 5.3e6, 0]}},
])
def test_rig_georef_file_refused_at_its_line(tmp_path: Path, doc: dict) -> None:
    paths = two_sample_capture(tmp_path / "src", [camera("cam0")], [(0.5, "cam0", "a.jpg")])
    geo = write_georef_yaml(tmp_path / "src" / "georef.yaml", doc)
    res = run_cli("convert", "rig", "--rig", paths["rig"], "--trajectory", paths["trajectory"], "--images",
                  paths["images"], tmp_path / "out", "--georef", geo, "-q")
    assert_one_line(res, "georef.yaml:")
