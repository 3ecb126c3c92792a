"""``lsi prepare --engine ray``: the same bytes as the local engine, errors as one line naming the image.

One small local Ray (2 CPUs, no dashboard) serves the whole module: it is started by the engine's own
``ray_session`` and shut down at the end; the commands inside find it initialised and use it.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
cv2 = pytest.importorskip("cv2")
ray = pytest.importorskip("ray")

from torch_fakes import image_dataset, smooth_image  # noqa: E402

from lsi_tools.cli import main  # noqa: E402
from lsi_tools.torch.prepare import cache_dir, prepare  # noqa: E402
from lsi_tools.torch.prepare_ray import ray_session  # noqa: E402


@pytest.fixture(scope="module")
def local_ray():
    with ray_session(None, num_cpus=2):
        assert ray.is_initialized()
        yield
    assert not ray.is_initialized()


def tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("undistort", [False, True])
def test_ray_writes_the_bytes_the_local_engine_writes(tmp_path, local_ray, undistort):
    stored = [smooth_image(60, 80, seed=i) for i in range(6)]
    root = image_dataset(tmp_path, ["train"] * 4 + ["test"] * 2, h=60, w=80, turns=1, images=stored, ext=".jpg",
                         camera=("OPENCV_FISHEYE", [70.0, 71.0, 40.0, 30.0, 0.05, -0.01, 0.002, 0.0]))
    local = prepare(root, size=20, workers=2, undistort=undistort)
    expect = tree(local.directory)
    shutil.rmtree(local.directory)
    ticks: list[int] = []
    res = prepare(root, size=20, engine="ray", undistort=undistort, on_done=ticks.append)
    assert (res.directory, res.written, res.skipped, res.total) == (local.directory, 6, 0, 6)
    assert sum(ticks) == 6
    got = tree(res.directory)
    assert len(got) == 6 + 1 + int(undistort)               # images, cache.json[, intrinsics.parquet]
    assert got == expect
    assert prepare(root, size=20, engine="ray", undistort=undistort).written == 0   # resumable as well


def test_cli_ray_bad_image_is_one_line_with_its_path(tmp_path, local_ray, capsys):
    root = image_dataset(tmp_path, ["train", "train", "test"], h=20, w=20)
    (root / "images" / "00001.png").write_bytes(b"not a png")
    assert main(["prepare", str(root), "--size", "10", "--engine", "ray"]) == 1
    err = capsys.readouterr().err
    assert "00001.png" in err and "Traceback" not in err and "Ray" not in err
    assert len(err.strip().splitlines()) == 1
    (root / "images" / "00001.png").unlink()
    assert main(["prepare", str(root), "--size", "10", "--engine", "ray"]) == 1   # a missing file: the same
    assert "00001.png" in capsys.readouterr().err
    cv2.imwrite(str(root / "images" / "00001.png"), np.zeros((20, 20, 3), np.uint8))
    assert main(["prepare", str(root), "--size", "10", "--engine", "ray", "-q"]) == 0
    assert len(list(cache_dir(root, 10).glob("images/*.png"))) == 3
