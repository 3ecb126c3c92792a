"""NavVis Indoor converter: hand-made trees with hand-computed values, bad input, and the real release."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ONE_LOCATION_SCAN, TUM_LSI_SCAN
from kit import assert_refused, snapshot
from kit import convert as lsi_convert
from navvis_fakes import release_with_norms, six_camera_pose, tiny_release, write_georef, write_poses
from scipy.spatial.transform import Rotation

from lsi_tools.cli import main
from lsi_tools.core.io import read_dataset
from lsi_tools.core.schema import pose_arrays

S = np.sqrt(0.5)
SCAN = "2020-01-01_10.00.00"


def convert(src, out, *extra):
    return main(["convert", "navvis-indoor", str(src), str(out), "-q", *extra])


def test_world_pose_and_geo_by_hand(tmp_path):
    # root_from_scan: 90 deg about z, then +(10, 20, 3). Camera at scan point (1, 0, 1.5), identity rotation.
    write_poses(tmp_path / "src" / "poses" / f"{SCAN}_poses.xml",
                [("00000-cam0", (1.0, 0.0, 1.5), (1.0, 0.0, 0.0, 0.0))])
    write_georef(tmp_path / "src" / "geo-reference.xml", {SCAN: ((10.0, 20.0, 3.0), (S, 0.0, 0.0, S))},
                 angle=np.pi / 2, z=100.0)
    assert convert(tmp_path / "src", tmp_path / "out") == 0
    ds = read_dataset(tmp_path / "out")
    q, t = pose_arrays(ds.frames)
    np.testing.assert_allclose(t, [[10.0, 21.0, 4.5]], atol=1e-12)  # Rz90 (1,0,1.5) + (10,20,3)
    np.testing.assert_allclose(q, [[S, 0, 0, S]], atol=1e-15)
    # Geo: [E, N] = Rz(pi/2) (10, 21) = (-21, 10); height 4.5 + 100.
    row = ds.frames.to_pylist()[0]
    assert row["geo_height"] == pytest.approx(104.5, abs=1e-12)
    a, e2, lat0 = 6378137.0, 0.00669437999014, np.radians(48.1)
    m = a * (1 - e2) / (1 - e2 * np.sin(lat0) ** 2) ** 1.5   # meridian radius of curvature
    n = a / np.sqrt(1 - e2 * np.sin(lat0) ** 2)               # prime vertical radius
    assert row["lat"] == pytest.approx(48.1 + np.degrees(10.0 / m), abs=1e-8)
    assert row["lon"] == pytest.approx(11.5 + np.degrees(-21.0 / (n * np.cos(lat0))), abs=1e-8)
    assert row["image_id"] == f"{SCAN}/00000-cam0" and row["location_id"] == f"{SCAN}/00000"
    assert row["image_path"] is None and ds.manifest["images"]["mode"] == "none"


def test_rig_and_ceiling_and_upright(tmp_path):
    tiny_release(tmp_path / "src")
    assert convert(tmp_path / "src", tmp_path / "out") == 0
    ds = read_dataset(tmp_path / "out")
    rig = ds.manifest["rigs"][SCAN]
    # cam1 = cam0 rotated 180 deg about x and 0.1 m higher: rig_from_cam1 = (Rx180, (0, 0, -0.1)) in cam0 axes
    np.testing.assert_allclose(rig["cameras"]["cam1"]["rig_from_cam_t"], [0.0, 0.0, 0.1], atol=1e-12)
    np.testing.assert_allclose(rig["cameras"]["cam1"]["rig_from_cam_q"], [0.0, 1.0, 0.0, 0.0], atol=1e-12)
    assert rig["max_deviation_m"] < 1e-12
    # cam0 identity: optical axis = world z (straight up) -> ceiling; cam1 looks down -> not ceiling.
    ceiling = dict(zip(ds.frames.column("camera_id").to_pylist(), ds.frames.column("is_ceiling").to_pylist(),
                       strict=True))
    assert ceiling == {"cam0": True, "cam1": False}
    assert convert(tmp_path / "src", tmp_path / "out2", "--ceiling-camera", "cam1") == 0
    ceiling = dict(zip(read_dataset(tmp_path / "out2").frames.column("camera_id").to_pylist(),
                       read_dataset(tmp_path / "out2").frames.column("is_ceiling").to_pylist(), strict=True))
    assert ceiling == {"cam0": False, "cam1": True}


def test_images_linked_with_sizes(tmp_path):
    src = tiny_release(tmp_path / "src", n_loc=1)
    img = src / "images" / SCAN
    img.mkdir(parents=True)
    # A minimal JPEG header: SOI, then SOF0 with height 6 and width 4.
    (img / "00000-cam0.jpg").write_bytes(b"\xff\xd8\xff\xc0\x00\x11\x08\x00\x06\x00\x04\x03" + b"\x00" * 20)
    assert convert(src, tmp_path / "out") == 0
    ds = read_dataset(tmp_path / "out")
    rows = {r["camera_id"]: r for r in ds.frames.to_pylist()}
    assert rows["cam0"]["image_path"] == f"images/{SCAN}/00000-cam0.jpg"
    assert (rows["cam0"]["width"], rows["cam0"]["height"]) == (4, 6)
    assert (tmp_path / "out" / rows["cam0"]["image_path"]).is_symlink()
    assert rows["cam1"]["image_path"] is None
    assert any("1 of 2 images missing" in n for n in ds.manifest["notes"])
    assert main(["validate", str(tmp_path / "out")]) == 0


@pytest.mark.parametrize("case, expect", [
    ("malformed", "_poses.xml:"),
    ("missing-scan", "geo-reference.xml:bundle: expected a <dataset> for scan"),
    ("bad-id", "pose[1]/id: expected an id like '00000-cam0', found '0000x-cam1'"),
    ("nan", "pose[0] (id '00000-cam0')/translation/y: expected a finite number, found 'nan'"),
    ("missing-element", "pose[0]: expected <id>, <translation>"),
    ("non-unit", "pose[0] (id '00000-cam0')/rotation: expected a unit rotation quaternion (|norm - 1| <= 1e-05), "
                 "found norm 2"),
])
def test_bad_input_exit_1_names_file_and_element(tmp_path, capsys, case, expect):
    src = tiny_release(tmp_path / "src", n_loc=1)
    poses = src / "poses" / f"{SCAN}_poses.xml"
    text = poses.read_text()
    if case == "malformed":
        poses.write_text(text.replace("</translation>", "</translaton>", 1))
    elif case == "missing-scan":
        write_georef(src / "geo-reference.xml", {"2019-01-01_10.00.00": ((0, 0, 0), (1, 0, 0, 0))})
    elif case == "bad-id":
        poses.write_text(text.replace("<id>00000-cam1</id>", "<id>0000x-cam1</id>"))
    elif case == "nan":
        poses.write_text(text.replace("<y>0.0</y>", "<y>nan</y>", 1))
    elif case == "missing-element":
        poses.write_text(text.replace("<z>1.8</z>", "", 1))
    elif case == "non-unit":
        poses.write_text(text.replace("<w>1.0</w>", "<w>2.0</w>", 1))
    assert convert(src, tmp_path / "out") == 1
    err = capsys.readouterr().err
    assert expect in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["src"]


def test_refuses_existing_out(tmp_path, capsys):
    src = tiny_release(tmp_path / "src")
    assert convert(src, tmp_path / "out") == 0
    assert convert(src, tmp_path / "out") == 1
    assert "already exists" in capsys.readouterr().err
    assert convert(src, tmp_path / "out", "--overwrite") == 0


# ----------------------------------------------------------------------------- the real release
@pytest.fixture(scope="module")
def tum(navvis_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("tum") / "ds"
    assert main(["convert", "navvis-indoor", str(navvis_root), str(out), "--scan", TUM_LSI_SCAN, "-q"]) == 0
    return read_dataset(out)


def test_real_tum_lsi_counts_ceiling_and_geo(tum):
    f = tum.frames
    assert f.num_rows == 1314 and tum.manifest["counts"]["locations"] == 219
    cams = np.array(f.column("camera_id").to_pylist())
    ceiling = np.array(f.column("is_ceiling").to_pylist())
    assert np.array_equal(ceiling, cams == "cam5")
    row = f.to_pylist()[0]
    assert row["image_id"] == f"{TUM_LSI_SCAN}/00000-cam0"
    assert row["lat"] == pytest.approx(48.149286, abs=1e-6) and row["lon"] == pytest.approx(11.568304, abs=1e-6)
    assert tum.manifest["rigs"][TUM_LSI_SCAN]["max_deviation_m"] < 1e-9
    turns = {r["camera_id"]: r["upright_quarter_turns"] for r in f.to_pylist()}
    assert turns == {"cam0": 1, "cam1": 1, "cam2": 1, "cam3": 1, "cam4": 1, "cam5": None}


def test_real_first_pose_independent_of_our_quaternion_code(tum, navvis_root):
    # Literal values of 00000-cam0 (poses XML) and of the scan's root_from_scan (geo-reference.xml).
    c_scan = np.array([0.5454248473961074150651029, 0.6987749508383479524198378, 1.819033987612582503601288])
    q_scan = [0.6500684630348992909532058, -0.2898431506508890587170413, -0.6364800048941104959610016,
              -0.2971449894196538377144634]
    t_root, q_root = np.array([-39.72370529174805, 41.183658599853516, 15.151419639587402]), \
        [0.3131637591099081, 0.0, 0.0, 0.9496991390106276]
    r_root = Rotation.from_quat([*q_root[1:], q_root[0]])  # scipy is x, y, z, w
    r_cam = Rotation.from_quat([*q_scan[1:], q_scan[0]])
    q, t = pose_arrays(tum.frames)
    np.testing.assert_allclose(t[0], r_root.apply(c_scan) + t_root, atol=1e-12)
    expect = (r_root * r_cam).as_matrix()
    from lsi_tools.core.geometry import quat_to_matrix
    np.testing.assert_allclose(quat_to_matrix(q[0])[0], expect, atol=1e-12)


def test_real_official_split_reproduces_lists(tum, navvis_root, capsys):
    assert main(["split", str(tum.root), "--name", "official", "--mode", "official"]) == 0
    from lsi_tools.core.io import read_split
    table, info = read_split(tum.root, "official")
    got = {s: sorted(i + ".jpg" for i, v in zip(table.column("image_id").to_pylist(),
                                                table.column("split").to_pylist(), strict=True) if v == s)
           for s in ("train", "test")}
    for s in ("train", "test"):
        want = sorted(x.strip() for x in (navvis_root / f"tum-lsi_{s}.txt").read_text().splitlines() if x.strip())
        assert got[s] == want
    assert (len(got["train"]), len(got["test"])) == (875, 220)
    assert info["achieved"]["min_train_test_distance_m"] < 0.01  # the 00157/00158 near-duplicate
    assert "train 875, test 220" in capsys.readouterr().out


def test_real_one_location_scan_and_two_scans(navvis_root, tmp_path):
    assert main(["convert", "navvis-indoor", str(navvis_root), str(tmp_path / "one"), "--scan",
                 ONE_LOCATION_SCAN, "-q"]) == 0
    one = read_dataset(tmp_path / "one")
    assert one.frames.num_rows == 6 and one.manifest["counts"]["locations"] == 1
    assert main(["convert", "navvis-indoor", str(navvis_root), str(tmp_path / "both"), "-q"]) == 0
    both = read_dataset(tmp_path / "both")
    assert both.frames.num_rows == 1320 and set(both.manifest["rigs"]) == {TUM_LSI_SCAN, ONE_LOCATION_SCAN}
    # The two scans share the root frame: their first cameras are metres apart, not kilometres.
    _, t = pose_arrays(both.frames)
    assert np.linalg.norm(t[both.frames.column("sequence").to_pylist().index(ONE_LOCATION_SCAN)] - t[0]) < 500


def _tree_values(data: bytes):
    """Ids and numbers through the standard library's element tree: the independent reference."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(data)
    ids = [p.findtext("id").strip() for p in root]
    vals = [[float(p.findtext(f"{g}/{a}")) for g, axes in (("translation", "xyz"), ("rotation", "wxyz"))
             for a in axes] for p in root]
    return ids, np.array(vals)


@pytest.mark.parametrize("variant", ["as-written", "comment", "entity", "attribute", "crlf"])
def test_fast_and_tree_tiers_agree(tmp_path, variant):
    from lsi_tools.ingest.readers import navvis_xml

    # cam5 written with the real release's kind of norm (1 + 1.2e-6): both tiers renormalise it alike
    src = release_with_norms(tmp_path / "src", {SCAN: 2}, {(SCAN, 5): 1 + 1.2e-6})
    path = src / "poses" / f"{SCAN}_poses.xml"
    data = path.read_bytes()
    data = {"as-written": data,
            "comment": data.replace(b"<pose>", b"<!-- c --><pose>", 1),
            "entity": data.replace(b"<id>00000-cam0</id>", b"<id>&#48;0000-cam0</id>"),
            "attribute": data.replace(b"<pose>", b'<pose kind="a">', 1),
            "crlf": data.replace(b"\n", b"\r\n")}[variant]
    fast = navvis_xml._fast_poses(data)
    # only the release's exact shape takes the fast tier; everything else must go through the tree
    assert (fast is not None) == (variant in ("as-written", "crlf"))
    ids, vals = _tree_values(data)
    got = navvis_xml.read_poses(path, data)
    assert got.ids == ids
    np.testing.assert_array_equal(got.t, vals[:, :3])
    np.testing.assert_array_equal(got.q, vals[:, 3:] / np.linalg.norm(vals[:, 3:], axis=1, keepdims=True))
    assert got.renormalised == 2 and got.max_norm_error == pytest.approx(1.2e-6, rel=1e-6)


def test_real_release_takes_fast_tier_bit_exact(navvis_root):
    from lsi_tools.ingest.readers import navvis_xml

    data = (navvis_root / "poses" / f"{TUM_LSI_SCAN}_poses.xml").read_bytes()
    fast = navvis_xml._fast_poses(data)
    assert fast is not None
    ids, vals = _tree_values(data)
    assert fast[0] == ids
    np.testing.assert_array_equal(fast[1], vals)


def test_unusable_proj_string_names_file_and_element(tmp_path, capsys):
    src = tiny_release(tmp_path / "src", n_loc=1)
    geo = src / "geo-reference.xml"
    geo.write_text(geo.read_text().replace("+proj=tmerc +ellps=WGS84", "+proj=nonsense +ellps=WGS84"))
    assert convert(src, tmp_path / "out") == 1
    e = capsys.readouterr().err
    assert "geo-reference.xml:bundle/georeference/proj: expected a PROJ string pyproj accepts" in e
    assert not (tmp_path / "out").exists()


def test_overwrite_says_old_splits_are_gone(tmp_path, capsys):
    src = tiny_release(tmp_path / "src", n_loc=3)
    out = tmp_path / "out"
    assert main(["convert", "navvis-indoor", str(src), str(out)]) == 0
    assert main(["split", str(out), "--name", "r", "--mode", "random", "--test-fraction", "0.4", "-q"]) == 0
    capsys.readouterr()
    assert main(["convert", "navvis-indoor", str(src), str(out), "--overwrite"]) == 0
    assert "its split(s) r were removed" in capsys.readouterr().err
    assert not (out / "splits").exists()


def test_report_overview_shows_rig_rigidity_and_geo_accuracy(tmp_path):
    from lsi_tools.validate import validate_dataset

    src = tiny_release(tmp_path / "src", n_loc=3)
    assert convert(src, tmp_path / "out") == 0
    overview = next(s for s in validate_dataset(tmp_path / "out").sections if s["id"] == "overview")
    (rig,) = overview["data"]["rigs"]
    # the fake rig is exactly rigid (cam1 = cam0 turned 180 deg about x, 0.1 m higher at every location)
    assert rig[0] == SCAN and rig[1] == 2 and rig[2] < 1e-12 and rig[3] < 1e-9
    assert any("constant offset of about 3 m" in t for t in overview["text"])


# ----------------------------------------------------------------------------- quaternion norms as released
SCAN_2014, SCAN_2015 = "2014-07-26_10.21.12", "2015-08-16_15.34.11"


def test_norms_within_1e5_are_renormalised_counted_and_named_once(tmp_path):
    # Like the real release: cam5 of one 2014 scan at 1 + 1.2e-6 (three locations: 3 poses), cam0 of the
    # same scan at 1 + 5e-7 (rounding: renormalised, not counted), a clean 2015 scan whose geo-reference
    # dataset pose has norm 1 + 3e-6. The whole release converts without --scan.
    src = release_with_norms(tmp_path / "src", {SCAN_2014: 3, SCAN_2015: 2},
                             {(SCAN_2014, 5): 1 + 1.2e-6, (SCAN_2014, 0): 1 + 5e-7}, {SCAN_2015: 1 + 3e-6})
    assert lsi_convert("navvis-indoor", src, tmp_path / "out").code == 0
    ds = read_dataset(tmp_path / "out")
    seqs = ds.manifest["sequences"]
    assert seqs[SCAN_2014]["quaternions"]["renormalised"] == 3
    assert seqs[SCAN_2014]["quaternions"]["max_norm_error"] == pytest.approx(1.2e-6, rel=1e-6)
    assert seqs[SCAN_2015]["quaternions"]["renormalised"] == 0
    notes = [n for n in ds.manifest["notes"] if "renormalised" in n]
    assert len(notes) == 1 and notes[0].startswith("warning:")
    assert f"{SCAN_2014} (3 poses)" in notes[0] and f"{SCAN_2015} (its geo-reference dataset pose)" in notes[0]
    # Poses: identity root_from_scan, so world_from_cam is the written quaternion divided by its norm,
    # i.e. the unit quaternion of six_camera_pose (cam5: identity; cam0: Rz(0) Rx(-90) = (S, -S, 0, 0)).
    q, t = pose_arrays(ds.frames)
    ids = ds.frames.column("image_id").to_pylist()
    np.testing.assert_allclose(q[ids.index(f"{SCAN_2014}/00002-cam5")], [1, 0, 0, 0], atol=1e-15)
    np.testing.assert_allclose(q[ids.index(f"{SCAN_2014}/00001-cam0")], [S, -S, 0, 0], atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(t[ids.index(f"{SCAN_2014}/00002-cam5")], [2.2, 0, 1.85], atol=1e-15)
    assert ds.frames.num_rows == 30 and ds.frames.column("is_ceiling").to_pylist().count(True) == 5


@pytest.mark.parametrize("where", ["pose", "georef"])
def test_norms_beyond_1e5_exit_1_naming_the_element(tmp_path, where):
    poses = {(SCAN_2014, 5): 1 + 2e-5} if where == "pose" else {}
    geo = {SCAN_2014: 1 - 2e-5} if where == "georef" else {}
    src = release_with_norms(tmp_path / "src", {SCAN_2014: 2}, poses, geo)
    before = snapshot(src)
    res = lsi_convert("navvis-indoor", src, tmp_path / "out")
    if where == "pose":
        assert_refused(res, f"{SCAN_2014}_poses.xml:pose[5] (id '00000-cam5')/rotation",
                       "|norm - 1| <= 1e-05", "norm 1.00002")
    else:
        assert_refused(res, f"geo-reference.xml:bundle/dataset[0] ({SCAN_2014})/pose/rotation",
                       "|norm - 1| <= 1e-05", "norm 0.99998")
    assert not (tmp_path / "out").exists() and snapshot(src) == before


def test_six_camera_fake_is_what_its_docstring_says():
    # cam1 = Rz(72) Rx(-90). Rx(-90) = [[1, 0, 0], [0, 0, 1], [0, -1, 0]] takes the optical axis z to
    # (0, 1, 0); Rz(72) turns that to (-sin 72, cos 72, 0): horizontal.
    from lsi_tools.core.geometry import quat_to_matrix

    _, _, q = six_camera_pose(0, 1)
    axis = quat_to_matrix(np.array(q))[0][:, 2]
    np.testing.assert_allclose(axis, [-np.sin(np.radians(72)), np.cos(np.radians(72)), 0], atol=1e-15)


@pytest.mark.parametrize("proj, kind", [("+proj=longlat +ellps=WGS84", "geographic"),
                                        ("+proj=geocent +ellps=WGS84", "geocentric")])
def test_proj_string_that_is_not_projected_is_refused(tmp_path, proj, kind):
    src = tiny_release(tmp_path / "src", n_loc=1)
    geo = src / "geo-reference.xml"
    geo.write_text(geo.read_text().replace("+proj=tmerc +ellps=WGS84 +lon_0=11.5 +lat_0=48.1", proj))
    assert_refused(lsi_convert("navvis-indoor", src, tmp_path / "out"),
                   "geo-reference.xml:bundle/georeference/proj: expected a projected PROJ string", f"a {kind} CRS")
    assert not (tmp_path / "out").exists()
