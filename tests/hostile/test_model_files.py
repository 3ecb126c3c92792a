"""Crafted model files: each a real small model with ONE thing changed, all loadable with weights_only=True
(or refused earlier by their archive), each refused by ``lsi evaluate`` with exit 1 and one line naming the
file and the key path; the unchanged model still evaluates."""

from __future__ import annotations

import sys
import zipfile
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from hostile_kit import assert_one_line, run_cli  # noqa: E402
from test_torch_train import SMALL, ColourBackbone, labels_every_fifth  # noqa: E402
from torch_fakes import image_dataset  # noqa: E402

from lsi_tools.cli import main  # noqa: E402
from lsi_tools.torch.features import cached_features  # noqa: E402
from lsi_tools.torch.train import TrainConfig, save_model, train_regressor  # noqa: E402


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """(dataset folder, a valid model file, its blob) of a 2-epoch tiny head, features of every image cached."""
    tmp = tmp_path_factory.mktemp("model")
    root = image_dataset(tmp, labels_every_fifth(20), h=16, w=16, spacing=0.5)
    cfg = TrainConfig(**{**SMALL, "epochs": 2})
    path = save_model(tmp / "good.pt", train_regressor(root, "s", cfg, backbone=ColourBackbone, parallel=False))
    cached_features(root, "s", ["train", "test"], cfg.views, cfg.size, cfg.crop, cfg.seed, ColourBackbone)
    return root, path, torch.load(path, weights_only=True)


def _set(d, keys, value):
    for k in keys[:-1]:
        d = d[k]
    if value is _DROP:
        del d[keys[-1]]
    else:
        d[keys[-1]] = value


_DROP = object()
W = "head_t.weight"
# name -> (key path to change, new value (or _DROP), what the refusal must name)
MUTATIONS = {
    "no meta": (("meta",), _DROP, "the top level"),
    "no state": (("state_dict",), _DROP, "the top level"),
    "meta a list": (("meta",), [1, 2], "meta: expected a mapping"),
    "other format": (("meta", "format"), "lsi-pose-regressor/9", "meta['format']"),
    "no config": (("meta", "config"), _DROP, "meta['config']"),
    "config a string": (("meta", "config"), "lstm", "meta['config']: expected a mapping"),
    "val deep": (("meta", "val", "within"), [[[[[[1.0]]]]]], "meta['val']['within']"),
    "no model config": (("meta", "config", "model"), _DROP, "meta['config']['model']"),
    "unknown head": (("meta", "config", "model", "head"), "transformer", "meta['config']['model']['head']"),
    "epochs a string": (("meta", "config", "epochs"), "100", "meta['config']['epochs']: expected an integer"),
    "lr nan": (("meta", "config", "lr"), float("nan"), "meta['config']['lr']"),
    "size a bool": (("meta", "config", "size"), True, "meta['config']['size']"),
    "crop past size": (("meta", "config", "crop"), 4000, "meta['config']['crop']"),
    "huge fc": (("meta", "config", "model", "fc"), 10**12, "meta['config']['model']['fc']"),
    "rows x cols not fc": (("meta", "config", "model", "rows"), 5, "rows * cols"),
    "other feature size": (("meta", "config", "model", "in_dim"), 64, "state['fc.0.weight']: expected shape (32, 64)"),
    "no stats": (("meta", "stats"), _DROP, "meta['stats']"),
    "zero scale": (("meta", "stats", "scale"), 0.0, "meta['stats']['scale']"),
    "nan mean": (("meta", "stats", "t_mean"), [float("nan"), 0.0, 0.0], "meta['stats']['t_mean']"),
    "ids not a list": (("meta", "train_image_ids"), 7, "meta['train_image_ids']"),
    "split an int": (("meta", "split"), 3, "meta['split']"),
    "val nan": (("meta", "val", "median_position_m"), float("nan"), "meta['val']['median_position_m']"),
    "best epoch a float": (("meta", "best_epoch"), 1.5, "meta['best_epoch']"),
    "shape mismatch": (("state_dict", W), lambda w: torch.zeros(3, 3),
                       f"state['{W}']: expected shape (3, 32), found (3, 3)"),
    "nan weight": (("state_dict", W), lambda w: torch.full_like(w, float("nan")),
                   f"state['{W}']: expected finite"),
    "inf weight": (("state_dict", W), lambda w: w.clone().index_fill_(1, torch.tensor([5]), float("inf")),
                   f"state['{W}']"),
    "float64 weight": (("state_dict", W), lambda w: w.double(), "expected dtype float32"),
    "int weight": (("state_dict", W), lambda w: w.long(), "expected dtype float32"),
    "weight a list": (("state_dict", W), lambda w: w.tolist(), f"state['{W}']: expected a dense tensor"),
    "missing weight": (("state_dict", W), _DROP, f"state['{W}']"),
    "extra weight": (("state_dict", "head_x.weight"), torch.zeros(2), "state['head_x.weight']"),
    "state a list": (("state_dict",), [torch.zeros(2)], "state: expected a mapping"),
}


def _evaluate(root: Path, model: Path, capsys) -> tuple[int, str]:
    code = main(["evaluate", str(root), "--split", "s", "--model", str(model), "--no-control", "-q",
                 "--methods", "retrieval,oracle,mean", "--overwrite"])
    return code, capsys.readouterr().err


def _one_line(code: int, err: str, *needles: str) -> None:
    assert code == 1, err[-2000:]
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err[-2000:]
    text = " ".join(err.split())
    for n in needles:
        assert n in text, f"{n!r} not in {err!r}"


@pytest.mark.parametrize("name", sorted(MUTATIONS))
def test_a_crafted_model_is_refused_in_one_line(trained, tmp_path, capsys, name):
    root, good, blob = trained
    keys, value, needle = MUTATIONS[name]
    import copy

    bad = copy.deepcopy(blob)
    if callable(value):  # a tensor made from the original one (4 * hidden = 32 columns in the tiny head)
        value = value(bad["state_dict"][W])
    _set(bad, keys, value)
    path = tmp_path / "crafted.pt"
    torch.save(bad, path)
    torch.load(path, weights_only=True)  # every one of them loads: the checks are lsi's, not torch's
    code, err = _evaluate(root, path, capsys)
    _one_line(code, err, "crafted.pt", needle)


def test_a_top_level_list_and_a_self_consistent_wrong_head_are_refused(trained, tmp_path, capsys):
    root, _, blob = trained
    path = tmp_path / "list.pt"
    torch.save(list(blob["state_dict"].values()), path)
    _one_line(*_evaluate(root, path, capsys), "list.pt", "the top level")
    # a 'linear' head named in the config over the weights of an lstm one: the keys say so
    import copy

    bad = copy.deepcopy(blob)
    bad["meta"]["config"]["model"]["head"] = "linear"
    torch.save(bad, path)
    _one_line(*_evaluate(root, path, capsys), "list.pt", "state['", "linear head")
    # a head for 16-value features, weights and config agreeing: it loads, but cannot read this backbone's
    bad = copy.deepcopy(blob)
    bad["meta"]["config"]["model"]["in_dim"] = 16
    bad["state_dict"]["fc.0.weight"] = bad["state_dict"]["fc.0.weight"][:, :16].clone()
    torch.save(bad, path)
    _one_line(*_evaluate(root, path, capsys), "list.pt", "meta['config']['model']['in_dim']: expected 1280")


def test_archives_that_are_not_what_torch_writes_are_refused_before_loading(trained, tmp_path, capsys):
    root, good, _ = trained
    deflated = tmp_path / "deflated.pt"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(deflated, "w", zipfile.ZIP_DEFLATED) as dst:
        for m in src.infolist():
            dst.writestr(m.filename, src.read(m))
    _one_line(*_evaluate(root, deflated, capsys), "deflated.pt", "member", "uncompressed")
    for name, data in (("random.pt", b"\x80\x02garbage" * 10), ("half.pt", good.read_bytes()[:5000]),
                       ("empty.pt", b"")):
        (tmp_path / name).write_bytes(data)
        _one_line(*_evaluate(root, tmp_path / name, capsys), name)


def test_a_pickled_payload_is_still_refused(trained, tmp_path, capsys):
    root, _, blob = trained

    class Payload:
        def __reduce__(self):
            return (print, ("ran",))

    path = tmp_path / "pickle.pt"
    torch.save({**blob, "meta": {**blob["meta"], "x": Payload()}}, path)
    _one_line(*_evaluate(root, path, capsys), "pickle.pt", "not a model written by 'lsi train'")


def test_a_model_over_the_size_limit_and_a_zip_bomb_stay_small(trained, tmp_path):
    root, good, _ = trained
    res = run_cli("evaluate", root, "--split", "s", "--model", good, "--no-control", "-q", "--overwrite",
                  "--methods", "mean", env={"LSI_LIMIT_MODEL_BYTES": "1000"})
    assert_one_line(res, "good.pt", "LSI_LIMIT_MODEL_BYTES")
    # a member that inflates to 64 MiB from 64 kB: refused from the zip directory, nothing inflated
    bomb = tmp_path / "bomb.pt"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(bomb, "w") as dst:
        for m in src.infolist():
            dst.writestr(m, src.read(m))
        info = zipfile.ZipInfo("bomb/data/99")
        info.compress_type = zipfile.ZIP_DEFLATED
        with dst.open(info, "w") as f:
            for _ in range(64):
                f.write(b"\0" * (1 << 20))
    res = run_cli("evaluate", root, "--split", "s", "--model", bomb, "--no-control", "-q", "--overwrite",
                  "--methods", "mean")
    assert_one_line(res, "bomb.pt", "member")
    assert res.peak_mb < 1024


def test_the_unchanged_model_still_evaluates(trained, capsys):
    root, good, _ = trained
    code, err = _evaluate(root, good, capsys)
    assert code == 0, err
    assert good.with_suffix(".eval.json").is_file()
