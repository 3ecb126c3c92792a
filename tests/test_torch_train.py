"""Training and evaluation end to end on tiny image datasets (a stand-in backbone; one real-backbone run)."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from torch_fakes import image_dataset  # noqa: E402

from lsi_tools.cli import main  # noqa: E402
from lsi_tools.core.errors import LsiError  # noqa: E402
from lsi_tools.core.io import read_dataset, read_split  # noqa: E402
from lsi_tools.torch.evaluate import evaluate  # noqa: E402
from lsi_tools.torch.features import cached_features, view_offsets  # noqa: E402
from lsi_tools.torch.model import ModelConfig  # noqa: E402
from lsi_tools.torch.train import TrainConfig, carve_validation, save_model, train_regressor  # noqa: E402


class ColourBackbone(torch.nn.Module):
    """Stand-in for EfficientNet: the mean red value (it encodes x) as 640 cosines and sines, so the
    cosine similarity of two features, sum(cos((a - b) f)) / 640, peaks where the reds agree."""

    def forward(self, x):
        red = x[:, 0].mean(dim=(1, 2))[:, None] * torch.linspace(0.2, 3.0, 640)[None]  # ImageNet-normalised
        return torch.cat([torch.cos(red), torch.sin(red)], dim=1)


def labels_every_fifth(n):
    return ["test" if i % 5 == 2 else "train" for i in range(n)]


SMALL = dict(size=36, crop=32, views=2, epochs=20, batch_size=32, lr=1e-2, val_fraction=0.2, val_min_gap=0.0,
             model=ModelConfig(fc=32, rows=4, cols=8, hidden=8, dropout=0.0))


def test_carve_validation_is_inside_train_and_apart(tmp_path):
    root = image_dataset(tmp_path, labels_every_fifth(40), h=8, w=8, spacing=0.25)
    frames = read_dataset(root).frames
    table, _ = read_split(root, "s")
    train = set(np.asarray(table.column("image_id"))[np.asarray(table.column("split")) == "train"].tolist())
    fit_ids, val_ids = carve_validation(frames, table, 0.2, 0.6, seed=0)
    assert set(fit_ids) | set(val_ids) <= train and not set(fit_ids) & set(val_ids)
    x = {f"s1/{i:05d}": i * 0.25 for i in range(40)}
    gap = min(abs(x[a] - x[b]) for a in fit_ids for b in val_ids)
    assert gap >= 0.6 - 1e-9
    with pytest.raises(LsiError, match="need both"):
        carve_validation(frames, table, 0.2, 100.0, seed=0)   # everything near validation is dropped
    with pytest.raises(LsiError, match="--val-fraction"):
        carve_validation(frames, table, 0.0, 0.0, seed=0)


def test_carve_validation_takes_the_region_size(tmp_path):
    root = image_dataset(tmp_path, labels_every_fifth(40), h=8, w=8, spacing=0.25)   # x = 0.25 * i
    frames = read_dataset(root).frames
    table, _ = read_split(root, "s")

    def val_x(region):
        _, val = carve_validation(frames, table, 0.25, 0.0, seed=0, region_size=region)
        return np.sort([int(v.split("/")[-1]) * 0.25 for v in val])

    one_block = val_x(1000.0)      # one cell holds everything: validation is one sweep along x
    assert len(one_block) >= 4
    assert one_block.max() - one_block.min() <= 0.25 * (len(one_block) * 5 / 4 + 1)
    # Cells of 2 m: validation takes whole cells (all their training locations) but for the last one.
    train_x = np.array([i * 0.25 for i, lab in enumerate(labels_every_fifth(40)) if lab == "train"])
    val = val_x(2.0)
    cells = np.unique(np.floor(val / 2.0))
    partial = [c for c in cells if np.sum(np.floor(val / 2.0) == c) < np.sum(np.floor(train_x / 2.0) == c)]
    assert len(cells) >= 2 and len(partial) <= 1


def test_view_offsets():
    o = view_offsets("a/b", (40, 50), 32, 3, seed=0)
    assert o[0].tolist() == [4, 9]                          # (40 - 32) // 2, (50 - 32) // 2
    assert ((o >= 0) & (o <= [[8, 18]])).all()
    assert np.array_equal(o, view_offsets("a/b", (40, 50), 32, 3, seed=0))


def test_train_then_evaluate_beats_mean_pose(tmp_path):
    root = image_dataset(tmp_path, labels_every_fifth(50), h=40, w=40, spacing=0.2)  # x in 0 .. 9.8 m
    cfg = TrainConfig(**SMALL)
    res = train_regressor(root, "s", cfg, backbone=ColourBackbone)
    assert res.meta["n_fit"] + res.meta["n_val"] <= 40 and res.meta["split"] == "s"
    # Features were cached: a second call must not need a backbone at all.
    def no_backbone():
        raise AssertionError("cache not used")
    ids, feats = cached_features(root, "s", ["train"], 2, 36, 32, 0, no_backbone)
    assert feats.shape == (40, 2, 1280)
    path = save_model(tmp_path / "m.pt", res)
    m = evaluate(root, "s", path, backbone=ColourBackbone, methods=("retrieval", "oracle", "mean"))
    meth = m["methods"]
    assert set(meth) == {"regressor (lstm)", "retrieval", "pose oracle", "mean pose"}
    assert all(s["n"] == 10 for s in meth.values())
    # Test images sit between training ones 0.2 m apart: oracle and retrieval are 0.2 m off by hand.
    assert meth["pose oracle"]["median_position_m"] == pytest.approx(0.2)
    assert meth["retrieval"]["median_position_m"] == pytest.approx(0.2)
    assert meth["regressor (lstm)"]["median_position_m"] < meth["mean pose"]["median_position_m"] / 3
    assert m["train_methods"]["regressor (lstm)"]["n"] == 40    # the error on its own training images too
    with pytest.raises(LsiError, match="trained on split"):
        evaluate(root, "other", path, backbone=ColourBackbone)
    # The same split name made again with other labels: its test set now holds training images.
    ds = read_dataset(root)
    ids = ds.frames.column("image_id").to_pylist()
    from lsi_tools.core.io import write_split

    write_split(root, "s", ids, ["test" if i % 5 == 3 else "train" for i in range(50)], {"mode": "hand"},
                overwrite=True, frames=ds.frames)
    with pytest.raises(LsiError, match="were training images of this model"):
        evaluate(root, "s", path, backbone=ColourBackbone)
    assert set(res.meta["train_image_ids"]) == {ids[i] for i in range(50) if i % 5 != 2}
    other = image_dataset(tmp_path / "other", labels_every_fifth(20), h=40, w=40, spacing=0.2)
    with pytest.raises(LsiError, match="trained on another dataset"):
        evaluate(other, "s", path, backbone=ColourBackbone)


def test_cli_train_and_evaluate_with_the_real_backbone(tmp_path, capsys):
    pytest.importorskip("efficientnet_lite_pytorch")
    root = image_dataset(tmp_path, ["train"] * 6 + ["test"] * 2, h=48, w=64)
    model = tmp_path / "m.pt"
    args = ["train", str(root), "--split", "s", "--model", str(model), "--epochs", "2", "--views", "1",
            "--val-fraction", "0.3", "-q"]
    assert main(args) == 0 and model.is_file()
    assert main(args) == 1                                      # exists, no --overwrite
    assert "already exists" in capsys.readouterr().err
    (tmp_path / "report.json").write_text(json.dumps({"title": "r", "sections": []}))
    assert main(["evaluate", str(root), "--split", "s", "--model", str(model), "-q", "--no-control",
                 "--methods", "retrieval,oracle,mean",
                 "--report", str(tmp_path / "report.json"), "--html", str(tmp_path / "report.html")]) == 0
    metrics = json.loads(model.with_suffix(".eval.json").read_text())["splits"]["s"]
    assert metrics["n_test"] == 2 and metrics["methods"]["retrieval"]["n"] == 2
    doc = json.loads((tmp_path / "report.json").read_text())
    assert [s["id"] for s in doc["sections"]] == ["regressor"]
    assert "Every method on the split and its control" in (tmp_path / "report.html").read_text()
    feats = list((root / "cache" / "features").glob("*.npz"))
    assert len(feats) == 1                                      # one view: train and test share a file
    with np.load(feats[0]) as z:
        assert z["feats"].shape == (8, 1, 1280) and np.isfinite(z["feats"]).all()


def test_cli_errors_are_one_line(tmp_path, capsys):
    root = image_dataset(tmp_path, ["train", "test"], h=8, w=8)
    assert main(["evaluate", str(root), "--split", "s", "--model", str(tmp_path / "none.pt")]) == 1
    err = capsys.readouterr().err
    assert "no such model file" in err and "Traceback" not in err


def test_example_script_runs(tmp_path, capsys):
    pytest.importorskip("efficientnet_lite_pytorch")
    import runpy
    from pathlib import Path

    root = image_dataset(tmp_path, ["train"] * 6 + ["test"] * 2, h=48, w=64)
    example = Path(__file__).resolve().parents[1] / "examples" / "train_regressor.py"
    main_fn = runpy.run_path(str(example))["main"]
    metrics = main_fn([str(root), "--split", "s", "--epochs", "2", "--views", "1"])
    assert metrics["n_test"] == 2 and set(metrics["methods"]) >= {"retrieval", "mean pose"}
    assert "batch (4, 3, 224, 224)" in capsys.readouterr().out
