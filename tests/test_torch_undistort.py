"""``lsi prepare --undistort``: a grid of straight lines, distorted here with independently written numpy
models, comes back straight (< 0.5 px); the cache records the pinhole intrinsics and PoseDataset hands them out.

Pixel coordinates below are COLMAP's (the centre of pixel (row i, column j) is (j + 0.5, i + 0.5)).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")
cv2 = pytest.importorskip("cv2")

from torch_fakes import image_dataset, smooth_image  # noqa: E402

from lsi_tools.cli import main  # noqa: E402
from lsi_tools.torch import PoseDataset  # noqa: E402
from lsi_tools.torch.decode import load_upright  # noqa: E402
from lsi_tools.torch.prepare import cache_dir, cached_path, prepare  # noqa: E402

W, H, F, CX, CY = 320, 240, 200.0, 160.0, 120.0
LINES_X = np.arange(40.0, 281.0, 40.0)   # vertical lines of the ideal image (x, pixels)
LINES_Y = np.arange(40.0, 201.0, 40.0)   # horizontal lines
SIGMA = 1.5


def ideal_pattern(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bright Gaussian-profile lines at LINES_X / LINES_Y, evaluated exactly at ideal-camera pixel positions."""
    dx = np.min(np.abs(u[..., None] - LINES_X), -1)
    dy = np.min(np.abs(v[..., None] - LINES_Y), -1)
    return 230.0 * np.maximum(np.exp(-dx ** 2 / (2 * SIGMA ** 2)), np.exp(-dy ** 2 / (2 * SIGMA ** 2))) + 10.0


def distort_opencv(x, y, k1, k2, p1, p2, k3=0.0, k4=0.0, k5=0.0, k6=0.0):
    """OpenCV's pinhole model; with k3..k6 the rational one (FULL_OPENCV)."""
    r2 = x * x + y * y
    radial = (1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3) / (1 + k4 * r2 + k5 * r2 ** 2 + k6 * r2 ** 3)
    return x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x), y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y


def undistort_opencv(xd, yd, coeffs):
    """The inverse of distort_opencv by fixed-point iteration (converges for these mild coefficients)."""
    x, y = xd.copy(), yd.copy()
    for _ in range(200):
        fx, fy = distort_opencv(x, y, *coeffs)
        x, y = x - (fx - xd), y - (fy - yd)
    fx, fy = distort_opencv(x, y, *coeffs)
    assert np.abs(fx - xd).max() < 1e-12 and np.abs(fy - yd).max() < 1e-12
    return x, y


def theta_d(theta, k):
    t2 = theta * theta
    return theta * (1 + k[0] * t2 + k[1] * t2 ** 2 + k[2] * t2 ** 3 + k[3] * t2 ** 4)


def undistort_fisheye(xd, yd, k):
    """Equidistant model: r_d = theta_d(theta), r = tan(theta); theta found by Newton on theta_d."""
    rd = np.hypot(xd, yd)
    theta = rd.copy()
    for _ in range(50):
        t2 = theta * theta
        deriv = 1 + 3 * k[0] * t2 + 5 * k[1] * t2 ** 2 + 7 * k[2] * t2 ** 3 + 9 * k[3] * t2 ** 4
        theta = theta - (theta_d(theta, k) - rd) / deriv
    assert np.abs(theta_d(theta, k) - rd).max() < 1e-12
    scale = np.where(rd > 0, np.tan(theta) / np.where(rd > 0, rd, 1), 1.0)
    return xd * scale, yd * scale


CAMERAS = {
    "OPENCV": ([F, F, CX, CY, -0.25, 0.06, 0.001, -0.0015],
               lambda x, y: undistort_opencv(x, y, (-0.25, 0.06, 0.001, -0.0015))),
    "OPENCV_FISHEYE": ([F, F, CX, CY, 0.02, -0.01, 0.004, -0.001],
                       lambda x, y: undistort_fisheye(x, y, (0.02, -0.01, 0.004, -0.001))),
    "RADIAL": ([F, CX, CY, -0.2, 0.03], lambda x, y: undistort_opencv(x, y, (-0.2, 0.03, 0.0, 0.0))),
    "SIMPLE_RADIAL": ([F, CX, CY, -0.1], lambda x, y: undistort_opencv(x, y, (-0.1, 0.0, 0.0, 0.0))),
    "FULL_OPENCV": ([F, F, CX, CY, -0.2, 0.04, 0.001, 0.0005, 0.01, 0.05, 0.01, 0.002],
                    lambda x, y: undistort_opencv(x, y, (-0.2, 0.04, 0.001, 0.0005, 0.01, 0.05, 0.01, 0.002))),
}


def distorted_grid(model: str) -> np.ndarray:
    """What a camera of ``model`` records of the ideal grid: each stored pixel shows the ideal point it sees."""
    _, inverse = CAMERAS[model]
    v, u = np.mgrid[0:H, 0:W] + 0.5
    x, y = inverse((u - CX) / F, (v - CY) / F)
    grey = np.clip(np.round(ideal_pattern(F * x + CX, F * y + CY)), 0, 255).astype(np.uint8)
    return np.repeat(grey[..., None], 3, -1)


def line_errors(img: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """|measured - ideal| x positions of the vertical lines (intensity centroid in each row away from the
    horizontal lines), in pixels of ``img``, whose pixels are ``scale`` ideal pixels wide."""
    grey = img[..., 0].astype(float) - 10.0
    errs = []
    for row in range(grey.shape[0]):
        yc = (row + 0.5) * scale
        if np.min(np.abs(LINES_Y - yc)) < 8 * SIGMA:
            continue
        for x_line in LINES_X / scale:
            cols = np.arange(int(x_line - 0.5) - 4, int(x_line - 0.5) + 5)
            wgt = np.clip(grey[row, cols], 0, None)
            found = wgt.sum() > 1.0   # no line within 4 px of where it belongs: an infinite error
            errs.append(abs((wgt * (cols + 0.5)).sum() / wgt.sum() - x_line) if found else np.inf)
    return np.asarray(errs)


@pytest.mark.parametrize("model", list(CAMERAS))
def test_undistort_straightens_a_distorted_grid(tmp_path, model):
    params, _ = CAMERAS[model]
    stored = distorted_grid(model)
    assert np.mean(line_errors(stored) > 2) > 0.3  # the distortion is real: most lines off by pixels
    root = image_dataset(tmp_path, ["train"], h=H, w=W, images=[stored], camera=(model, params))
    res = prepare(root, size=H, workers=1, undistort=True)
    assert res.directory == cache_dir(root, H, undistorted=True) and res.written == 1
    out = cv2.cvtColor(cv2.imread(str(cached_path(root, H, "images/00000.png", True))), cv2.COLOR_BGR2RGB)
    assert out.shape == (H, W, 3)
    assert line_errors(out).max() < 0.2            # the issue asks < 0.5 px; 0.06 measured


def test_undistort_after_reduced_decode_keeps_the_geometry(tmp_path):
    """size = H/2: decoded at 1/2 (intrinsics / 2), undistorted, then cached at 160x120."""
    params, _ = CAMERAS["OPENCV"]
    root = image_dataset(tmp_path, ["train"], h=H, w=W, images=[distorted_grid("OPENCV")], camera=("OPENCV", params))
    prepare(root, size=H // 2, workers=1, undistort=True)
    out = cv2.imread(str(cached_path(root, H // 2, "images/00000.png", True)))
    assert out.shape == (H // 2, W // 2, 3)
    assert line_errors(out, scale=2.0).max() < 0.5


def test_pinhole_table_per_model():
    import pyarrow as pa

    from lsi_tools.torch.prepare import pinhole_table

    frames = pa.table({"image_id": ["a", "b", "c"], "image_path": ["a.png", None, "c.png"],
                       "camera_model": ["SIMPLE_RADIAL", "PINHOLE", "OPENCV_FISHEYE"],
                       "width": [64, 64, 80], "height": [48, 48, 60],
                       "params": [[50.0, 32.0, 24.0, 0.1], [1.0, 2.0, 3.0, 4.0], [70, 71, 40, 30, 0.1, 0, 0, 0]]})
    t = pinhole_table(frames)
    assert t.column("image_id").to_pylist() == ["a", "c"]          # only frames with an image
    assert t.column("params").to_pylist() == [[50.0, 50.0, 32.0, 24.0], [70.0, 71.0, 40.0, 30.0]]
    assert t.column("camera_model").to_pylist() == ["PINHOLE", "PINHOLE"]
    assert t.column("width").to_pylist() == [64, 80]


def test_cache_records_pinhole_intrinsics_and_dataset_hands_them_out(tmp_path):
    params = [61.0, 63.0, 31.0, 25.0, 0.1, -0.02, 0.0, 0.0]   # OPENCV, 64 x 48, one quarter turn
    stored = [smooth_image(48, 64, seed=i) for i in range(2)]
    root = image_dataset(tmp_path, ["train", "test"], images=stored, turns=1, camera=("OPENCV", params))
    prepare(root, size=24, workers=1, undistort=True)
    index = json.loads((cache_dir(root, 24, True) / "cache.json").read_text())
    assert index["undistorted"] is True and index["count"] == 2 and index["intrinsics"] == "intrinsics.parquet"
    ds = PoseDataset(root, "s", "train", decode_size=24, undistorted=True)
    img, target = ds[0]
    assert tuple(img.shape) == (3, 32, 24)                   # upright (portrait), shorter side 24
    assert np.array_equal(target["K"].numpy(), [[61.0, 0, 31.0], [0, 63.0, 25.0], [0, 0, 1]])
    plain = PoseDataset(root, "s", "train", decode_size=24)
    assert np.array_equal(plain.K[0], ds.K[0])              # same numbers: the new camera keeps fx fy cx cy
    with pytest.raises(Exception, match="--undistort"):
        PoseDataset(root, "s", "train", decode_size=32, undistorted=True)   # no such cache


def test_without_undistort_the_files_are_as_before(tmp_path):
    """The default path still writes imencode(load_upright(...)) at PNG level 1 and the old cache.json."""
    stored = [smooth_image(48, 64, seed=3)]
    root = image_dataset(tmp_path, ["train"], images=stored, ext=".jpg", turns=2,
                         camera=("OPENCV", [61.0, 63.0, 31.0, 25.0, 0.1, -0.02, 0.0, 0.0]))
    prepare(root, size=16, workers=1)
    expect = cv2.imencode(".png", cv2.cvtColor(load_upright(root / "images/00000.jpg", 16, 2, (64, 48)),
                                               cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 1])[1]
    assert cached_path(root, 16, "images/00000.jpg").read_bytes() == expect.tobytes()
    assert json.loads((cache_dir(root, 16) / "cache.json").read_text()) == {
        "size": 16, "upright": True, "format": "png", "count": 1,
        "doc": "upright images, shorter side = size; written by lsi prepare"}
    assert not cache_dir(root, 16, True).exists()


def test_cli_refuses_an_unknown_model_before_any_work(tmp_path, capsys):
    root = image_dataset(tmp_path, ["train"], camera=("FOV", [50.0, 50.0, 32.0, 24.0, 0.9]))
    assert main(["prepare", str(root), "--size", "8", "--undistort"]) == 1
    err = capsys.readouterr().err
    assert "FOV" in err and "--undistort" in err and len(err.strip().splitlines()) == 1
    assert not (root / "cache").exists()
