"""``lsi train OUT --split NAME`` and ``lsi evaluate OUT --split NAME --model M``: the reference regressor.

Both need the [torch] extra; torch is imported only when one of them runs.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import tempfile
from pathlib import Path

from lsi_tools.cli._console import out, progress, say
from lsi_tools.core.values import float_in, fraction, int_in, path_arg, safe_name


def learning_rate_arg(text: str) -> float:
    """--lr: a finite number in (0, 10]; Adam with a rate past 10 only diverges, and 0 never moves."""
    v = float_in(0.0, 10.0)(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0 and at most 10, got {text!r}")
    return v


def region_arg(text: str) -> float:
    v = float_in(0.0, 1e9)(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0 and at most 1e9 (metres), got {text!r}")
    return v


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train the reference pose regressor on a split's training images",
                       description="Frozen EfficientNet-Lite0 features (cached in OUT/cache/features), then a "
                       "PoseLSTM-style head (or the PoseNet-style linear ablation) trained with Adam; the epoch "
                       "is chosen on a validation part carved from the TRAINING split by location.")
    p.add_argument("out", metavar="OUT", type=Path, help="dataset folder")
    p.add_argument("--split", required=True, type=safe_name, help="split name (splits/NAME.parquet)")
    p.add_argument("--model", type=path_arg, default=None, help="model file (default OUT/models/SPLIT-HEAD.pt)")
    p.add_argument("--head", choices=["lstm", "linear"], default="lstm")
    p.add_argument("--epochs", type=int_in(1, 100_000), default=100,
                   help="most epochs of the selection run (default 100; --patience stops it earlier)")
    p.add_argument("--batch-size", type=int_in(1, 65_536), default=32)
    p.add_argument("--lr", type=learning_rate_arg, default=3e-3, help="peak learning rate, in (0, 10] (default 3e-3)")
    p.add_argument("--schedule", choices=["cosine", "constant"], default="cosine",
                   help="learning rate over the epochs: a half cosine from --lr to 0 (default), or constant")
    p.add_argument("--beta", type=float_in(0.0, 1e6), default=0.3,
                   help="quaternion weight in the loss, positions in spreads of the training centres (default 0.3)")
    p.add_argument("--views", type=int_in(1, 64), default=4, help="cached crops per training image (default 4)")
    p.add_argument("--val-fraction", type=fraction, default=0.15, help="share of training locations to validate on")
    p.add_argument("--val-min-gap", type=float_in(0.0, 1e9), default=None,
                   help="metres between fit and validation locations (default: the split's --min-gap)")
    p.add_argument("--val-region-size", type=region_arg, default=None,
                   help="size (m) of the validation regions (default: the split's region size)")
    p.add_argument("--val-mode", choices=["auto", "random", "spatial"], default="auto",
                   help="how validation is carved from train: auto = spatial for a spatial split, random by "
                   "location otherwise")
    p.add_argument("--patience", type=int_in(0, 100_000), default=15,
                   help="stop after this many epochs without a better validation score (0: run every epoch)")
    p.add_argument("--no-refit", action="store_true",
                   help="keep the selected model instead of training again on all training images")
    p.add_argument("--seed", type=int_in(0, 2**32 - 1), default=0)
    p.add_argument("--workers", type=int_in(0, 256), default=0, help="image-decoding workers for feature extraction")
    p.add_argument("--overwrite", action="store_true", help="replace an existing model file")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=run_train)

    e = sub.add_parser("evaluate", help="test a trained regressor beside retrieval, structure (SIFT), oracle and "
                       "mean-pose baselines, on the split and a leaky control",
                       description="Evaluates every method on the split's test images and, unless --no-control, on "
                       "a control split of the same dataset (random by location, same test share; made as "
                       "splits/SPLIT-control.parquet and trained with the model's settings if missing), then writes "
                       "a metrics JSON with one interpretation line; with --report, adds the verdict section "
                       "(tables, error curves, half-turn cases) to the validation report.")
    e.add_argument("out", metavar="OUT", type=Path, help="dataset folder")
    e.add_argument("--split", required=True, type=safe_name)
    e.add_argument("--model", required=True, type=path_arg, help="model file written by 'lsi train'")
    e.add_argument("--methods", type=method_list, default=None,
                   help="comma-separated subset of regressor,retrieval,sift,oracle,mean (default: all; sift "
                   "needs the [colmap] extra)")
    e.add_argument("--intrinsics", type=path_arg, default=None, metavar="RIG",
                   help="for sift on a dataset without intrinsics (NavVis Indoor publishes none): a rig file as "
                   "'lsi convert rig --rig' reads it, whose camera ids are the dataset's")
    e.add_argument("--control", type=safe_name, default=None, help="control split name (default SPLIT-control)")
    e.add_argument("--control-model", type=path_arg, default=None,
                   help="model trained on the control split (default beside --model; trained when missing)")
    e.add_argument("--no-control", action="store_true", help="evaluate the split alone")
    e.add_argument("--json", type=path_arg, default=None, help="metrics file (default: next to the model)")
    e.add_argument("--report", type=path_arg, default=None, metavar="JSON",
                   help="validation report JSON (from 'lsi validate --json') to add the section to")
    e.add_argument("--html", type=path_arg, default=None, help="with --report: the HTML page to re-render")
    e.add_argument("--control-report", type=path_arg, default=None, metavar="JSON",
                   help="the control split's validation report JSON, to add the same section to")
    e.add_argument("--control-html", type=path_arg, default=None, help="with --control-report: its HTML page")
    e.add_argument("--workers", type=int_in(0, 256), default=0)
    e.add_argument("--overwrite", action="store_true", help="replace an existing metrics file (and control model)")
    e.add_argument("-q", "--quiet", action="store_true")
    e.set_defaults(func=run_evaluate)


def run_train(args: argparse.Namespace) -> int:
    from lsi_tools.core.errors import OutputExistsError
    from lsi_tools.torch.model import ModelConfig
    from lsi_tools.torch.train import TrainConfig, save_model, train_regressor

    path = args.model or args.out / "models" / f"{args.split}-{args.head}.pt"
    if path.exists() and not args.overwrite:
        raise OutputExistsError(path)
    _writable_file(path)
    _writable_folder(args.out / "cache" / "features")  # the features are cached before training starts
    cfg = TrainConfig(model=ModelConfig(head=args.head), epochs=args.epochs, batch_size=args.batch_size,
                      lr=args.lr, beta=args.beta, views=args.views, val_fraction=args.val_fraction,
                      val_min_gap=args.val_min_gap, val_region_size=args.val_region_size, seed=args.seed,
                      workers=args.workers, val_mode=args.val_mode, refit=not args.no_refit, schedule=args.schedule,
                      patience=args.patience or None)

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
                  + f"; best epoch {m['best_epoch'] + 1} of {len(m['history'])} run (best_epoch {m['best_epoch']} "
                  f"in the JSON, counted from 0): median {m['val']['median_position_m']:.3f} m / "
                  f"{m['val']['median_rotation_deg']:.2f} deg")
        if m.get("refit_epochs"):
            out.print(f"  trained again on all {m['n_refit']} training images for {m['refit_epochs']} epochs")
        s = m["seconds"]
        out.print(f"  features {s['features']:.1f} s, training {s['training']:.1f} s, refit {s['refit']:.1f} s")
    return 0


def method_list(text: str) -> tuple[str, ...]:
    """--methods: names from METHODS, comma-separated (regressor always runs)."""
    names = tuple(dict.fromkeys(n.strip().lower() for n in text.split(",") if n.strip()))
    known = ("regressor", "retrieval", "sift", "oracle", "mean")
    bad = [n for n in names if n not in known]
    if not names or bad:
        raise argparse.ArgumentTypeError(f"expected some of {','.join(known)}, found {text!r}")
    return names


def _writable_file(path: Path) -> None:
    """Refuse, before any work, a file target that cannot be written: a folder, under a file, read-only."""
    from lsi_tools.core.errors import LsiError

    if path.is_dir():
        raise LsiError(f"{path}: is a folder; expected a file to write")
    _writable_folder(path.parent, path)


def _writable_folder(folder: Path, target: Path | None = None) -> None:
    """Refuse, before any work, a folder that cannot be made or written: its nearest existing ancestor must be
    a folder in which a file can be created (a nameless temporary file is opened there: permission bits
    say nothing for root, and nothing about a read-only mount)."""
    from lsi_tools.core.errors import LsiError

    target = target or folder
    parent = next((p for p in [folder, *folder.parents] if p.exists() or p.is_symlink()), Path("."))
    if not parent.is_dir():
        raise LsiError(f"{target}: cannot be written: {parent} is a file, not a folder")
    try:
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as e:
        raise LsiError(f"{target}: cannot be written: {parent} is not writable ({e.strerror or e})") from None


def _check_reports(args: argparse.Namespace) -> None:
    """The reports to add to must be readable lsi reports of the right split, checked before any work."""
    from lsi_tools.core.errors import LsiError
    from lsi_tools.validate.report import read_report

    control = args.control or f"{args.split}-control"
    for path, split in ((args.report, args.split), (args.control_report, control)):
        if path is None:
            continue
        doc = read_report(path)
        if doc.get("split") not in (None, split):
            raise LsiError(f"{path}: a report of split {doc.get('split')!r}, not of {split!r}; adding the verdict "
                           "of another split to it would mislabel it")
        _writable_file(path)


def _has_intrinsics(root: Path) -> bool:
    """Whether any frame of the dataset has a camera model (only that column is read)."""
    from lsi_tools.core.errors import LsiError
    from lsi_tools.core.footer import open_parquet
    from lsi_tools.core.io import FRAMES

    try:
        with open_parquet(root / FRAMES) as pf:  # the checked opener: a hostile footer is refused, not read
            col = pf.read(columns=["camera_model"]).column("camera_model")
    except (LsiError, OSError, KeyError):  # unreadable: the evaluation's own checked read says why, naming it
        return True
    return col.null_count < len(col)


def _rig_intrinsics(path: Path) -> dict[str, tuple[str, int, int, tuple[float, ...]]]:
    """camera id -> (model, width, height, params) of a rig file's cameras that carry intrinsics."""
    from lsi_tools.core.errors import SourceLayoutError
    from lsi_tools.ingest.readers.rigs import read_rig

    rig = read_rig(path)
    out = {c.id: (c.model, c.width, c.height, c.params) for c in rig.cameras
           if c.model and c.width and c.height and c.params}
    if not out:
        raise SourceLayoutError(path, None, "cameras with model, width, height and params", "none")
    return out  # type: ignore[return-value]


def run_evaluate(args: argparse.Namespace) -> int:
    from lsi_tools.core.errors import MissingExtraError, OutputExistsError, UsageError
    from lsi_tools.torch.evaluate import METHODS

    path = args.json or args.model.with_suffix(".eval.json")
    if path.exists() and not args.overwrite:
        raise OutputExistsError(path)
    if not args.no_control and args.control is None:  # the derived name must be one, before anything is loaded
        try:
            safe_name(f"{args.split}-control")
        except argparse.ArgumentTypeError as e:
            raise UsageError(f"--split: its control split's name ('{args.split[:30]}...-control') is not usable "
                             f"({e}); give one with --control, or use --no-control") from None
    _writable_file(path)
    _writable_folder(args.out / "cache" / "features")
    if not args.no_control:
        _writable_folder(args.out / "splits")
        if args.control_model is None:
            _writable_folder(args.model.parent)
        else:
            _writable_file(args.control_model)
    _check_reports(args)
    if args.control_report is not None and args.no_control:
        raise UsageError("--control-report needs the control split (drop --no-control)")
    methods = args.methods or METHODS
    if "sift" in methods and importlib.util.find_spec("pycolmap") is None:
        if args.methods:
            raise MissingExtraError("pycolmap", "colmap")
        methods = tuple(m for m in methods if m != "sift")
        say(args, "structure (sift) skipped: it needs the [colmap] extra (pip install 'lsi-tools[colmap]')")
    intrinsics = _rig_intrinsics(args.intrinsics) if args.intrinsics is not None else None
    if "sift" in methods and not args.methods and intrinsics is None and not _has_intrinsics(args.out):
        methods = tuple(m for m in methods if m != "sift")
        say(args, f"structure (sift) skipped: {args.out} has no camera intrinsics (give a calibration with "
                  "--intrinsics RIG)")
    from lsi_tools.torch.verdict import evaluate_with_control, report_section

    with progress(args, "backbone features") as tick:
        result = evaluate_with_control(args.out, args.split, args.model, control=args.control,
                                       use_control=not args.no_control, control_model=args.control_model,
                                       methods=methods, overwrite=args.overwrite, workers=args.workers,
                                       on_image=tick, on_stage=lambda s: say(args, s), intrinsics=intrinsics)
    from lsi_tools.core.atomic import atomic_file

    with atomic_file(path, overwrite=args.overwrite, lock=True) as tmp:
        tmp.write_text(json.dumps(result, indent=1, allow_nan=False) + "\n")
    if args.report is not None or args.control_report is not None:
        from lsi_tools.validate.report import add_section

        if args.report is not None:
            add_section(args.report, report_section(result), html_path=args.html)
        if args.control_report is not None:
            add_section(args.control_report, report_section(result, result["control"]), html_path=args.control_html)
    if args.quiet:
        return 0
    out.print(f"wrote {path}")
    for metrics in result["splits"].values():
        out.print(f"  [bold]{metrics['split']}[/bold] ({metrics['n_test']} test images)")
        for name, s in metrics["methods"].items():
            share = f", placed {s['n_placed']}/{s['n']}" if s["n_placed"] < s["n"] else ""
            if s["median_position_m"] is not None:
                out.print(f"    {name:<18} median {s['median_position_m']:.3f} m / {s['median_rotation_deg']:.2f} deg"
                          f"{share}")
            else:
                out.print(f"    {name:<18} placed too few images for a median{share}")
    out.print(result["interpretation"]["line"])
    return 0
