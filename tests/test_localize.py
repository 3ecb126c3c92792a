"""The structure-based (SIFT) baseline: accurate on a rendered capture's random split, blind to test poses,
and refusing datasets it cannot use. Needs pycolmap (the [colmap] extra) and the renderer ([3d] extra)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from lsi_tools.cli import main
from lsi_tools.core.errors import LsiError
from lsi_tools.core.geometry import position_error, quat_to_matrix, rotation_error_deg
from lsi_tools.core.io import read_split, write_split
from lsi_tools.core.schema import pose_arrays

pycolmap = pytest.importorskip("pycolmap")

from lsi_tools.localize.features import match, match_many  # noqa: E402
from lsi_tools.localize.structure import epipolar_inliers, structure_baseline, train_pairs  # noqa: E402


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> Path:
    """A 12-location rendered capture converted as a rig capture (it carries intrinsics), with a random split."""
    pytest.importorskip("trimesh")
    pytest.importorskip("open3d")
    pytest.importorskip("PIL")
    from lsi_tools.synth import synthesize

    base = tmp_path_factory.mktemp("localize")
    r = synthesize(base / "capture", locations=12, image_size=(320, 240), seed=0).root
    ds = base / "dataset"
    assert main(["convert", "rig", "--rig", str(r / "rig.yaml"), "--trajectory", str(r / "trajectory.txt"),
                 "--images", str(r / "images.txt"), "--georef", str(r / "georef.yaml"), str(ds), "-q"]) == 0
    assert main(["split", str(ds), "--name", "rand", "--mode", "random", "--test-fraction", "0.25", "--seed", "1",
                 "-q"]) == 0
    return ds


@pytest.fixture(scope="module")
def baseline(rendered, tmp_path_factory):
    return structure_baseline(rendered, "rand", tmp_path_factory.mktemp("work"), seed=0)


def variant(src: Path, dest: Path, change) -> Path:
    """A copy of dataset ``src`` (images linked) whose frame table is ``change(frames)``, with the split made
    again for the new table (same labels)."""
    dest.mkdir()
    shutil.copy(src / "dataset.json", dest / "dataset.json")
    (dest / "images").symlink_to((src / "images").resolve())
    frames = change(pq.read_table(src / "frames.parquet"))
    pq.write_table(frames, dest / "frames.parquet")
    table, info = read_split(src, "rand")
    write_split(dest, "rand", table.column("image_id").to_pylist(), table.column("split").to_pylist(),
                {k: v for k, v in info.items() if k not in ("name", "dataset")}, frames=frames)
    return dest


def test_localises_most_test_images_within_centimetres(rendered, baseline):
    frames = pq.read_table(rendered / "frames.parquet")
    table, _ = read_split(rendered, "rand")
    label = dict(zip(table.column("image_id").to_pylist(), table.column("split").to_pylist(), strict=True))
    test_rows = [k for k, i in enumerate(frames.column("image_id").to_pylist()) if label.get(i) == "test"]
    assert baseline["rows_test"].tolist() == test_rows
    q_gt, t_gt = pose_arrays(frames.take(pa.array(test_rows)))
    ok = baseline["ok"]
    assert ok.mean() >= 0.6, baseline["counts"]
    pos = position_error(baseline["t"][ok], t_gt[ok])
    rot = rotation_error_deg(baseline["q"][ok], q_gt[ok])
    # 45 training images make a sparse model: most poses within a few cm (a wrong pose convention would be
    # metres and tens of degrees off)
    assert np.mean(pos < 0.05) >= 0.5 and np.median(pos) < 0.08, np.sort(pos)
    assert np.median(rot) < 1.5, np.sort(rot)
    assert np.all(np.isnan(baseline["t"][~ok]))
    assert np.all(baseline["q"][ok][:, 0] >= 0)  # world_from_cam, w >= 0
    c = baseline["counts"]
    assert c["train_images"] + c["test_images"] == len(table.filter(pa.compute.is_in(
        table.column("split"), value_set=pa.array(["train", "test"]))))
    assert baseline["points_xyz"].shape == (c["points"], 3) and c["points"] > 100
    assert baseline["points_rgb"].dtype == np.uint8
    # the model's points lie in the rendered corridor: near the training cameras, not at infinity
    _, t_tr = pose_arrays(frames.take(pa.array(baseline["rows_train"])))
    d = np.linalg.norm(baseline["points_xyz"][:, None] - t_tr[None], axis=2).min(axis=1)
    assert np.median(d) < 10.0


def test_test_poses_are_never_used(rendered, baseline, tmp_path):
    table, _ = read_split(rendered, "rand")
    test_ids = {i for i, s in zip(table.column("image_id").to_pylist(), table.column("split").to_pylist(),
                                  strict=True) if s == "test"}

    def permute(frames: pa.Table) -> pa.Table:
        ids = frames.column("image_id").to_pylist()
        cams = frames.column("camera_id").to_pylist()
        rows = np.array([k for k, i in enumerate(ids) if i in test_ids])
        new = np.arange(frames.num_rows)
        for cam in set(cams):  # among test images of one camera, so per-camera columns stay consistent
            r = np.array([k for k in rows if cams[k] == cam], dtype=np.int64)
            new[r] = np.roll(r, 1)
        out = frames
        for col in ("world_from_cam_q", "world_from_cam_t", "lat", "lon", "geo_height"):
            i = out.schema.get_field_index(col)
            out = out.set_column(i, out.schema.field(i), out.column(col).take(pa.array(new)))
        return out

    other = variant(rendered, tmp_path / "permuted", permute)
    q0, _ = pose_arrays(pq.read_table(rendered / "frames.parquet"))
    q1, _ = pose_arrays(pq.read_table(other / "frames.parquet"))
    assert not np.allclose(q0[baseline["rows_test"]], q1[baseline["rows_test"]])  # the permutation bites
    again = structure_baseline(other, "rand", tmp_path / "work", seed=0)
    np.testing.assert_array_equal(again["ok"], baseline["ok"])
    np.testing.assert_array_equal(again["q"], baseline["q"])
    np.testing.assert_array_equal(again["t"], baseline["t"])
    np.testing.assert_array_equal(again["points_xyz"], baseline["points_xyz"])


def test_refuses_datasets_without_intrinsics_or_images(rendered, tmp_path):
    def nulls(*cols):
        def change(frames: pa.Table) -> pa.Table:
            for col in cols:
                i = frames.schema.get_field_index(col)
                frames = frames.set_column(i, frames.schema.field(i), pa.nulls(frames.num_rows,
                                                                               frames.schema.field(i).type))
            return frames
        return change

    bare = variant(rendered, tmp_path / "bare", nulls("camera_model", "params"))
    with pytest.raises(LsiError, match="no intrinsics"):
        structure_baseline(bare, "rand", tmp_path / "w1")
    # the caller may give them per camera_id (the NavVis release publishes none)
    poses_only = variant(rendered, tmp_path / "poses", nulls("image_path"))
    with pytest.raises(LsiError, match="no image_path"):
        structure_baseline(poses_only, "rand", tmp_path / "w2")
    gone = variant(rendered, tmp_path / "gone", lambda f: f)
    (gone / "images").unlink()
    with pytest.raises(LsiError, match="missing"):
        structure_baseline(gone, "rand", tmp_path / "w3")


def test_training_pairs_are_near_and_look_alike():
    # four cameras on the x axis; camera 3 looks the other way (axis differs by 180 deg)
    look_z = np.array([1.0, 0.0, 0.0, 0.0])
    look_back = np.array([0.0, 1.0, 0.0, 0.0])  # 180 deg about x: optical axis -z
    q = np.array([look_z, look_z, look_z, look_back])
    t = np.array([[0.0, 0, 0], [1.0, 0, 0], [3.0, 0, 0], [0.5, 0, 0]])
    assert train_pairs(q, t, k=1).tolist() == [[0, 1], [1, 2]]  # 2 pairs with its nearest, 1; never 3
    assert train_pairs(q, t, k=2).tolist() == [[0, 1], [0, 2], [1, 2]]


def test_epipolar_check_against_hand_geometry():
    # camera 1 at the origin, camera 2 one metre along x; both look along +z (cam_from_world = identity, and
    # t = -centre for camera 2). A point at depth 2 m projects to the same row in both images.
    eye = np.eye(3)
    x1 = np.array([[0.1, 0.2], [0.1, 0.2]])
    x2 = np.array([[0.1 - 0.5, 0.2], [0.1 - 0.5, 0.2 + 0.05]])  # second: 0.05 off the epipolar line (a row)
    ok = epipolar_inliers(x1, x2, eye, np.zeros(3), eye, np.array([-1.0, 0, 0]), max_error=0.01)
    assert ok.tolist() == [True, False]
    # Sampson error of a horizontal-baseline pair is the row difference / sqrt(2)
    assert epipolar_inliers(x1[1:], x2[1:], eye, np.zeros(3), eye, np.array([-1.0, 0, 0]), 0.036).tolist() == [True]
    assert epipolar_inliers(x1[1:], x2[1:], eye, np.zeros(3), eye, np.array([-1.0, 0, 0]), 0.035).tolist() == [False]
    assert quat_to_matrix(np.array([[1.0, 0, 0, 0]]))[0].tolist() == eye.tolist()


def test_mutual_ratio_matching():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(6, 128)).astype(np.float32)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = a[[3, 0, 5]] + 0.01 * rng.normal(size=(3, 128)).astype(np.float32)
    # two near copies of a[4]: its best and second best are alike, so it fails the ratio test
    b = np.vstack([b, a[4] + 0.01 * rng.normal(size=128), a[4] + 0.01 * rng.normal(size=128)])
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    assert sorted(map(tuple, match(a, b).tolist())) == [(0, 1), (3, 0), (5, 2)]
    many = match_many(a, [b[:2], b, b[2:]])  # one product for several images gives each image's matches
    assert [sorted(map(tuple, m.tolist())) for m in many] == [[(0, 1), (3, 0)], [(0, 1), (3, 0), (5, 2)], [(5, 0)]]


def test_match_many_agrees_with_match_pair_by_pair_ties_included():
    # Unit descriptors with 16 entries of 0.25: every similarity is a multiple of 1/16, exact in float32 in
    # any summation order, so ties are real ties whichever product computes them. Ties for a column's
    # maximum go to the first row (argmax's rule); duplicates in b fail the ratio test.
    rng = np.random.default_rng(3)
    base = np.zeros((40, 128), np.float32)
    for r in base:
        r[rng.choice(128, 16, replace=False)] = 0.25
    a = np.vstack([base[:30], base[[10, 11]]])        # rows 30 and 31 are exact copies of rows 10 and 11
    bs = []
    for k in range(6):
        b = base[rng.permutation(40)[:25 + k]]
        bs.append(np.vstack([b, b[:2]]))              # and each b repeats two of its rows
    many = match_many(a, bs)
    assert sum(len(m) for m in many) > 60             # plenty of matches, so the comparison means something
    for b, m in zip(bs, many, strict=True):
        assert np.array_equal(m, match(a, b))
    # a column whose maximum rows 10 and 30 share is row 10's: the copies are never matched
    assert any((m[:, 0] == 10).any() for m in many)
    assert not any(np.isin(m[:, 0], [30, 31]).any() for m in many)
