"""Train and test the reference pose regressor from Python (the library calls behind `lsi train`/`evaluate`).

    .venv/bin/python examples/train_regressor.py OUT --split spatial [--epochs 60] [--head lstm]

OUT is a dataset folder with images (`lsi convert ...`) and a split (`lsi split ...`). The script also shows
the PoseDataset protocol a custom training loop would use.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from torch.utils.data import DataLoader

from lsi_tools.torch import PoseDataset, posenet_train
from lsi_tools.torch.evaluate import evaluate
from lsi_tools.torch.model import ModelConfig
from lsi_tools.torch.train import TrainConfig, save_model, train_regressor


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--split", required=True)
    ap.add_argument("--epochs", type=int, default=60)
    ap.add_argument("--head", choices=["lstm", "linear"], default="lstm")
    ap.add_argument("--views", type=int, default=4)
    args = ap.parse_args(argv)

    # One batch of the training protocol: random 224 crops of upright images, ImageNet-normalised,
    # with world_from_cam poses (float64) and the pose statistics of the training split.
    train = PoseDataset(args.out, args.split, "train", posenet_train())
    images, target = next(iter(DataLoader(train, batch_size=4, shuffle=True, num_workers=2)))
    print(f"batch {tuple(images.shape)}, centres {tuple(target['t'].shape)}, train mean centre "
          f"{[round(v, 3) for v in train.stats['t_mean']]}")

    cfg = TrainConfig(model=ModelConfig(head=args.head), epochs=args.epochs, views=args.views)
    result = train_regressor(args.out, args.split, cfg)
    path = save_model(args.out / "models" / f"example-{args.split}-{args.head}.pt", result, overwrite=True)
    # The image baselines beside the regressor; add "sift" for the structure-based one (the [colmap] extra).
    metrics = evaluate(args.out, args.split, path, methods=("retrieval", "oracle", "mean"))
    for name, s in metrics["methods"].items():
        print(f"{name:<18} median {s['median_position_m']:.3f} m / {s['median_rotation_deg']:.2f} deg")
    return metrics


if __name__ == "__main__":
    main()
