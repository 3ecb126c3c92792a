"""``lsi convert rig`` on the synthetic capture: its ground truth, and agreement with navvis-indoor."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest

from lsi_tools.cli import main
from lsi_tools.core.geometry import position_error, rotation_error_deg

pytest.importorskip("trimesh")
pytest.importorskip("open3d")
pytest.importorskip("PIL")


@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    from lsi_tools.synth import synthesize

    base = tmp_path_factory.mktemp("rigsynth")
    cap = synthesize(base / "capture", locations=5, image_size=(40, 30), seed=11)
    r = cap.root
    assert main(["convert", "rig", "--rig", str(r / "rig.yaml"), "--trajectory", str(r / "trajectory.txt"),
                 "--images", str(r / "images.txt"), "--georef", str(r / "georef.yaml"), str(base / "rig"),
                 "--image-mode", "none", "-q"]) == 0
    assert main(["convert", "navvis-indoor", str(r), str(base / "navvis"), "--images", "none", "-q"]) == 0
    return cap, base / "rig", base / "navvis"


def by_key(table) -> dict[str, int]:
    """Row of each '<scan>/<loc>-cam<k>' (the tail both converters' image ids end with)."""
    return {"/".join(i.split("/")[-2:]): k for k, i in enumerate(table.column("image_id").to_pylist())}


def arr(table, name, rows=None):
    a = np.array(table.column(name).to_pylist(), dtype=np.float64)
    return a if rows is None else a[rows]


def test_reproduces_ground_truth(converted):
    cap, rig_out, _ = converted
    gt = pq.read_table(cap.root / "ground_truth.parquet")
    fr = pq.read_table(rig_out / "frames.parquet")
    assert fr.num_rows == gt.num_rows == cap.images
    g, f = by_key(gt), by_key(fr)
    assert set(g) == set(f)
    keys = sorted(g)
    gi, fi = np.array([g[k] for k in keys]), np.array([f[k] for k in keys])
    assert position_error(arr(fr, "world_from_cam_t", fi), arr(gt, "world_from_cam_t", gi)).max() < 1e-6
    assert rotation_error_deg(arr(fr, "world_from_cam_q", fi), arr(gt, "world_from_cam_q", gi)).max() < 1e-6
    for name, tol in (("lat", 1e-10), ("lon", 1e-10), ("geo_height", 1e-6)):
        assert np.abs(arr(fr, name, fi) - arr(gt, name, gi)).max() < tol, name
    for name in ("is_ceiling", "upright_quarter_turns", "width", "height"):
        assert [fr.column(name)[int(i)].as_py() for i in fi] == [gt.column(name)[int(i)].as_py() for i in gi], name
    # the shots were taken between 100 Hz samples: every pose is interpolated in a 10 ms interval
    assert np.allclose(arr(fr, "interp_interval_ms"), 10.0, atol=1e-6)


def test_agrees_with_navvis_indoor(converted):
    _, rig_out, navvis_out = converted
    a, b = pq.read_table(rig_out / "frames.parquet"), pq.read_table(navvis_out / "frames.parquet")
    ka, kb = by_key(a), by_key(b)
    assert set(ka) == set(kb)
    keys = sorted(ka)
    ia, ib = np.array([ka[k] for k in keys]), np.array([kb[k] for k in keys])
    assert position_error(arr(a, "world_from_cam_t", ia), arr(b, "world_from_cam_t", ib)).max() < 1e-6
    assert rotation_error_deg(arr(a, "world_from_cam_q", ia), arr(b, "world_from_cam_q", ib)).max() < 1e-6
    for name in ("lat", "lon"):
        assert np.abs(arr(a, name, ia) - arr(b, name, ib)).max() < 1e-10
    # the same rig shots: both converters partition the images into the same locations
    la = [a.column("location_id")[int(i)].as_py() for i in ia]
    lb = [b.column("location_id")[int(i)].as_py() for i in ib]
    pairs = set(zip(la, lb, strict=True))
    assert len(pairs) == len(set(la)) == len(set(lb))
