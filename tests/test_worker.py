"""The worker processes beside a training run (lsi_tools.torch.worker): usable from a plain script, failures
reported as one line, and a child whose caller goes away stops without leaving anything behind."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from test_torch_train import SMALL, ColourBackbone, labels_every_fifth  # noqa: E402, F401
from torch_fakes import image_dataset  # noqa: E402

from lsi_tools.core.errors import LsiError  # noqa: E402
from lsi_tools.torch.train import TrainConfig, train_regressor  # noqa: E402
from lsi_tools.torch.worker import Child  # noqa: E402

TESTS = Path(__file__).resolve().parent
TRAIN = "lsi_tools.torch.verdict:train_job"


def test_a_script_without_a_main_guard_can_train_with_the_refit_beside(tmp_path):
    # multiprocessing's spawn would run this script again in the child and fail; the worker imports only lsi_tools.
    root = image_dataset(tmp_path / "ds", labels_every_fifth(40), h=40, w=40, spacing=0.2)
    script = tmp_path / "plain.py"
    script.write_text(
        "import sys\n"
        f"sys.path.insert(0, {str(TESTS)!r})\n"
        "from test_torch_train import SMALL, ColourBackbone\n"
        "from lsi_tools.torch.train import TrainConfig, train_regressor\n"
        f"res = train_regressor({str(root)!r}, 's', TrainConfig(**SMALL), backbone=ColourBackbone, parallel=True)\n"
        "assert res.meta['refit_beside'] and res.meta['refit_epochs'] >= 1\n"
        "print('trained', res.meta['refit_epochs'])\n")
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.startswith("trained")
    assert "Traceback" not in run.stderr


def test_a_failing_job_is_one_line_naming_what_failed(tmp_path):
    child = Child(TRAIN, "training", root=str(tmp_path / "nowhere"), split_name="s",
                  cfg=TrainConfig(**SMALL).to_dict(), path=str(tmp_path / "m.pt"), overwrite=False)
    try:
        with pytest.raises(LsiError, match=r"the training in a second process failed: .*nowhere") as e:
            child.result()
    finally:
        child.close()
    assert "\n" not in str(e.value) and "Traceback" not in str(e.value)
    assert not (tmp_path / "m.pt").exists()
    for target in ("nonsense", "os:system", "lsi_tools.torch.train:NOPE"):  # only functions of lsi_tools run
        bad = Child(target)
        try:
            with pytest.raises(LsiError, match="unknown job"):
                bad.result()
        finally:
            bad.close()


def test_a_child_whose_caller_goes_away_stops_and_leaves_nothing(tmp_path):
    # Many epochs so the job is still running when its input closes; the model is never written, and no
    # temporary or lock is left in its folder.
    root = image_dataset(tmp_path / "ds", labels_every_fifth(40), h=40, w=40, spacing=0.2)
    cfg = TrainConfig(**{**SMALL, "epochs": 100_000, "patience": None})
    train_regressor(root, "s", TrainConfig(**SMALL), backbone=ColourBackbone)  # caches the features
    out = tmp_path / "models"
    out.mkdir()
    child = Child(TRAIN, root=str(root), split_name="s", cfg=cfg.to_dict(), path=str(out / "m.pt"),
                  overwrite=False)
    time.sleep(4)                 # imports done, training under way
    assert child.proc.poll() is None
    t = time.perf_counter()
    child.close()                 # what the caller's exit (or kill) does: the child's input closes
    assert time.perf_counter() - t < 10 and child.proc.returncode is not None
    assert list(out.iterdir()) == []


def test_the_refit_child_stops_when_the_selection_goes_away():
    # The refit usually runs behind, with verdicts queued: when its caller goes away it must stop at once,
    # not train through the queue first (500 queued epochs of the real head would take about a minute).
    import numpy as np

    cfg = TrainConfig(epochs=1000)
    n = 64
    child = Child("lsi_tools.torch.fit:refit_beside", feats=np.zeros((n, 2, 1280), np.float32),
                  q=np.tile([1.0, 0, 0, 0], (n, 1)), t=np.zeros((n, 3)),
                  stats={"t_mean": [0.0, 0.0, 0.0], "scale": 1.0}, cfg=cfg.to_dict())
    for epoch in range(500):
        child.send((epoch, epoch == 0, False))
    time.sleep(5)                  # imports done, training under way
    t = time.perf_counter()
    child.close()                  # the selection run "dies": the child's input closes
    assert child.proc.returncode == 1, "it had to be killed: it kept training through the queued verdicts"
    assert time.perf_counter() - t < 10
    with pytest.raises(LsiError, match="exit code 1"):
        child.result()


def test_the_child_imports_this_lsi_tools_not_one_in_the_current_folder(tmp_path, monkeypatch):
    fake = tmp_path / "lsi_tools"
    fake.mkdir()
    (fake / "__init__.py").write_text("raise ImportError('the wrong lsi_tools')\n")
    monkeypatch.chdir(tmp_path)
    child = Child(TRAIN, "training", root=str(tmp_path / "nowhere"), split_name="s",
                  cfg=TrainConfig(**SMALL).to_dict(), path=str(tmp_path / "m.pt"), overwrite=False)
    try:
        with pytest.raises(LsiError, match="nowhere") as e:   # the real one ran and refused the folder
            child.result()
    finally:
        child.close()
    assert "wrong lsi_tools" not in str(e.value)


def test_a_dead_refit_child_is_reported_at_the_next_epoch():
    import numpy as np

    from lsi_tools.torch.fit import RefitBeside

    n = 16
    beside = RefitBeside(np.zeros((n, 2, 1280), np.float32), np.tile([1.0, 0, 0, 0], (n, 1)), np.zeros((n, 3)),
                         {"t_mean": [0.0, 0.0, 0.0], "scale": 1.0}, TrainConfig(epochs=1000))
    try:
        beside.verdict(0, True, False)
        beside.child.proc.kill()      # killed from outside (or by the kernel for memory)
        beside.child.proc.wait()
        with pytest.raises(LsiError, match="refit in a second process failed: it ended with exit code -9"):
            beside.verdict(1, False, False)
    finally:
        beside.close()
