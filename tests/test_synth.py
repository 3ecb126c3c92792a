"""The synthetic capture: renders against geometry, determinism, the rig, the drive, and exact conversion."""

from __future__ import annotations

import math

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from lsi_tools.cli import main
from lsi_tools.core.errors import LsiError, OutputExistsError
from lsi_tools.synth import scene as sc
from lsi_tools.synth import synthesize
from lsi_tools.synth.path import drive
from lsi_tools.synth.render import Renderer
from lsi_tools.synth.rig import make_rig

# The synth package imports these lazily; skip (not fail) where the [3d] extra is missing.
pytest.importorskip("trimesh")
pytest.importorskip("open3d")
pytest.importorskip("PIL")

W, H = 33, 25   # odd sizes: with cx = W / 2 the centre of pixel (16, 12) is exactly the principal point


@pytest.fixture(scope="module")
def scene():
    return sc.build_scene(0)


@pytest.fixture(scope="module")
def renderer(scene):
    return Renderer(scene)


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    return synthesize(tmp_path_factory.mktemp("cap") / "capture", locations=4, image_size=(40, 30), seed=3)


def ray_mesh_depth(scene, origin, direction):
    """Nearest hit distance of one ray with every triangle (Moller-Trumbore, float64, no open3d)."""
    tri = scene.vertices[scene.faces]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    p = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - tri[:, 0]
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ direction) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
    return t[hit].min()


def rot_z(deg):
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1.0]])


def quat_of(r):
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(r).as_quat()
    return np.array([[w, x, y, z]])


def test_depth_at_principal_point_is_the_distance_along_the_optical_axis(scene, renderer):
    rig = make_rig(W, H)
    drv = drive(12, np.random.default_rng(7))
    from scipy.spatial.transform import Rotation

    for loc in (0, 5, 11):
        qr = drv.q_world_from_rig[loc]
        r_wr = Rotation.from_quat([qr[1], qr[2], qr[3], qr[0]]).as_matrix()
        for k in range(6):
            qc = rig.q_rig_from_cam[k]
            r_rc = Rotation.from_quat([qc[1], qc[2], qc[3], qc[0]]).as_matrix()
            r_wc = r_wr @ r_rc
            centre = r_wr @ rig.t_rig_from_cam[k] + drv.t_world_from_rig[loc]
            _, depth = renderer.render(quat_of(r_wc), centre[None], rig.params, W, H)
            expect = ray_mesh_depth(scene, centre, r_wc[:, 2])
            assert depth[0, 12, 16] == pytest.approx(expect, abs=2e-4)


def test_depth_of_the_ceiling_and_of_a_bare_wall_by_hand(renderer):
    params = np.array([20.0, 20.0, W / 2, H / 2])
    # Camera axes = world axes: it looks straight up, and the ceiling is CEILING_M - z away.
    _, d = renderer.render(quat_of(np.eye(3)), np.array([[10.0, 1.25, 1.7]]), params, W, H)
    assert d[0, 12, 16] == pytest.approx(sc.CEILING_M - 1.7, abs=1e-5)
    # In room A looking along -x at knee height: the bare west wall face at x = 3.0 (its poster hangs at
    # y 3.5-4.7, z 1.2-2.1; the cabinet stands at y 6.0-6.8).
    west = np.column_stack([[0, 0, 1.0], [0, 1.0, 0], [-1.0, 0, 0]])
    _, d = renderer.render(quat_of(west), np.array([[6.25, 5.0, 0.5]]), params, W, H)
    assert d[0, 12, 16] == pytest.approx(6.25 - 3.0, abs=1e-5)


def test_the_two_stairwells_look_the_same(renderer):
    rig = make_rig(W, H)
    centre = np.array([[-2.5, 5.2, 1.85]])
    r1 = rot_z(160.0) @ np.column_stack([[0, 0, 1.0], [0, -1.0, 0], [1.0, 0, 0]])
    img1, _ = renderer.render(quat_of(r1), centre, rig.params, W, H)
    twin = np.array([[2 * sc.CENTRE[0] + 2.5, 2 * sc.CENTRE[1] - 5.2, 1.85]])
    img2, _ = renderer.render(quat_of(rot_z(180.0) @ r1), twin, rig.params, W, H)
    assert img1.std() > 10  # there is something to see
    assert np.abs(img1.astype(int) - img2.astype(int)).mean() < 0.05


def test_hsv_colours_match_colorsys():
    import colorsys

    from lsi_tools.synth.looks import hsv_to_rgb

    rng = np.random.default_rng(0)
    h, s, v = rng.uniform(0, 1, (3, 50))
    expect = np.array([colorsys.hsv_to_rgb(*x) for x in zip(h, s, v, strict=True)])
    assert np.abs(hsv_to_rgb(h, s, v) - expect).max() < 1e-6


def test_walls_and_floors_differ_from_place_to_place_but_the_stairwells_are_mirrored(scene):
    grid = scene.region
    ny, nx = grid.shape
    step = {0: (0, 1), 1: (0, -1), 2: (1, 0), 3: (-1, 0)}   # face direction -> (dj, di) of the cell it faces
    turned = {0: 1, 1: 0, 2: 3, 3: 2}
    corridor_faces, mirrored = set(), 0
    for j in range(1, ny - 1):
        for i in range(1, nx - 1):
            if grid[j, i]:
                continue
            for d, (dj, di) in step.items():
                code = grid[j + dj, i + di]
                if code == sc.CORRIDOR:
                    corridor_faces.add(tuple(np.round(scene.wall_rgb[j, i, d], 4)))
                if code == sc.STAIRS and i + di > nx / 2:
                    for table in (scene.wall_rgb, scene.wall_rgb2, scene.wall_pat, scene.wall_period):
                        assert np.array_equal(table[j, i, d], table[ny - 1 - j, nx - 1 - i, turned[d]])
                    mirrored += 1
    assert len(corridor_faces) >= 15 and mirrored > 20
    assert len(np.unique(scene.wall_pat)) >= 4   # plain paint and several wallpapers
    stairs = np.argwhere(grid == sc.STAIRS)
    for j, i in stairs:
        assert np.array_equal(scene.floor_rgb[j, i], scene.floor_rgb[ny - 1 - j, nx - 1 - i])
        assert scene.floor_pat[j, i] == scene.floor_pat[ny - 1 - j, nx - 1 - i]
    corridor = grid == sc.CORRIDOR
    assert len(np.unique(scene.floor_rgb[corridor], axis=0)) >= 8
    assert len(scene.posters) >= 40


def test_two_corridor_views_far_apart_look_different(renderer):
    params = np.array([20.0, 20.0, W / 2, H / 2])
    east = np.column_stack([[0, -1.0, 0], [0, 0, -1.0], [1.0, 0, 0]])   # x right = -y, y down = -z, z = +x
    img_a, _ = renderer.render(quat_of(east), np.array([[3.0, 1.25, 1.85]]), params, W, H)
    img_b, _ = renderer.render(quat_of(east), np.array([[12.0, 1.25, 1.85]]), params, W, H)
    assert np.abs(img_a.astype(int) - img_b.astype(int)).mean() > 15


def test_rig_has_the_tum_lsi_geometry():
    from lsi_tools.core.geometry import elevation_deg, quat_to_matrix, upright_quarter_turns

    rig = make_rig(320, 240)
    elev = elevation_deg(rig.q_rig_from_cam)
    assert np.all(np.abs(elev[:5]) < 1e-9) and elev[5] >= 83
    axes = quat_to_matrix(rig.q_rig_from_cam)
    yaw = np.degrees(np.arctan2(axes[:5, 1, 2], axes[:5, 0, 2])) % 360
    gaps = np.diff(np.concatenate([yaw, [yaw[0] + 360]]))
    assert np.all(np.abs(gaps - 72) < 2)
    assert np.allclose(axes[:5, :, 0], [0, 0, 1])       # image columns run towards world up: sideways
    assert np.all(upright_quarter_turns(rig.q_rig_from_cam[:5]) == 1)
    assert rig.width > rig.height and all(abs(o) > 0 for o in rig.time_offset_ms)


def test_drive_is_about_one_metre_per_location_with_revisits_and_stays_in_free_space():
    drv = drive(1000, np.random.default_rng(0))
    xy = drv.t_world_from_rig[:, :2]
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    assert 0.85 < np.median(step) < 1.15
    far_in_time = np.abs(np.arange(1000)[:, None] - np.arange(1000)[None, :]) > 10
    close = np.linalg.norm(xy[:, None] - xy[None], axis=2) < 0.5
    assert (close & far_in_time).any(axis=1).mean() > 0.5   # most places are driven past again
    assert np.all(sc.cell_region(sc.region_grid(), xy) > 0)
    assert np.all(np.diff(drv.traj_time) > 0) and len(drv.traj_time) < 1000 * 400


def test_same_seed_same_bytes_other_seed_other_posters(tmp_path):
    a = synthesize(tmp_path / "a", locations=2, image_size=(24, 16), seed=1)
    b = synthesize(tmp_path / "b", locations=2, image_size=(24, 16), seed=1)
    c = synthesize(tmp_path / "c", locations=2, image_size=(24, 16), seed=2)
    files = sorted(p.relative_to(a.root) for p in a.root.rglob("*") if p.is_file() and p.name != ".lsi-output")
    assert len(files) == 12 + 10
    for rel in files:
        assert (a.root / rel).read_bytes() == (b.root / rel).read_bytes(), rel
    jpgs_a = sorted(p.name for p in (a.root / "images").rglob("*.jpg"))
    same = [(a.root / "images" / a.scan / n).read_bytes() == (c.root / "images" / c.scan / n).read_bytes()
            for n in jpgs_a]
    assert not all(same)


def test_navvis_conversion_reproduces_ground_truth(capture, tmp_path):
    from pyproj import CRS, Transformer

    from lsi_tools.synth.capture import ANGLE_RAD, PROJ, Z_OFFSET_M

    assert main(["convert", "navvis-indoor", str(capture.root), str(tmp_path / "ds"), "-q"]) == 0
    fr = pq.read_table(tmp_path / "ds" / "frames.parquet").to_pydict()
    gt = pq.read_table(capture.root / "ground_truth.parquet").to_pydict()
    assert fr["image_id"] == gt["image_id"] and len(gt["image_id"]) == 24
    for col in ("world_from_cam_q", "world_from_cam_t"):
        assert np.abs(np.array(fr[col]) - np.array(gt[col])).max() < 1e-9
    for col in ("is_ceiling", "upright_quarter_turns", "source_split", "width", "height"):
        assert fr[col] == gt[col], col
    # lat/lon/height by hand: E, N = Rz(angle) @ (x, y), then the inverse projection; height = z + <z>.
    t = np.array(gt["world_from_cam_t"])
    e = math.cos(ANGLE_RAD) * t[:, 0] - math.sin(ANGLE_RAD) * t[:, 1]
    n = math.sin(ANGLE_RAD) * t[:, 0] + math.cos(ANGLE_RAD) * t[:, 1]
    lon, lat = Transformer.from_crs(CRS.from_proj4(PROJ), CRS.from_epsg(4326), always_xy=True).transform(e, n)
    assert np.abs(np.array(fr["lat"]) - lat).max() < 1e-12 and np.abs(np.array(fr["lon"]) - lon).max() < 1e-12
    assert np.abs(np.array(fr["geo_height"]) - (t[:, 2] + Z_OFFSET_M)).max() < 1e-9


def test_rig_files_interpolate_to_ground_truth(capture):
    """Slerp the TUM trajectory at t_image + offset with scipy (not lsi_tools), compose with rig.yaml."""
    from scipy.spatial.transform import Rotation, Slerp

    root = capture.root
    rig = yaml.safe_load((root / "rig.yaml").read_text())
    assert rig["lsi_rig"] == 1 and [c["id"] for c in rig["cameras"]] == [f"cam{k}" for k in range(6)]
    traj = np.loadtxt(root / "trajectory.txt", comments="#")
    assert np.median(np.diff(traj[:, 0])) == pytest.approx(0.01)
    lines = [ln.split() for ln in (root / "images.txt").read_text().splitlines() if not ln.startswith("#")]
    assert all(".." not in p and (root / p).is_file() for _, _, p in lines)
    cams = {c["id"]: c for c in rig["cameras"]}
    t_img = np.array([float(t) for t, _, _ in lines])
    t_traj = t_img + np.array([cams[c]["time_offset_ms"] for _, c, _ in lines]) / 1000
    assert np.all(np.abs(t_traj * 100 - np.round(t_traj * 100)) > 1e-3)   # shots fall between samples
    slerp = Slerp(traj[:, 0], Rotation.from_quat(traj[:, 4:8]))            # TUM: qx qy qz qw
    r_wr = slerp(t_traj)
    c_wr = np.stack([np.interp(t_traj, traj[:, 0], traj[:, k]) for k in (1, 2, 3)], axis=1)
    r_rc = Rotation.from_quat([[*cams[c]["rig_from_cam"]["q_wxyz"][1:], cams[c]["rig_from_cam"]["q_wxyz"][0]]
                               for _, c, _ in lines])
    t_rc = np.array([cams[c]["rig_from_cam"]["t"] for _, c, _ in lines])
    gt = pq.read_table(root / "ground_truth.parquet").to_pydict()
    q_gt = np.array(gt["world_from_cam_q"])
    x, y, z, w = (r_wr * r_rc).as_quat().T
    q = np.stack([w, x, y, z], axis=1) * np.sign(w)[:, None]
    assert np.abs(q - q_gt).max() < 1e-9
    assert np.abs(r_wr.apply(t_rc) + c_wr - np.array(gt["world_from_cam_t"])).max() < 1e-9
    assert np.allclose(gt["timestamp_s"], t_img, rtol=0, atol=0)


def test_images_are_landscape_jpegs_of_the_requested_size(capture):
    from PIL import Image

    with Image.open(capture.root / "images" / capture.scan / "00001-cam3.jpg") as im:
        assert im.format == "JPEG" and im.size == (40, 30)
    lists = (capture.root / "tum-lsi_test.txt").read_text().split()
    assert lists == [f"{capture.scan}/00002-cam{k}.jpg" for k in range(5)]


def test_refuses_to_overwrite_and_bad_sizes(tmp_path, capsys):
    dest = tmp_path / "x"
    dest.mkdir()
    (dest / "keep").write_text("mine")
    with pytest.raises(OutputExistsError):
        synthesize(dest, locations=1, image_size=(16, 12))
    assert (dest / "keep").read_text() == "mine"
    with pytest.raises(LsiError, match="width must exceed"):
        synthesize(tmp_path / "y", locations=1, image_size=(12, 16))
    assert main(["synth", str(dest), "--locations", "1", "--image-size", "16x12"]) == 1
    assert "already exists" in capsys.readouterr().err
    assert main(["synth", str(dest), "--image-size", "16by12"]) == 2
    # --overwrite replaces only folders lsi wrote: a user's folder is kept, with a clear refusal
    assert main(["synth", str(dest), "--locations", "1", "--image-size", "16x12", "--overwrite", "-q"]) == 1
    assert "was not written by lsi" in capsys.readouterr().err and (dest / "keep").read_text() == "mine"
    (dest / "keep").unlink()  # an empty folder may be replaced, and so may what lsi wrote itself
    for _ in range(2):
        assert main(["synth", str(dest), "--locations", "1", "--image-size", "16x12", "--overwrite", "-q"]) == 0
    assert (dest / "ground_truth.parquet").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]   # no temporary left behind
