"""Tiny image datasets for the torch tests, written into tmp_path (imported by test modules)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from frames_factory import minimal_manifest

from lsi_tools.core.io import ImageTransfer, write_dataset, write_split
from lsi_tools.core.schema import build_frames


def smooth_image(h: int, w: int, seed: int = 0) -> np.ndarray:
    """(h, w, 3) uint8 with low-frequency content only, so JPEG and resampling differences stay small."""
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    rng = np.random.default_rng(seed)
    chans = []
    for _ in range(3):
        fx, fy, ph = rng.uniform(0.5, 2.0), rng.uniform(0.5, 2.0), rng.uniform(0, 6.28)
        chans.append(127.5 + 100 * np.sin(2 * np.pi * (fx * xx / w + fy * yy / h) + ph))
    return np.clip(np.stack(chans, -1), 0, 255).astype(np.uint8)


def position_image(x: float, h: int, w: int) -> np.ndarray:
    """An image whose colour encodes the position x (0..10 m): a fake backbone can read it back."""
    img = np.zeros((h, w, 3), np.uint8)
    img[..., 0] = int(round(np.clip(x, 0, 10) * 25))
    img[..., 1] = 255 - img[..., 0]
    img[..., 2] = 128
    return img


def write_rgb(path: Path, rgb: np.ndarray, quality: int = 95) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    params = [cv2.IMWRITE_JPEG_QUALITY, quality] if path.suffix == ".jpg" else []
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params):
        raise OSError(f"could not write {path}")


def image_dataset(tmp: Path, labels: list[str], h: int = 48, w: int = 64, turns: int = 0,
                  spacing: float = 1.0, images: list[np.ndarray] | None = None, ext: str = ".png",
                  intrinsics: bool = True, split_name: str = "s",
                  camera: tuple[str, list[float]] | None = None) -> Path:
    """One camera per location on a line along x (``spacing`` m apart), identity rotation, one image each
    (stored ``h`` x ``w``; by default the position image, lossless PNG); split ``split_name`` = ``labels``.
    ``camera`` = (COLMAP model, params) of every frame (default PINHOLE 50, 52, w/2, h/2)."""
    n = len(labels)
    src = tmp / "src"
    t = np.zeros((n, 3))
    t[:, 0] = np.arange(n) * spacing
    dests, sources = [], []
    for i in range(n):
        img = images[i] if images is not None else position_image(t[i, 0], h, w)
        p = src / f"{i:05d}{ext}"
        write_rgb(p, img)
        sources.append(p)
        dests.append(f"images/{i:05d}{ext}")
    cols = {
        "image_id": [f"s1/{i:05d}" for i in range(n)], "image_path": dests,
        "dataset": ["test"] * n, "scene": ["scene"] * n, "sequence": ["s1"] * n,
        "location_id": [f"s1/{i:05d}" for i in range(n)], "camera_id": ["cam0"] * n,
        "world_from_cam_q": np.tile([1.0, 0, 0, 0], (n, 1)), "world_from_cam_t": t,
        "width": [w] * n, "height": [h] * n, "is_ceiling": np.zeros(n, bool),
        "upright_quarter_turns": [turns] * n,
    }
    if intrinsics:
        model, params = camera if camera is not None else ("PINHOLE", [50.0, 52.0, w / 2, h / 2])
        cols["camera_model"] = [model] * n
        cols["params"] = [list(params)] * n
    root = tmp / "ds"
    write_dataset(root, build_frames(cols), minimal_manifest(), images=ImageTransfer(sources, dests, "copy"))
    write_split(root, split_name, cols["image_id"], labels, {"params": {"mode": "hand", "min_gap_m": 0.0}})
    return root
