"""PoseDataset, decoding and the crop protocol, against values worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
cv2 = pytest.importorskip("cv2")

from torch_fakes import image_dataset, position_image, smooth_image, write_rgb  # noqa: E402

from lsi_tools.core.errors import LsiError, SourceLayoutError  # noqa: E402
from lsi_tools.core.io import write_split  # noqa: E402
from lsi_tools.torch import PoseDataset, posenet_test, posenet_train  # noqa: E402
from lsi_tools.torch.dataset import mean_image  # noqa: E402
from lsi_tools.torch.decode import read_rgb, reduction_factor, resize_short, resized_shape  # noqa: E402
from lsi_tools.torch.transforms import CenterCrop, RandomCrop, Resize  # noqa: E402

LABELS = ["train", "train", "test", "train", "buffer", "test"]


def test_items_shapes_and_targets(tmp_path):
    root = image_dataset(tmp_path, LABELS, h=48, w=64)
    ds = PoseDataset(root, "s", "train", decode_size=None)
    assert len(ds) == 3
    img, target = ds[2]
    assert img.shape == (3, 48, 64) and img.dtype == torch.uint8
    assert target["image_id"] == "s1/00003"
    assert target["t"].dtype == torch.float64
    assert target["t"].tolist() == [3.0, 0.0, 0.0] and target["q"].tolist() == [1.0, 0.0, 0.0, 0.0]
    assert target["has_K"] and target["K"].tolist() == [[50.0, 0, 32.0], [0, 52.0, 24.0], [0, 0, 1.0]]
    # Red channel encodes x = 3 m as 75 (lossless PNG).
    assert int(img[0, 10, 10]) == 75 and int(img[1, 10, 10]) == 180


def test_protocol_shapes(tmp_path):
    root = image_dataset(tmp_path, LABELS, h=300, w=400)
    train = PoseDataset(root, "s", "train", posenet_train())
    test = PoseDataset(root, "s", "test", posenet_test())
    a, _ = train[0]
    b, _ = test[0]
    assert a.shape == b.shape == (3, 224, 224) and a.dtype == torch.float32
    # ImageNet normalisation of the position image's constant green channel: (255 - 0) / 255 at x = 0.
    assert float(a[1, 0, 0]) == pytest.approx((1.0 - 0.456) / 0.224, abs=1e-5)


def test_resize_rule_and_crops():
    assert resized_shape(480, 640, 256) == (256, 341)   # 640 * 256 / 480 = 341.33
    assert resized_shape(640, 480, 256) == (341, 256)
    assert resized_shape(3448, 4592, 256) == (256, 341)  # 4592 * 256 / 3448 = 340.9
    img = torch.zeros(3, 480, 640, dtype=torch.uint8)
    assert Resize(256)(img).shape == (3, 256, 341)
    # Pixel values = column index, so a crop reveals its offset.
    cols = torch.arange(341, dtype=torch.float32).expand(3, 256, 341)
    rows = torch.arange(256, dtype=torch.float32)[:, None].expand(256, 341)[None].expand(3, 256, 341)
    c = CenterCrop(224)(cols)
    assert c.shape == (3, 224, 224) and float(c[0, 0, 0]) == (341 - 224) // 2
    assert float(CenterCrop(224)(rows)[0, 0, 0]) == (256 - 224) // 2
    gen = torch.Generator().manual_seed(1)
    lefts = {float(RandomCrop(224, gen)(cols)[0, 0, 0]) for _ in range(200)}
    assert min(lefts) >= 0 and max(lefts) <= 341 - 224 and len(lefts) > 50
    with pytest.raises(ValueError):
        CenterCrop(300)(cols)


def test_reduction_factor_by_hand():
    assert reduction_factor(4592, 3448, 256) == 8   # ceil(3448 / 8) = 431 >= 256
    assert reduction_factor(1024, 768, 256) == 2    # 768 / 4 = 192 < 256 <= 384
    assert reduction_factor(640, 480, 256) == 1
    assert reduction_factor(2048, 2048, 256) == 8   # exactly 256
    assert reduction_factor(640, 480, None) == 1


def test_reduced_decoding_matches_full_decode_then_resize(tmp_path):
    p = tmp_path / "big.jpg"
    write_rgb(p, smooth_image(768, 1024))
    reduced = read_rgb(p, 96)
    assert reduced.shape == (96, 128, 3)            # factor 8 was used
    full = cv2.cvtColor(cv2.imread(str(p)), cv2.COLOR_BGR2RGB)
    assert full.shape == (768, 1024, 3)
    ref = resize_short(full, 96)
    diff = np.abs(reduced.astype(int) - ref.astype(int))
    assert diff.mean() < 1.5 and np.percentile(diff, 99) < 8
    # Also against an independent decoder and resampler (Pillow's full decode + box filter).
    from PIL import Image

    pil = np.asarray(Image.open(p).convert("RGB").resize((128, 96), Image.BOX))
    assert np.abs(reduced.astype(int) - pil.astype(int)).mean() < 2.0


def test_upright_rotation(tmp_path):
    stored = smooth_image(40, 60, seed=3)            # landscape on disk, portrait upright
    root = image_dataset(tmp_path, ["train", "test"], h=40, w=60, turns=1, images=[stored, stored])
    img, target = PoseDataset(root, "s", "train", decode_size=None)[0]
    assert img.shape == (3, 60, 40)
    assert np.array_equal(img.permute(1, 2, 0).numpy(), np.rot90(stored, 1))
    raw, _ = PoseDataset(root, "s", "train", decode_size=None, upright=False)[0]
    assert np.array_equal(raw.permute(1, 2, 0).numpy(), stored)
    assert target["q"].tolist() == [1.0, 0.0, 0.0, 0.0]  # the pose stays the stored camera's


def test_pose_stats_from_train_only(tmp_path):
    root = image_dataset(tmp_path, LABELS, spacing=2.0)  # x = 0, 2, 4, 6, 8, 10
    for part in ("train", "test"):
        s = PoseDataset(root, "s", part).stats
        # train rows: x = 0, 2, 6 -> mean 8/3; RMS distance from the mean by hand.
        assert s["n_train"] == 3 and s["t_mean"] == pytest.approx([8 / 3, 0, 0])
        dev = np.array([0, 2, 6]) - 8 / 3
        assert s["scale"] == pytest.approx(np.sqrt(np.mean(dev ** 2)))
    assert len(PoseDataset(root, "s", ["train", "test"])) == 5


def test_mean_image(tmp_path):
    imgs = [np.full((20, 30, 3), v, np.uint8) for v in (10, 20, 40, 0)]
    root = image_dataset(tmp_path, ["train", "train", "train", "test"], h=20, w=30, images=imgs)
    m = mean_image(PoseDataset(root, "s", "train", decode_size=None), size=20)
    assert m.shape == (3, 20, 30)
    assert float(m.mean()) == pytest.approx(70 / 3 / 255, abs=1e-6)
    t = posenet_train(size=20, crop=16, mean_image=m)
    x, _ = PoseDataset(root, "s", "train", t, decode_size=20)[0]
    assert x.shape == (3, 16, 16) and float(x.mean()) == pytest.approx((10 - 70 / 3) / 255, abs=1e-6)


def test_dataloader_with_workers_and_distributed_sampler(tmp_path):
    from torch.utils.data import DataLoader
    from torch.utils.data.distributed import DistributedSampler

    root = image_dataset(tmp_path, ["train"] * 8 + ["test"] * 2, h=40, w=40)
    ds = PoseDataset(root, "s", "train", posenet_train(size=36, crop=32), decode_size=36)
    loader = DataLoader(ds, batch_size=3, num_workers=2)
    seen = []
    for img, target in loader:
        assert img.shape[1:] == (3, 32, 32) and target["t"].dtype == torch.float64
        seen += target["image_id"]
    assert sorted(seen) == sorted(ds.image_ids.tolist())
    parts = [list(DistributedSampler(ds, num_replicas=2, rank=r, shuffle=True, seed=0)) for r in (0, 1)]
    assert len(parts[0]) == len(parts[1]) == 4 and sorted(parts[0] + parts[1]) == list(range(8))


def test_bad_inputs(tmp_path):
    root = image_dataset(tmp_path, ["train", "test"], intrinsics=False)
    _, target = PoseDataset(root, "s", "train")[0]
    assert not target["has_K"] and bool(torch.isnan(target["K"]).all())
    import pyarrow as pa
    import pyarrow.parquet as pq

    frames = pq.read_table(root / "frames.parquet")
    i = frames.schema.get_field_index("image_path")

    def tamper(paths):  # a hand-edited frames.parquet, with the split made again for it
        pq.write_table(frames.set_column(i, frames.schema.field(i), pa.array(paths, pa.string())),
                       root / "frames.parquet")
        write_split(root, "s", ["s1/00000", "s1/00001"], ["train", "test"], {}, overwrite=True)

    tamper([None, None])
    with pytest.raises(LsiError, match="no image_path"):
        PoseDataset(root, "s", "train")
    tamper(["../x.png", "a.png"])
    with pytest.raises(LsiError, match="inside the dataset folder"):
        PoseDataset(root, "s", "train")
    pq.write_table(frames, root / "frames.parquet")
    write_split(root, "s", ["s1/00000", "s1/00001"], ["train", "test"], {}, overwrite=True)
    (root / "images" / "00000.png").write_bytes(b"not an image")
    with pytest.raises(SourceLayoutError):
        PoseDataset(root, "s", "train")[0]
    with pytest.raises(LsiError, match="no split"):
        PoseDataset(root, "nope", "train")


def test_position_image_is_what_fakes_promise():
    assert position_image(4.0, 2, 2)[0, 0].tolist() == [100, 155, 128]


def test_split_naming_unknown_images_is_an_error(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    root = image_dataset(tmp_path, ["train", "test"])
    path = root / "splits" / "s.parquet"
    t = pq.read_table(path)
    pq.write_table(t.set_column(0, "image_id", pa.array(["gone/1", "s1/00001"])).replace_schema_metadata(
        t.schema.metadata), path)
    with pytest.raises(LsiError, match="not in frames.parquet"):
        PoseDataset(root, "s", "train")


def test_unknown_or_empty_selection_is_an_error(tmp_path):
    root = image_dataset(tmp_path, LABELS, h=48, w=64)
    with pytest.raises(LsiError, match="has no 'tset' images"):
        PoseDataset(root, "s", "tset")  # a typo must not give an empty dataset
    with pytest.raises(LsiError, match="has no 'val' images"):
        PoseDataset(root, "s", "val")  # lsi split writes train/test/buffer
    with pytest.raises(LsiError, match="no images left"):
        PoseDataset(root, "s", "train", ids=["not-an-id"])


def test_a_rank_holds_the_share_distributed_sampler_gives_it(tmp_path):
    from torch.utils.data.distributed import DistributedSampler

    from lsi_tools.core.errors import UsageError

    root = image_dataset(tmp_path, ["train"] * 7 + ["test"] * 2, h=8, w=8)
    full = PoseDataset(root, "s", "train", decode_size=None)
    for ws in (2, 3, 8):
        shares = []
        for r in range(ws):
            part = PoseDataset(root, "s", "train", decode_size=None, rank=r, world_size=ws)
            want = list(DistributedSampler(full, num_replicas=ws, rank=r, shuffle=False))
            assert part.image_ids.tolist() == [full.image_ids[i] for i in want]
            assert part.stats == full.stats  # statistics of the whole split on every rank
            assert part.target(len(part) - 1)["t"].tolist() == full.target(want[-1])["t"].tolist()
            shares += part.image_ids.tolist()
        assert sorted(set(shares)) == sorted(full.image_ids.tolist()) and len(shares) == -(-7 // ws) * ws
    for rank, ws in ((2, 2), (0, None), (-1, 2)):
        with pytest.raises(UsageError, match="rank"):
            PoseDataset(root, "s", "train", rank=rank, world_size=ws)


def test_ids_and_paths_index_like_numpy_arrays(tmp_path):
    root = image_dataset(tmp_path, LABELS)
    ds = PoseDataset(root, "s", ["train", "test"])
    ids = ds.image_ids
    assert ids[0] == "s1/00000" and isinstance(ids[np.int64(1)], str) and len(ids) == 5
    assert ids[1:3].tolist() == ["s1/00001", "s1/00002"] and ids[np.array([4, 0])].tolist() == ["s1/00005",
                                                                                               "s1/00000"]
    assert np.asarray(ids).dtype == object and list(ids) == ids.tolist()
    assert [str(p) for p in ds.image_paths] == [f"images/0000{i}.png" for i in (0, 1, 2, 3, 5)]
    assert ds.K.shape == (5, 3, 3) and ds.K[0].tolist() == ds.target(0)["K"].tolist()


def test_missing_or_dangling_image_is_one_error_and_opencv_prints_nothing(tmp_path, capfd):
    (tmp_path / "dangling.jpg").symlink_to(tmp_path / "gone.jpg")
    for name in ("dangling.jpg", "absent.jpg"):
        with pytest.raises(SourceLayoutError, match="found no such file"):
            read_rgb(tmp_path / name, 256, (320, 240))
    (tmp_path / "junk.jpg").write_bytes(b"not a jpeg at all")
    with pytest.raises(SourceLayoutError, match="undecodable data|expected a JPEG or PNG file"):
        read_rgb(tmp_path / "junk.jpg", None)
    out, err = capfd.readouterr()
    assert "dangling.jpg" not in err and "absent.jpg" not in err  # OpenCV printed no warning of its own
