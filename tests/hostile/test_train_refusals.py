"""Careless training: a diverging run fails (exit 1, one line, nothing saved, no worker left), nonsense numbers
are refused by argparse (exit 2 naming the option), unwritable outputs and unusable derived names are refused
before any work, and a signal during training ends with 130/143 and leaves nothing behind."""

from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from test_torch_train import SMALL, ColourBackbone, labels_every_fifth  # noqa: E402
from torch_fakes import image_dataset  # noqa: E402

from lsi_tools.cli import main  # noqa: E402
from lsi_tools.core.errors import LsiError  # noqa: E402
from lsi_tools.torch.features import cached_features  # noqa: E402
from lsi_tools.torch.fit import TrainConfig  # noqa: E402
from lsi_tools.torch.train import train_regressor  # noqa: E402
from lsi_tools.torch.worker import Child  # noqa: E402


@pytest.fixture
def ds(tmp_path):
    """A tiny dataset whose features for the CLI's defaults (size 256, crop 224, one view) are cached already,
    so `lsi train --views 1` never loads the real backbone."""
    root = image_dataset(tmp_path, labels_every_fifth(30), h=16, w=16, spacing=0.5)
    cached_features(root, "s", ["train", "test"], 1, 256, 224, 0, ColourBackbone)
    return root


def _workers_in(folder: Path) -> list[int]:
    """Worker processes started from ``folder`` (the tests run the CLI there): none may outlive it."""
    found = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
            cwd = os.readlink(f"/proc/{pid}/cwd")
        except OSError:
            continue
        if b"lsi_tools.torch.worker" in cmd and cwd == str(folder):
            found.append(int(pid))
    return found


def _leftovers(folder: Path) -> list[str]:
    return [p.name for p in folder.rglob("*") if ".tmp-" in p.name]


@pytest.mark.parametrize("parallel", [False, True])
def test_a_diverging_run_fails_in_the_selection_and_beside_it(ds, parallel):
    cfg = TrainConfig(**{**SMALL, "lr": 1e30, "epochs": 5})
    with pytest.raises(LsiError, match=r"training diverged at epoch \d+ \(loss (nan|inf)[^)]*\); try a smaller --lr"):
        train_regressor(ds, "s", cfg, backbone=ColourBackbone, parallel=parallel)


def test_a_diverging_refit_child_fails_and_stops(ds):
    feats = np.random.default_rng(0).normal(size=(8, 1, 1280))
    q, t = np.tile([1.0, 0, 0, 0], (8, 1)), np.arange(24.0).reshape(8, 3)
    cfg = TrainConfig(**{**SMALL, "lr": 1e30}).to_dict()
    child = Child("lsi_tools.torch.fit:refit_beside", "refit", feats=feats, q=q, t=t,
                  stats={"t_mean": [0.0, 0.0, 0.0], "scale": 1.0}, cfg=cfg)
    for epoch in range(20):  # the selection's verdicts: every epoch the best so far (it waits for each)
        child.send((epoch, True, epoch == 19))
    try:
        with pytest.raises(LsiError, match=r"refit in a second process failed: training diverged at epoch \d+"):
            child.result()
    finally:
        child.close()
    assert not child.alive()


def test_cli_train_that_diverges_saves_nothing(ds, tmp_path, capsys, monkeypatch):
    import lsi_tools.torch.fit as fit

    real = fit._epoch
    monkeypatch.setattr(fit, "_epoch", lambda *a: real(*a) * float("nan"))  # (--lr itself is bounded)
    model = tmp_path / "models" / "m.pt"
    code = main(["train", str(ds), "--split", "s", "--views", "1", "--epochs", "3", "--model", str(model), "-q"])
    err = capsys.readouterr().err
    assert code == 1 and len(err.strip().splitlines()) == 1, err
    assert "training diverged at epoch 1 (loss nan)" in err and "Traceback" not in err
    assert not model.exists() and not _leftovers(tmp_path / "models" if model.parent.exists() else tmp_path)
    assert not _workers_in(Path.cwd())


@pytest.mark.parametrize("option,value", [("--lr", "1e30"), ("--lr", "0"), ("--lr", "-1"), ("--lr", "nan"),
                                          ("--lr", "inf"), ("--lr", "11"), ("--beta", "nan"), ("--beta", "1e300"),
                                          ("--val-min-gap", "inf"), ("--val-region-size", "0"),
                                          ("--val-region-size", "1e300")])
def test_nonsense_numbers_are_usage_errors(ds, capsys, option, value):
    assert main(["train", str(ds), "--split", "s", option, value, "-q"]) == 2
    err = capsys.readouterr().err
    assert option in err and "Traceback" not in err
    assert not (ds / "models").exists()


@pytest.mark.parametrize("blocker", ["cache", "cache/features"])
def test_an_unwritable_cache_is_refused_before_any_work(ds, tmp_path, capsys, blocker, monkeypatch):
    import shutil

    import lsi_tools.torch.train as train

    shutil.rmtree(ds / "cache")
    (ds / blocker).parent.mkdir(parents=True, exist_ok=True)
    (ds / blocker).write_text("a file where the cache folder goes")
    monkeypatch.setattr(train, "cached_features", lambda *a, **k: pytest.fail("work started"))
    assert main(["train", str(ds), "--split", "s", "--views", "1", "-q"]) == 1
    err = capsys.readouterr().err
    assert "cannot be written" in err and "is a file" in err and len(err.strip().splitlines()) == 1


def test_a_control_name_past_the_limit_is_refused_before_loading(ds, tmp_path, capsys):
    long = "s" * 195  # + '-control' = 203 bytes > 200
    code = main(["evaluate", str(ds), "--split", long, "--model", str(tmp_path / "absent.pt"), "-q"])
    err = capsys.readouterr().err
    assert code == 2 and "--control" in err and "Traceback" not in err  # not 'no such model file': nothing read


@pytest.mark.parametrize("signum,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_during_training_ends_cleanly(ds, tmp_path, signum, code):
    """The signal comes once the refit child runs beside the selection (training is under way)."""
    import subprocess

    models = tmp_path / "models"
    p = subprocess.Popen([sys.executable, "-m", "lsi_tools.cli", "train", str(ds), "--split", "s", "--views", "1",
                          "--epochs", "100000", "--patience", "0", "--model", str(models / "m.pt")],
                         cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 90
    while not _workers_in(tmp_path) and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)
    p.send_signal(signum)
    out, err = p.communicate(timeout=60)
    assert p.returncode == code, err[-2000:]
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err[-2000:]
    time.sleep(0.5)
    assert not _workers_in(tmp_path)
    assert not (models / "m.pt").exists() and not (models.exists() and _leftovers(models))
