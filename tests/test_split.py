"""Split strategies on hand-made layouts, and on the real TUM-LSI scan."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest
from conftest import TUM_LSI_SCAN
from frames_factory import grid_frames, minimal_manifest

from lsi_tools import split as sp
from lsi_tools.cli import main
from lsi_tools.core import io
from lsi_tools.core.errors import LsiError
from lsi_tools.core.schema import build_frames


def frames_at(centres: np.ndarray, cams: int = 2, ceiling_cam: int | None = None) -> pa.Table:
    """One location per centre, ``cams`` cameras each, all at the location centre."""
    n_loc = len(centres)
    t = np.repeat(centres, cams, axis=0)
    f = grid_frames(n_loc, cams, t=t)
    if ceiling_cam is not None:
        cam = np.tile(np.arange(cams), n_loc)
        f = f.set_column(f.schema.get_field_index("is_ceiling"), "is_ceiling", pa.array(cam == ceiling_cam))
    return f


def corridor(n: int = 200, step: float = 1.0) -> np.ndarray:
    c = np.zeros((n, 3))
    c[:, 0] = np.arange(n) * step
    return c


def labels_by_location(frames, res):
    loc_of = dict(zip(frames.column("image_id").to_pylist(), frames.column("location_id").to_pylist(), strict=True))
    out: dict[str, set] = {}
    for i, lab in zip(res.image_ids, res.labels, strict=True):
        out.setdefault(loc_of[i], set()).add(lab)
    return out


def test_random_keeps_locations_whole_and_is_seeded():
    f = frames_at(corridor(100), cams=3)
    a = sp.random_split(f, 0.3, seed=1)
    b = sp.random_split(f, 0.3, seed=1)
    c = sp.random_split(f, 0.3, seed=2)
    assert list(a.labels) == list(b.labels) and list(a.labels) != list(c.labels)
    by_loc = labels_by_location(f, a)
    assert all(len(v) == 1 for v in by_loc.values()) and len(by_loc) == 100
    assert a.info["achieved"]["locations"] == {"train": 70, "test": 30}


def test_spatial_gap_buffer_and_fraction():
    f = frames_at(corridor(300), cams=2)
    res = sp.spatial_split(f, 0.2, min_gap=2.0, seed=0, region_size=20.0)
    by_loc = labels_by_location(f, res)
    assert all(len(v) == 1 for v in by_loc.values()) and len(by_loc) == 300  # each location in one split
    a = res.info["achieved"]
    assert a["min_train_test_distance_m"] >= 2.0
    assert abs(a["test_fraction_locations"] - 0.2) <= sp.FRACTION_TOL and a["within_tolerance"]
    # On a 1 m corridor with a 2 m gap, each test-region boundary pushes exactly one location to buffer.
    assert a["locations"]["buffer"] >= 1
    x = {loc: int(loc.split("/")[1]) for loc in by_loc}
    train_x = np.array([x[k] for k, v in by_loc.items() if "train" in v], float)
    test_x = np.array([x[k] for k, v in by_loc.items() if "test" in v], float)
    assert np.abs(train_x[:, None] - test_x[None, :]).min() >= 2.0


def test_spatial_other_floor_is_never_near():
    # Two identical corridors 3 m apart in height, gap 5 m: a location 3 m straight above a test location
    # is on another floor, so it may stay in train; on the same floor nothing within 5 m may.
    lower, upper = corridor(100), corridor(100) + [0.0, 0.0, 3.0]
    f = frames_at(np.vstack([lower, upper]), cams=1)
    res = sp.spatial_split(f, 0.25, min_gap=5.0, seed=3, region_size=20.0)
    lab = dict(zip(res.image_ids, res.labels, strict=True))
    loc_label = np.array([lab[f"s1/{i:05d}-cam0"] for i in range(200)])
    centres = np.vstack([lower, upper])
    train, test = centres[loc_label == "train"], centres[loc_label == "test"]
    d = np.linalg.norm(train[:, None] - test[None], axis=2)
    same_floor = np.abs(train[:, None, 2] - test[None, :, 2]) <= sp.FLOOR_DZ
    assert d[same_floor].min() >= 5.0
    assert d[~same_floor].min() < 5.0, "a train location on the other floor within the gap should be allowed"
    assert res.info["achieved"]["min_train_test_distance_m"] >= 5.0


def test_spatial_near_identical_locations_go_together():
    c = corridor(120, step=1.5)
    dup = c[::3] + [0.1, 0.0, 0.0]  # the trolley standing still: a second shot 10 cm away
    f = frames_at(np.vstack([c, dup]), cams=1)
    for seed in range(5):
        res = sp.spatial_split(f, 0.3, min_gap=0.5, seed=seed, region_size=6.0)
        lab = dict(zip(res.image_ids, res.labels, strict=True))
        for j in range(len(dup)):
            assert lab[f"s1/{3 * j:05d}-cam0"] == lab[f"s1/{120 + j:05d}-cam0"]


def test_ceiling_dropped_unless_kept():
    f = frames_at(corridor(10), cams=3, ceiling_cam=2)
    res = sp.random_split(f, 0.2, seed=0)
    assert len(res.image_ids) == 20 and res.info["achieved"]["ceiling_images_dropped"] == 10
    assert not any(i.endswith("cam2") for i in res.image_ids)
    kept = sp.random_split(f, 0.2, seed=0, keep_ceiling=True)
    assert len(kept.image_ids) == 30


def test_official_from_source_split_and_errors():
    f = frames_at(corridor(4), cams=1)
    with pytest.raises(LsiError, match="no source split"):
        sp.official_split(f)
    cols = {n: f.column(n) for n in f.column_names if n != "source_split"}
    g = build_frames({**{k: v for k, v in cols.items() if k not in ("world_from_cam_q", "world_from_cam_t")},
                      "world_from_cam_q": np.tile([1.0, 0, 0, 0], (4, 1)), "world_from_cam_t": corridor(4),
                      "source_split": ["train", "test", None, "train"]})
    res = sp.official_split(g)
    assert dict(zip(res.image_ids, res.labels, strict=True)) == {
        "s1/00000-cam0": "train", "s1/00001-cam0": "test", "s1/00003-cam0": "train"}
    assert res.info["achieved"]["images_without_split"] == 1


def test_bad_fraction_is_an_error():
    with pytest.raises(LsiError, match="between 0 and 1"):
        sp.random_split(frames_at(corridor(3)), 1.5)


def test_cli_split_writes_file_and_refuses_overwrite(tmp_path, capsys):
    ds = io.write_dataset(tmp_path / "ds", frames_at(corridor(60)), minimal_manifest())
    args = ["split", str(ds.root), "--name", "sp", "--mode", "spatial", "--min-gap", "2", "--region-size", "10"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "smallest train-test distance" in out and "buffer" in out
    table, info = io.read_split(ds.root, "sp")
    assert info["params"]["min_gap_m"] == 2.0 and info["achieved"]["min_train_test_distance_m"] >= 2.0
    assert main(args) == 1
    assert "already exists" in capsys.readouterr().err
    assert main([*args, "--overwrite", "--seed", "5"]) == 0


def test_real_spatial_min_gap_2(navvis_root, tmp_path):
    out = tmp_path / "tum"
    assert main(["convert", "navvis-indoor", str(navvis_root), str(out), "--scan", TUM_LSI_SCAN, "-q"]) == 0
    ds = io.read_dataset(out)
    res = sp.spatial_split(ds.frames, 0.2, min_gap=2.0, seed=0)
    a = res.info["achieved"]
    assert a["min_train_test_distance_m"] >= 2.0
    assert abs(a["test_fraction_locations"] - 0.2) <= sp.FRACTION_TOL
    by_loc = labels_by_location(ds.frames, res)
    assert len(by_loc) == 219 and all(len(v) == 1 for v in by_loc.values())
    assert sum(a["locations"].values()) == 219


@pytest.mark.parametrize("crowd", [0, 15, 16, 100, 5000])
def test_nearest_same_floor_exact_when_other_floors_crowd(crowd):
    from lsi_tools.split import nearest_same_floor

    rng = np.random.default_rng(crowd)
    # `crowd` points 2.5 m above the query (another floor), all closer than the one same-floor point 7 m away.
    above = np.column_stack([rng.uniform(-0.5, 0.5, (crowd, 2)), np.full(crowd, 2.5)])
    same = np.array([[7.0, 0.0, 0.3]])  # dz 0.3: same floor
    tree = np.vstack([above, same]) if crowd else same
    query = np.array([[0.0, 0.0, 0.0], [7.0, 0.0, 10.0]])  # the second has nothing on its floor
    d = nearest_same_floor(tree, query)
    assert d[0] == pytest.approx(np.hypot(7.0, 0.3), abs=1e-12)
    assert d[1] == np.inf
    assert nearest_same_floor(tree, query[:1], upper=5.0)[0] == np.inf  # beyond the bound: none


@pytest.mark.parametrize("extra", [["--test-fraction", "1.5"], ["--test-fraction", "0"], ["--min-gap", "-1"],
                                   ["--name", "bad/name"]])
def test_cli_bad_option_values_exit_2(tmp_path, capsys, extra):
    ds = io.write_dataset(tmp_path / "ds", frames_at(corridor(20)), minimal_manifest())
    args = ["split", str(ds.root), "--name", "sp", "--mode", "spatial"]
    assert main([*args, *extra]) == 2
    assert "error" in capsys.readouterr().err
    assert not (ds.root / io.SPLITS).exists() or not list((ds.root / io.SPLITS).iterdir())


def test_cli_refuses_a_split_without_train_and_writes_nothing(tmp_path, capsys):
    # 20 locations 1 m apart: a 1000 m gap leaves nothing for training
    ds = io.write_dataset(tmp_path / "ds", frames_at(corridor(20)), minimal_manifest())
    assert main(["split", str(ds.root), "--name", "sp", "--mode", "spatial", "--min-gap", "1000"]) == 1
    e = capsys.readouterr().err
    assert "no train locations" in e and str(ds.root) in e
    assert not io.split_path(ds.root, "sp").exists()


def test_official_ignores_a_listed_ceiling_camera_unless_kept():
    f = frames_at(corridor(2), cams=2)  # cam1 of each location as a ceiling camera, listed in the other split
    skip = ("source_split", "is_ceiling", "world_from_cam_q", "world_from_cam_t")
    cols = {n: f.column(n) for n in f.column_names if n not in skip}
    g = build_frames({**cols, "world_from_cam_q": np.tile([1.0, 0, 0, 0], (4, 1)),
                      "world_from_cam_t": np.repeat(corridor(2), 2, axis=0),
                      "source_split": ["train", "test", "test", "test"], "is_ceiling": [False, True, False, True]})
    res = sp.official_split(g)
    assert dict(zip(res.image_ids, res.labels, strict=True)) == {"s1/00000-cam0": "train", "s1/00001-cam0": "test"}
    with pytest.raises(LsiError, match="in two splits"):
        sp.official_split(g, keep_ceiling=True)
