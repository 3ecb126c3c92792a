"""``lsi train OUT --split NAME`` and ``lsi evaluate OUT --split NAME --model M``: the reference regressor.

Both need the [torch] extra; torch is imported only when one of them runs.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lsi_tools.cli._console import out, progress, say
from lsi_tools.core.values import fraction, int_in, non_negative_float, positive_float, safe_name


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train the reference pose regressor on a split's training images",
                       description="Frozen EfficientNet-Lite0 features (cached in OUT/cache/features), then a "
                       "PoseLSTM-style head (or the PoseNet-style linear ablation) trained with Adam; the epoch "
                       "is chosen on a validation part carved from the TRAINING split by location.")
    p.add_argument("out", metavar="OUT", type=Path, help="dataset folder")
    p.add_argument("--split", required=True, type=safe_name, help="split name (splits/NAME.parquet)")
    p.add_argument("--model", type=Path, default=None, help="model file (default OUT/models/SPLIT-HEAD.pt)")
    p.add_argument("--head", choices=["lstm", "linear"], default="lstm")
    p.add_argument("--epochs", type=int_in(1, 100_000), default=60)
    p.add_argument("--batch-size", type=int_in(1, 65_536), default=32)
    p.add_argument("--lr", type=positive_float, default=1e-3)
    p.add_argument("--beta", type=non_negative_float, default=1.0, help="quaternion weight in the loss (default 1)")
    p.add_argument("--views", type=int_in(1, 64), default=4, help="cached crops per training image (default 4)")
    p.add_argument("--val-fraction", type=fraction, default=0.15, help="share of training locations to validate on")
    p.add_argument("--val-min-gap", type=non_negative_float, default=None,
                   help="metres between fit and validation locations (default: the split's --min-gap)")
    p.add_argument("--val-region-size", type=positive_float, default=None,
                   help="size (m) of the validation regions (default: the split's region size)")
    p.add_argument("--seed", type=int_in(0, 2**32 - 1), default=0)
    p.add_argument("--workers", type=int_in(0, 256), default=0, help="image-decoding workers for feature extraction")
    p.add_argument("--overwrite", action="store_true", help="replace an existing model file")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=run_train)

    e = sub.add_parser("evaluate", help="test a trained regressor beside the retrieval, oracle and mean-pose "
                       "baselines", description="Writes a metrics JSON (medians and threshold shares) and, with "
                       "--report, adds a section to the validation report.")
    e.add_argument("out", metavar="OUT", type=Path, help="dataset folder")
    e.add_argument("--split", required=True, type=safe_name)
    e.add_argument("--model", required=True, type=Path, help="model file written by 'lsi train'")
    e.add_argument("--json", type=Path, default=None, help="metrics file (default: next to the model)")
    e.add_argument("--report", type=Path, default=None, metavar="JSON",
                   help="validation report JSON (from 'lsi validate --json') to add the section to")
    e.add_argument("--html", type=Path, default=None, help="with --report: the HTML page to re-render")
    e.add_argument("--workers", type=int_in(0, 256), default=0)
    e.add_argument("--overwrite", action="store_true", help="replace an existing metrics file")
    e.add_argument("-q", "--quiet", action="store_true")
    e.set_defaults(func=run_evaluate)


def run_train(args: argparse.Namespace) -> int:
    from lsi_tools.core.errors import OutputExistsError
    from lsi_tools.torch.model import ModelConfig
    from lsi_tools.torch.train import TrainConfig, save_model, train_regressor

    path = args.model or args.out / "models" / f"{args.split}-{args.head}.pt"
    if path.exists() and not args.overwrite:
        raise OutputExistsError(path)
    cfg = TrainConfig(model=ModelConfig(head=args.head), epochs=args.epochs, batch_size=args.batch_size,
                      lr=args.lr, beta=args.beta, views=args.views, val_fraction=args.val_fraction,
                      val_min_gap=args.val_min_gap, val_region_size=args.val_region_size, seed=args.seed,
                      workers=args.workers)

    def on_epoch(epoch: int, row: dict) -> None:  # type: ignore[type-arg]
        if not args.quiet and (epoch % 10 == 9 or epoch == cfg.epochs - 1):
            say(args, f"epoch {epoch + 1}/{cfg.epochs}: loss {row['loss']:.4f}, validation median "
                      f"{row['val_median_position_m']:.3f} m / {row['val_median_rotation_deg']:.2f} deg")

    with progress(args, "backbone features") as tick:
        result = train_regressor(args.out, args.split, cfg, on_image=tick, on_epoch=on_epoch)
    save_model(path, result, overwrite=args.overwrite)
    m = result.meta
    if not args.quiet:
        out.print(f"wrote {path}")
        unused = len(m["train_image_ids"]) - m["n_fit"] - m["n_val"]
        out.print(f"  fit {m['n_fit']} / validation {m['n_val']} images"
                  + (f" ({unused} training images in the gap between them, unused)" if unused else "")
                  + f"; best epoch {m['best_epoch'] + 1} of {m['config']['epochs']} (best_epoch {m['best_epoch']} "
                  f"in the JSON, counted from 0): median {m['val']['median_position_m']:.3f} m / "
                  f"{m['val']['median_rotation_deg']:.2f} deg")
        s = m["seconds"]
        out.print(f"  features {s['features']:.1f} s, training {s['training']:.1f} s")
    return 0


def run_evaluate(args: argparse.Namespace) -> int:
    from lsi_tools.core.errors import OutputExistsError
    from lsi_tools.torch.evaluate import evaluate, report_section

    path = args.json or args.model.with_suffix(".eval.json")
    if path.exists() and not args.overwrite:
        raise OutputExistsError(path)
    with progress(args, "backbone features") as tick:
        metrics = evaluate(args.out, args.split, args.model, workers=args.workers, on_image=tick)
    from lsi_tools.core.atomic import atomic_file

    with atomic_file(path, overwrite=args.overwrite, lock=True) as tmp:
        tmp.write_text(json.dumps(metrics, indent=2) + "\n")
    if args.report is not None:
        from lsi_tools.validate.report import add_section

        add_section(args.report, report_section(metrics), html_path=args.html)
    if args.quiet:
        return 0
    out.print(f"wrote {path}")
    for name, s in metrics["methods"].items():
        if s["n"]:
            out.print(f"  {name:<18} median {s['median_position_m']:.3f} m / {s['median_rotation_deg']:.2f} deg "
                      f" ({s['n']} images)")
        else:
            out.print(f"  {name:<18} no test image has a value")
    return 0
