"""``lsi prepare``: upright, downscaled, resumable image cache, and the Dataset reading it."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
cv2 = pytest.importorskip("cv2")

from torch_fakes import image_dataset, smooth_image  # noqa: E402

from lsi_tools.cli import main  # noqa: E402
from lsi_tools.torch import PoseDataset  # noqa: E402
from lsi_tools.torch.decode import resize_short  # noqa: E402
from lsi_tools.torch.prepare import cache_dir, cached_path, prepare  # noqa: E402


def test_prepare_writes_upright_resized_and_resumes(tmp_path):
    stored = [smooth_image(60, 80, seed=i) for i in range(3)]
    root = image_dataset(tmp_path, ["train", "train", "test"], h=60, w=80, turns=3, images=stored, ext=".png")
    res = prepare(root, size=30, workers=2)
    assert (res.written, res.skipped, res.total) == (3, 0, 3)
    cached = cv2.cvtColor(cv2.imread(str(cached_path(root, 30, "images/00001.png"))), cv2.COLOR_BGR2RGB)
    # Upright first (3 quarter turns: 80 x 60 portrait), then the shorter side (60 -> 30) scaled.
    assert cached.shape == (40, 30, 3)
    expect = resize_short(np.ascontiguousarray(np.rot90(stored[1], 3)), 30)
    assert np.array_equal(cached, expect)                      # PNG: lossless
    assert prepare(root, size=30).written == 0                 # resumable: nothing redone
    cached_path(root, 30, "images/00002.png").unlink()
    assert prepare(root, size=30).written == 1
    assert not list(cache_dir(root, 30).rglob(".*tmp*"))       # no temporary leftovers


def test_dataset_reads_the_cache(tmp_path):
    stored = [smooth_image(60, 80, seed=i) for i in range(2)]
    root = image_dataset(tmp_path, ["train", "test"], h=60, w=80, turns=1, images=stored)
    prepare(root, size=30, workers=1)
    (root / "images" / "00000.png").unlink()                  # only the cache can serve it now
    img, _ = PoseDataset(root, "s", "train", decode_size=30)[0]
    assert tuple(img.shape) == (3, 40, 30)
    raw, _ = PoseDataset(root, "s", "train", decode_size=30, upright=False)[0]
    assert tuple(raw.shape) == (3, 30, 40)                    # turned back to the stored orientation
    with pytest.raises(Exception, match="00000.png"):
        PoseDataset(root, "s", "train", decode_size=30, use_cache=False)[0]


def test_cli_prepare(tmp_path, capsys):
    root = image_dataset(tmp_path, ["train", "test"], h=20, w=20)
    assert main(["prepare", str(root), "--size", "10", "--workers", "2"]) == 0
    assert "wrote 2 image(s)" in capsys.readouterr().out
    assert main(["prepare", str(tmp_path / "nothing")]) == 1
    err = capsys.readouterr().err
    assert "dataset.json" in err and "Traceback" not in err


def test_missing_torch_names_the_extra():
    import subprocess
    import sys

    code = ("import sys; sys.modules['torch'] = None\n"
            "from lsi_tools.core.errors import MissingExtraError\n"
            "try:\n    import lsi_tools.torch\nexcept MissingExtraError as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "lsi-tools[torch]" in out and "'torch'" in out


def test_engine_ray_without_the_extra_stops_before_any_work(tmp_path, capsys, monkeypatch):
    import sys

    from lsi_tools.core.errors import MissingExtraError

    root = image_dataset(tmp_path, ["train", "test"], h=20, w=20)
    monkeypatch.setitem(sys.modules, "ray", None)             # as if the [ray] extra were not installed
    with pytest.raises(MissingExtraError, match=r"pip install 'lsi-tools\[ray\]'"):
        prepare(root, size=10, engine="ray")
    assert main(["prepare", str(root), "--size", "10", "--engine", "ray"]) == 1
    assert "pip install 'lsi-tools[ray]'" in capsys.readouterr().err
    assert not (root / "cache").exists()
    assert main(["prepare", str(root), "--ray-address", "auto"]) == 2   # the address needs --engine ray
    assert "--engine ray" in capsys.readouterr().err
