"""PyTorch side: (1) PoseDataset decoding vs a PIL baseline, (2) the regressor on the synthetic capture.

(1) Throughput of 4592x3448 JPEGs (the TUM-LSI camera size) to normalised 224x224 centre crops, in
    images per second on ONE core (OpenCV and torch limited to one thread): PoseDataset (reduced JPEG
    decoding + antialiased resize + crop) vs the obvious baseline, Pillow's full decode, resize of the
    shorter side to 256, crop and normalise. Both produce the same tensor shape; best of 3 passes each.
(2) `lsi synth` capture (250 locations, 1,500 images of 320x240) -> NavVis conversion -> spatial split
    (--min-gap 1, --region-size 3) -> train the LSTM regressor (features + fit, timed: target < 5 min on
    2 cores) and the linear ablation -> evaluate beside retrieval, pose oracle and mean pose on the test
    images; then the LSTM on a random split as context (retrieval there checks that images carry signal).

Run: .venv/bin/python benchmarks/bench_torch.py [--skip-train] [--images N]
Work files go to benchmarks/_work/ (git-ignored).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np
import torch
from _timing import best_of, ratio, small

WORK = Path(__file__).resolve().parent / "_work" / "torch"
BIG = (4592, 3448)


# JPEG decoding time grows with the entropy-coded size, which reduced decoding cannot skip, so the
# content matters. 'typical': structure at three scales and faint noise, ~2.8 MB at quality 92, about what a
# 16-megapixel indoor photo weighs; 'noisy': heavy per-pixel noise, ~7.3 MB, a worst case.
CONTENT = {"typical": ((90, 30, 6), 1.0), "noisy": ((90, 30, 0), 12.0)}


def photo_like(w: int, h: int, seed: int, content: str) -> np.ndarray:
    """Random structure at 256, 32 and 4 pixel scales plus per-pixel noise (amplitudes from CONTENT)."""
    amps, noise = CONTENT[content]
    rng = np.random.default_rng(seed)
    acc = np.zeros((h, w, 3), np.float32)
    for cell, amp in zip((256, 32, 4), amps, strict=True):
        if amp:
            small = rng.normal(0, 1, (h // cell + 1, w // cell + 1, 3)).astype(np.float32)
            acc += amp * cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    acc += rng.normal(0, noise, (h, w, 1)).astype(np.float32)
    return np.clip(acc + 128, 0, 255).astype(np.uint8)


def big_dataset(n: int, content: str) -> Path:
    """A dataset folder of ``n`` 4592x3448 JPEGs, all 'train' in a split named 'bench' (made once)."""
    from lsi_tools.core.io import ImageTransfer, write_dataset, write_split
    from lsi_tools.core.schema import build_frames

    root = WORK / f"big-{content}-{n}"
    if (root / "splits" / "bench.parquet").is_file():
        return root
    src = WORK / f"big-src-{content}"
    src.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(n):
        p = src / f"{i:03d}.jpg"
        if not p.is_file():
            cv2.imwrite(str(p), photo_like(*BIG, seed=i, content=content), [cv2.IMWRITE_JPEG_QUALITY, 92])
        paths.append(p)
    ids = [f"s/{i:03d}" for i in range(n)]
    frames = build_frames({
        "image_id": ids, "image_path": [f"images/{i:03d}.jpg" for i in range(n)], "dataset": ["bench"] * n,
        "scene": ["bench"] * n, "sequence": ["s"] * n, "location_id": ids, "camera_id": ["cam0"] * n,
        "world_from_cam_q": np.tile([1.0, 0, 0, 0], (n, 1)), "world_from_cam_t": np.arange(3 * n).reshape(n, 3),
        "width": [BIG[0]] * n, "height": [BIG[1]] * n, "is_ceiling": np.zeros(n, bool)})
    manifest = {"name": "bench", "source": {"format": "bench"}, "licence": "CC0", "world_frame": {"name": "w"}}
    write_dataset(root, frames, manifest, overwrite=True,
                  images=ImageTransfer(paths, [f"images/{i:03d}.jpg" for i in range(n)], "link"))
    write_split(root, "bench", ids, ["train"] * n, {"params": {"mode": "bench"}}, overwrite=True)
    return root


def pil_baseline(paths: list[Path]) -> torch.Tensor:
    """Full decode with Pillow, shorter side to 256 (bilinear), centre 224 crop, ImageNet normalisation."""
    from PIL import Image

    from lsi_tools.torch.decode import resized_shape
    from lsi_tools.torch.transforms import CenterCrop, Normalize

    out = None
    for p in paths:
        with Image.open(p) as im:
            im = im.convert("RGB")
            h, w = resized_shape(im.height, im.width, 256)
            arr = np.asarray(im.resize((w, h), Image.BILINEAR))
        x = torch.from_numpy(arr.copy()).permute(2, 0, 1).float().div_(255)
        out = Normalize()(CenterCrop(224)(x))
    return out


def dataset_pass(ds) -> torch.Tensor:  # type: ignore[no-untyped-def]
    out = None
    for i in range(len(ds)):
        out, _ = ds[i]
    return out


def bench_decoding(n: int, content: str) -> dict:
    from lsi_tools.torch import PoseDataset, posenet_test

    root = big_dataset(n, content)
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    ds = PoseDataset(root, "bench", "train", posenet_test(), decode_size=256, use_cache=False)
    paths = [root / p for p in ds.image_paths]
    a, b = dataset_pass(ds), pil_baseline(paths)
    assert a.shape == b.shape == (3, 224, 224)
    t_ds, _ = best_of(3, lambda: dataset_pass(ds))
    t_pil, _ = best_of(3, lambda: pil_baseline(paths))
    mb = float(np.mean([p.stat().st_size for p in paths]) / 1e6)
    return {"images": n, "content": content, "mean_file_mb": mb, "image_size": list(BIG),
            "dataset_img_per_s_per_core": n / t_ds,
            "pil_img_per_s_per_core": n / t_pil, "ratio": t_pil / t_ds,
            "mean_abs_diff_vs_pil": float((a - b).abs().mean())}


def synthetic_dataset(locations: int, min_gap: float = 1.0, region_size: float | None = 3.0) -> tuple[Path, str]:
    """Synthetic capture -> NavVis conversion -> spatial split (min gap, region size), each made once.
    Returns the dataset folder and the spatial split's name."""
    from lsi_tools import split as sp
    from lsi_tools.core.io import read_dataset, write_split
    from lsi_tools.ingest.base import run_conversion
    from lsi_tools.ingest.navvis import NavvisIndoor
    from lsi_tools.synth.capture import synthesize

    cap, root = WORK / f"synth-{locations}", WORK / f"synth-{locations}-ds"
    if not (cap / "geo-reference.xml").is_file():
        synthesize(cap, locations=locations, overwrite=True)
    if not (root / "frames.parquet").is_file():
        run_conversion(NavvisIndoor(src=cap), root, images="link", overwrite=True)
    frames = read_dataset(root).frames
    spatial = f"spatial-gap{min_gap:g}-region{region_size if region_size is not None else 'default'}"
    if not (root / "splits" / f"{spatial}.parquet").is_file():
        res = sp.spatial_split(frames, 0.2, min_gap, 0, region_size=region_size)
        write_split(root, spatial, res.image_ids, res.labels, res.info, overwrite=True, frames=frames)
    if not (root / "splits" / "random.parquet").is_file():
        res = sp.random_split(frames, 0.2, 0)  # context only: test locations interleaved with training
        write_split(root, "random", res.image_ids, res.labels, res.info, overwrite=True, frames=frames)
    return root, spatial


def bench_training(root: Path, split: str, cfg: dict, fresh: bool, heads: tuple = ("lstm", "linear")) -> dict:
    """Train each head on ``split`` (features timed too when ``fresh``) and evaluate it beside the baselines."""
    import shutil

    from lsi_tools.torch.evaluate import evaluate
    from lsi_tools.torch.model import ModelConfig
    from lsi_tools.torch.train import TrainConfig, save_model, train_regressor

    if fresh:  # time the feature extraction too, not just a cache hit
        shutil.rmtree(root / "cache" / "features", ignore_errors=True)
    out: dict = {"split": split, "heads": list(heads), "config": cfg}
    model_keys = {"hidden", "dropout"}
    for head in heads:
        mcfg = ModelConfig(head=head, **{k: v for k, v in cfg.items() if k in model_keys})
        tcfg = TrainConfig(model=mcfg, **{k: v for k, v in cfg.items() if k not in model_keys})
        t0 = time.perf_counter()
        res = train_regressor(root, split, tcfg)
        wall = time.perf_counter() - t0
        path = save_model(root / "models" / f"bench-{split}-{head}.pt", res, overwrite=True)
        m = evaluate(root, split, path)
        out[head] = {"train_wall_s": wall, "seconds": res.meta["seconds"], "best_epoch": res.meta["best_epoch"],
                     "n_fit": res.meta["n_fit"], "n_val": res.meta["n_val"], "val": res.meta["val"],
                     "n_train": m["n_train"], "n_test": m["n_test"],
                     "methods": {k: {"n": v["n"], "median_position_m": v["median_position_m"],
                                     "median_rotation_deg": v["median_rotation_deg"],
                                     "within": [w["share"] for w in v["within"]]}
                                 for k, v in m["methods"].items()}}
    lstm = out["lstm"]["methods"]
    out["lstm_over_mean_pose"] = lstm["regressor (lstm)"]["median_position_m"] / lstm["mean pose"]["median_position_m"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--images", type=int, default=8, help="4592x3448 JPEGs in the decoding benchmark")
    ap.add_argument("--locations", type=int, default=250, help="synthetic capture size")
    ap.add_argument("--min-gap", type=float, default=1.0, help="spatial split: metres between train and test")
    ap.add_argument("--region-size", type=float, default=3.0, help="spatial split: test region size (m)")
    ap.add_argument("--epochs", type=int, default=60)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--hidden", type=int, default=128, help="hidden size of each LSTM")
    ap.add_argument("--dropout", type=float, default=0.5)
    ap.add_argument("--views", type=int, default=4)
    ap.add_argument("--skip-train", action="store_true")
    ap.add_argument("--skip-decode", action="store_true")
    ap.add_argument("--cached-features", action="store_true", help="reuse cached features (time the fit only)")
    args = ap.parse_args()
    if small():  # one image per content, no training (features and fit take minutes at any size; the
        # regressor's own tests run them): the decoding comparison and its ratio line, in seconds
        args.images, args.skip_train = 1, True
    res: dict = {}
    if not args.skip_decode:
        res["decoding"] = []
        for content in CONTENT:
            d = bench_decoding(args.images, content)
            res["decoding"].append(d)
            print(f"decoding {d['images']} x {BIG[0]}x{BIG[1]} JPEG ({content}, {d['mean_file_mb']:.1f} MB) -> 224 "
                  f"crop, one core: {d['ratio']:.1f}x; PoseDataset {d['dataset_img_per_s_per_core']:.2f} img/s, "
                  f"PIL full decode {d['pil_img_per_s_per_core']:.2f} img/s (mean |diff| "
                  f"{d['mean_abs_diff_vs_pil']:.3f} in normalised units)")
            ratio(f"PIL full decode / PoseDataset ({content})", d["ratio"])
    if not args.skip_train:
        torch.set_num_threads(2)
        cv2.setNumThreads(2)
        root, spatial = synthetic_dataset(args.locations, args.min_gap, args.region_size)
        cfg = {"epochs": args.epochs, "lr": args.lr, "views": args.views, "hidden": args.hidden,
               "dropout": args.dropout}
        res["training"] = bench_training(root, spatial, cfg, fresh=not args.cached_features)
        res["training_random_split"] = bench_training(root, "random", cfg, fresh=False, heads=("lstm",))
        for t in (res["training"], res["training_random_split"]):
            report_training(t)
    WORK.mkdir(parents=True, exist_ok=True)
    (WORK / "results.json").write_text(json.dumps(res, indent=2) + "\n")


def report_training(t: dict) -> None:
    print(f"split {t['split']!r}:")
    for head in t["heads"]:
        h = t[head]
        print(f"{head}: train {h['train_wall_s']:.1f} s (features {h['seconds']['features']:.1f} s, fit "
              f"{h['seconds']['training']:.1f} s), best epoch {h['best_epoch']}, fit/val {h['n_fit']}/{h['n_val']} "
              f"(validation median {h['val']['median_position_m']:.2f} m), train/test {h['n_train']}/{h['n_test']}")
        for k, v in h["methods"].items():
            print(f"  {k:<18} n={v['n']:<4} median {v['median_position_m']:.3f} m / "
                  f"{v['median_rotation_deg']:.2f} deg  within {v['within']}")
    print(f"LSTM median position / mean-pose median position = {t['lstm_over_mean_pose']:.3f}")


if __name__ == "__main__":
    main()
