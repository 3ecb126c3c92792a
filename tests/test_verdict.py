"""The split verdict (issue 11): sign-invariant loss, validation carve by split kind, selection on position and
rotation, failures counted as infinite, the control split and its interpretation, and no method reading a
test pose."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from test_torch_train import SMALL, ColourBackbone, labels_every_fifth  # noqa: E402
from torch_fakes import image_dataset  # noqa: E402

from lsi_tools.core.io import read_dataset, read_split, write_dataset, write_split  # noqa: E402
from lsi_tools.torch.evaluate import evaluate, retrieve, summarise  # noqa: E402
from lsi_tools.torch.model import pose_loss  # noqa: E402
from lsi_tools.torch.train import (  # noqa: E402
    TrainConfig,
    carve_validation,
    save_model,
    selection_score,
    train_regressor,
    validation_mode,
)
from lsi_tools.torch.verdict import ensure_control, interpretation, report_section  # noqa: E402

NO_SIFT = ("retrieval", "oracle", "mean")


def test_loss_does_not_care_about_the_quaternion_sign():
    t = torch.zeros(3, 3)
    q = torch.tensor([[0.0, 1.0, 0.0, 0.0], [0.6, 0.8, 0, 0], [1.0, 0, 0, 0]])
    # -q is the same rotation: zero rotation loss, whatever its scale.
    assert float(pose_loss(t, -2.5 * q, t, q, beta=1.0)) == pytest.approx(0.0, abs=1e-7)
    # Otherwise the nearer sign counts: q^ = (0, 0.8, -0.6, 0) vs q = (0.6, 0.8, 0, 0):
    # |q - q^| = |(0.6, 0, 0.6, 0)| = 0.8485, |q + q^| = |(0.6, 1.6, -0.6, 0)| = 1.8111.
    q1 = torch.tensor([[0.6, 0.8, 0.0, 0.0]])
    qh = torch.tensor([[0.0, 0.8, -0.6, 0.0]])
    assert float(pose_loss(torch.zeros(1, 3), qh, torch.zeros(1, 3), q1, beta=2.0)) == pytest.approx(
        2 * np.sqrt(0.72), rel=1e-6)


def test_selection_score_weighs_position_and_rotation():
    # Against a mean pose of 4 m / 60 deg: 1 m / 30 deg scores 0.25 + 0.5; 0.5 m / 90 deg scores 0.125 + 1.5.
    ref = (4.0, 60.0)
    a = selection_score({"median_position_m": 1.0, "median_rotation_deg": 30.0}, ref)
    b = selection_score({"median_position_m": 0.5, "median_rotation_deg": 90.0}, ref)
    assert a == pytest.approx(0.75) and b == pytest.approx(1.625) and a < b
    assert selection_score({"median_position_m": 1.0, "median_rotation_deg": 20.0}, None) == pytest.approx(3.0)
    assert selection_score({"median_position_m": None, "median_rotation_deg": None}, ref) == float("inf")


def test_validation_follows_the_split_kind(tmp_path):
    assert validation_mode("auto", {"mode": "spatial"}) == "spatial"
    assert validation_mode("auto", {"mode": "official"}) == "random"
    assert validation_mode("auto", {"mode": "random"}) == "random"
    assert validation_mode("spatial", {"mode": "random"}) == "spatial"
    root = image_dataset(tmp_path, labels_every_fifth(50), h=8, w=8, spacing=0.25)
    frames = read_dataset(root).frames
    table, _ = read_split(root, "s")
    fit_ids, val_ids = carve_validation(frames, table, 0.25, 5.0, seed=0, mode="random")
    # Random by location: every training image is used (no gap), 25 % of the 40 locations validate.
    assert len(fit_ids) + len(val_ids) == 40 and len(val_ids) == 10 and not set(fit_ids) & set(val_ids)
    x = np.sort([int(v.split("/")[-1]) for v in val_ids])
    assert np.diff(x).max() > 5                      # scattered, not one block as a spatial carve would be


def test_summarise_counts_failures_as_infinitely_wrong():
    pos = np.array([0.1, 0.2, 0.3, 0.4])
    rot = np.array([1.0, 2.0, 3.0, 40.0])
    ok = np.array([True, True, False, True])
    s = summarise(pos, rot, ok)
    # Median over [0.1, 0.2, 0.4, inf] is 0.3; of the rotations [1, 2, 40, inf] 21.
    assert s["median_position_m"] == pytest.approx(0.3) and s["median_rotation_deg"] == pytest.approx(21.0)
    assert s["n"] == 4 and s["n_placed"] == 3 and s["placed_share"] == pytest.approx(0.75)
    assert s["mean_position_m"] == pytest.approx(0.7 / 3)
    within = {(w["position_m"], w["rotation_deg"]): w["share"] for w in s["within"]}
    assert within[(0.25, 2.0)] == pytest.approx(0.5)        # 0.1/1 and 0.2/2; the failure is not within
    assert within[(5.0, 10.0)] == pytest.approx(0.5)        # 0.4 m but 40 deg is not
    half = summarise(pos, rot, np.array([True, False, False, False]))
    assert half["median_position_m"] is None                # most images failed: no finite median


def test_retrieve_top_k():
    train = np.eye(4)[[0, 1, 2, 3]] + 0.01
    query = np.array([[1.0, 0.5, 0.0, 0.0]])
    assert retrieve(train, query).tolist() == [0]
    assert retrieve(train, query, k=3).tolist() == [[0, 1, 2]] or retrieve(train, query, k=3)[0, :2].tolist() == [0, 1]
    assert retrieve(train, query, k=10).shape == (1, 4)


def _metrics(split, head_m, mean_m):
    return {"split": split, "head": "lstm", "methods": {"regressor (lstm)": {"median_position_m": head_m},
                                                        "mean pose": {"median_position_m": mean_m}}}


def test_interpretation_reads_the_split_against_the_control():
    new = interpretation(_metrics("spatial-2m", 11.0, 10.0), _metrics("ctrl", 2.0, 10.0))
    assert new["level"] == "new-places" and "1.10x the mean pose while on the control it is 0.20x" in new["line"]
    assert "tests places the training set does not cover" in new["line"]
    assert interpretation(_metrics("a", 2.5, 10.0), _metrics("c", 2.0, 10.0))["level"] == "covered"
    assert interpretation(_metrics("a", 5.5, 10.0), _metrics("c", 2.0, 10.0))["level"] == "partly"
    assert interpretation(_metrics("a", 9.0, 10.0), _metrics("c", 8.0, 10.0))["level"] == "model"
    assert interpretation(_metrics("a", 9.0, 10.0), None)["level"] == "unknown"


def _permute_test_poses(root, dest, seed=1):
    """The same dataset with the TEST images' poses shuffled among themselves (images and ids unchanged)."""
    from lsi_tools.core.io import ImageTransfer

    ds = read_dataset(root)
    table, info = read_split(root, "s")
    labels = dict(zip(table.column("image_id").to_pylist(), table.column("split").to_pylist(), strict=True))
    f = ds.frames
    ids = f.column("image_id").to_pylist()
    te = np.array([i for i, k in enumerate(ids) if labels.get(k) == "test"])
    t = np.asarray(f.column("world_from_cam_t").combine_chunks().flatten()).reshape(-1, 3).copy()
    t[te] = t[np.random.default_rng(seed).permutation(te)]
    t[te, 1] += 3.0          # and moved off the line: any use of them would show
    import pyarrow as pa

    col = pa.FixedSizeListArray.from_arrays(pa.array(t.ravel()), 3).cast(f.schema.field("world_from_cam_t").type)
    f2 = f.set_column(f.schema.get_field_index("world_from_cam_t"), f.schema.field("world_from_cam_t"), col)
    paths = f.column("image_path").to_pylist()
    write_dataset(dest, f2, ds.manifest, images=ImageTransfer([root / p for p in paths], paths, "copy"))
    write_split(dest, "s", table.column("image_id").to_pylist(), table.column("split").to_pylist(),
                {"params": info.get("params", {})}, frames=f2)
    return dest


def test_no_method_reads_a_test_pose(tmp_path):
    root = image_dataset(tmp_path / "a", labels_every_fifth(50), h=40, w=40, spacing=0.2)
    res = train_regressor(root, "s", TrainConfig(**SMALL), backbone=ColourBackbone)
    model = save_model(tmp_path / "m.pt", res)
    other = _permute_test_poses(root, tmp_path / "b" / "ds")
    a = evaluate(root, "s", model, backbone=ColourBackbone, methods=NO_SIFT)
    b = evaluate(other, "s", model, backbone=ColourBackbone, methods=NO_SIFT)
    assert set(a["per_image"]["methods"]) == {"regressor (lstm)", "retrieval", "pose oracle", "mean pose"}
    for name, est in a["per_image"]["methods"].items():
        if name == "pose oracle":   # by definition it looks up the training location nearest the TRUE one
            assert est["t"] != b["per_image"]["methods"][name]["t"]
            continue
        assert est["q"] == b["per_image"]["methods"][name]["q"], name
        assert est["t"] == b["per_image"]["methods"][name]["t"], name
    # ... while the scores do change (the test poses moved 3 m): the check above is not vacuous.
    assert b["methods"]["retrieval"]["median_position_m"] > a["methods"]["retrieval"]["median_position_m"] + 2


def test_control_split_and_cli_verdict(tmp_path, monkeypatch):
    import lsi_tools.torch.features as features
    from lsi_tools.cli import main

    monkeypatch.setattr(features, "load_backbone", ColourBackbone)
    monkeypatch.setattr("lsi_tools.torch.evaluate.load_backbone", ColourBackbone)
    monkeypatch.setattr("lsi_tools.torch.train.load_backbone", ColourBackbone)
    labels = ["test" if 20 <= i < 30 else ("buffer" if 18 <= i < 32 else "train") for i in range(50)]
    root = image_dataset(tmp_path, labels, h=40, w=40, spacing=0.2)
    write_split(root, "s", [f"s1/{i:05d}" for i in range(50)], labels,
                {"params": {"mode": "spatial", "min_gap_m": 0.3, "region_size_m": 2.0}}, overwrite=True)
    name = ensure_control(root, "s")
    ctrl, info = read_split(root, name)
    assert name == "s-control" and info["params"]["mode"] == "random" and info["params"]["control_of"] == "s"
    assert set(ctrl.column("split").to_pylist()) == {"train", "test"}
    assert ensure_control(root, "s") == name                 # an existing control of the right kind is reused
    model = tmp_path / "m.pt"
    common = ["--epochs", "20", "--views", "2", "--lr", "0.01", "--batch-size", "16", "-q"]
    assert main(["train", str(root), "--split", "s", "--model", str(model), *common]) == 0
    for rep in ("r", "c"):
        (tmp_path / f"{rep}.json").write_text(json.dumps({"title": rep, "sections": []}))
    assert main(["evaluate", str(root), "--split", "s", "--model", str(model), "--methods", "retrieval,oracle,mean",
                 "--report", str(tmp_path / "r.json"), "--control-report", str(tmp_path / "c.json"), "-q"]) == 0
    out = json.loads(model.with_suffix(".eval.json").read_text())
    assert out["control"] == "s-control" and set(out["splits"]) == {"s", "s-control"}
    assert (tmp_path / "s-control-lstm.pt").is_file()        # the control's model, trained with the same settings
    assert "the regressor is" in out["interpretation"]["line"]
    for rep, split in (("r", "s"), ("c", "s-control")):
        sec = json.loads((tmp_path / f"{rep}.json").read_text())["sections"][0]
        assert sec["data"]["split"] == split
        assert {"regressor (lstm)", "retrieval", "pose oracle", "mean pose"} == set(sec["data"]["methods"])
        assert len(sec["figures"]) == 2 and all(f["png_base64"] for f in sec["figures"])
    # The test block is 10 locations set apart: retrieval there is at least 0.4 m off; on the control ~0.2 m.
    s, c = out["splits"]["s"]["methods"], out["splits"]["s-control"]["methods"]
    assert s["retrieval"]["median_position_m"] > c["retrieval"]["median_position_m"]


def test_report_section_lists_half_turns():
    per = {"image_id": ["a", "b"], "nearest_train_m": [0.1, 0.2],
           "methods": {"retrieval": {"position_m": [0.1, 0.3], "rotation_deg": [170.0, 3.0], "q": [], "t": []}}}
    m = {"split": "s", "head": "lstm", "n_test": 2, "methods": {"retrieval": summarise(
        np.array([0.1, 0.3]), np.array([170.0, 3.0]), np.array([True, True]))}, "per_image": per,
        "half_turns": [{"method": "retrieval", "test_image": "a", "pair_image": "t7", "rotation_deg": 170.0,
                        "position_m": 0.1}]}
    res = {"split": "s", "control": None, "splits": {"s": m}, "interpretation": interpretation(m, None)}
    sec = report_section(res)
    assert sec["tables"][1]["rows"] == [["s", "retrieval", "a", "t7", 170.0, 0.1]]
    assert sec["data"]["half_turn_counts"] == {"s": {"retrieval": 1}}


def test_fewer_views_are_served_from_a_wider_cache(tmp_path):
    from lsi_tools.torch.features import cached_features

    root = image_dataset(tmp_path, labels_every_fifth(10), h=40, w=40, spacing=0.2)
    ids2, f2 = cached_features(root, "s", ["train", "test"], 2, 36, 32, 0, ColourBackbone)

    def no_backbone():
        raise AssertionError("the two-view cache holds view 0 of every image")

    ids1, f1 = cached_features(root, "s", ["test", "train"], 1, 36, 32, 0, no_backbone)
    assert ids1.tolist() == ids2.tolist() and np.array_equal(f1, f2[:, :1])


def test_cli_verdict_with_sift_on_a_rendered_navvis_capture(tmp_path, capsys):
    """The whole verb as the demo runs it: a NavVis-layout dataset (no intrinsics, like the release) with the
    rig file's calibration given by --intrinsics, every method, the control made and trained on the fly."""
    pytest.importorskip("pycolmap")
    pytest.importorskip("open3d")
    pytest.importorskip("efficientnet_lite_pytorch")
    from lsi_tools.cli import main
    from lsi_tools.synth import synthesize

    cap = synthesize(tmp_path / "cap", locations=12, image_size=(320, 240), seed=0).root
    ds = tmp_path / "ds"
    assert main(["convert", "navvis-indoor", str(cap), str(ds), "-q"]) == 0
    assert main(["split", str(ds), "--name", "sp", "--mode", "spatial", "--min-gap", "1", "--region-size", "4",
                 "-q"]) == 0
    model = tmp_path / "m.pt"
    assert main(["train", str(ds), "--split", "sp", "--model", str(model), "--epochs", "3", "--views", "1",
                 "-q"]) == 0
    capsys.readouterr()
    # Asked for by name without intrinsics: refused in one line; by default it is skipped with a note.
    assert main(["evaluate", str(ds), "--split", "sp", "--model", str(model), "--methods", "sift", "--no-control",
                 "-q"]) == 1
    err = capsys.readouterr().err
    assert "no intrinsics" in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert main(["evaluate", str(ds), "--split", "sp", "--model", str(model), "--no-control", "--overwrite"]) == 0
    assert "structure (sift) skipped" in capsys.readouterr().err
    assert main(["evaluate", str(ds), "--split", "sp", "--model", str(model), "--intrinsics", str(cap / "rig.yaml"),
                 "--overwrite", "-q"]) == 0
    out = json.loads(model.with_suffix(".eval.json").read_text())
    assert set(out["splits"]) == {"sp", "sp-control"}
    for m in out["splits"].values():
        s = m["methods"]["structure (sift)"]
        assert s["n"] == m["n_test"] and 0 <= s["n_placed"] <= s["n"] and s["placed_share"] is not None
        assert Path(m["structure"]["points_file"]).is_file() and m["structure"]["n_points"] > 100
    # On the control the test places lie among training ones: SIFT places most of them, to centimetres.
    c = out["splits"]["sp-control"]["methods"]["structure (sift)"]
    assert c["placed_share"] >= 0.5 and c["median_position_m"] is not None and c["median_position_m"] < 0.25



def test_train_and_evaluate_refuse_bad_targets_before_any_work(tmp_path, capsys):
    from lsi_tools.cli import main

    root = image_dataset(tmp_path, labels_every_fifth(10), h=8, w=8)
    (tmp_path / "adir").mkdir()
    assert main(["train", str(root), "--split", "s", "--model", ""]) == 2               # bad usage, not exit 1
    assert main(["train", str(root), "--split", "s", "--model", str(tmp_path / "adir"), "--overwrite"]) == 1
    err = capsys.readouterr().err
    assert "is a folder" in err and "Traceback" not in err
    assert not (root / "cache").exists()                                                # refused before features
    model = tmp_path / "m.pt"
    model.write_bytes(b"not a model")
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"split": "official", "sections": []}))
    bad = tmp_path / "bad.json"
    bad.write_bytes(b"\xff\xfe{}")
    for report, needle in ((other, "not of 's'"), (bad, "byte 0xff at offset 0")):
        capsys.readouterr()
        assert main(["evaluate", str(root), "--split", "s", "--model", str(model), "--report", str(report)]) == 1
        err = capsys.readouterr().err
        assert needle in err and len(err.strip().splitlines()) == 1, err
        assert not model.with_suffix(".eval.json").exists()                            # nothing half-written


@pytest.mark.parametrize("threads", [1, None])
def test_refit_beside_the_selection_equals_the_refit_after_it(tmp_path, threads):
    # The refit in a second process, in step with the selection run, must end with the very weights of the refit
    # run on its own afterwards (same seeds, rates and batches; nothing after the chosen epoch counts). Dropout is
    # on, so the global generator's draws must line up too; patience stops the selection before the last epoch.
    from lsi_tools.torch.model import ModelConfig

    root = image_dataset(tmp_path, labels_every_fifth(50), h=40, w=40, spacing=0.2)
    model = ModelConfig(**{**SMALL["model"].to_dict(), "dropout": 0.3})
    # threads=None: the selection keeps torch's thread count, and the child must use the same one.
    cfg = TrainConfig(**{**SMALL, "epochs": 40, "patience": 3, "model": model, "threads": threads})
    after = train_regressor(root, "s", cfg, backbone=ColourBackbone, parallel=False)
    beside = train_regressor(root, "s", cfg, backbone=ColourBackbone, parallel=True)
    assert beside.meta["refit_beside"] and not after.meta["refit_beside"]
    assert len(after.meta["history"]) < 40                 # patience stopped it: the child had to stop early too
    assert after.meta["refit_epochs"] == beside.meta["refit_epochs"] == after.meta["best_epoch"] + 1
    sa, sb = after.model.state_dict(), beside.model.state_dict()
    assert sa.keys() == sb.keys()
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k
    # ... and both are the refit, not the selection run's model (which never saw the validation images).
    selection = train_regressor(root, "s", TrainConfig(**{**SMALL, "epochs": 40, "patience": 3, "model": model,
                                                         "refit": False}), backbone=ColourBackbone)
    assert not all(torch.equal(v, sa[k]) for k, v in selection.model.state_dict().items())
