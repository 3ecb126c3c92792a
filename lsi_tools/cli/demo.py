"""``lsi demo [DIR]``: the whole job end to end on a synthetic capture that needs no download.

synth -> convert (NavVis layout, and the same capture as a rig capture) -> compare with the ground truth
-> official, spatial and control splits -> validate each split with its HTML + JSON report -> train the
reference regressor on the spatial split and evaluate it beside the baselines (retrieval, structure (sift) with
the [colmap] extra, pose oracle, mean pose) and beside the same on the leaky control split, adding the verdict
section to both splits' reports (with the [torch] extra; skipped with a note without it, or with --no-train).
Every stage is the same command a user would type (run through ``lsi_tools.cli.main``), printed before it runs.
"""

from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path

from lsi_tools.cli._console import escape, out
from lsi_tools.cli.synth import add_capture_options
from lsi_tools.core.values import int_in

TRAIN_SPLIT = "spatial-2m"  # the regressor is trained and tested where test is not a copy of train ...
CONTROL = f"{TRAIN_SPLIT}-control"  # ... and on a leaky control (random by location, same test share)
SPLITS = (("official", ["--mode", "official"]), (TRAIN_SPLIT, ["--mode", "spatial", "--min-gap", "2"]),
          (CONTROL, ["--mode", "random", "--test-fraction", "0.2"]))
MIN_LOCATIONS = 8  # the spatial split needs test regions and a gap with training left around them


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="synth -> convert -> split -> validate -> train -> report, from nothing",
                       description="Render a small synthetic TUM-LSI-style capture into DIR, convert it, make "
                       "the official, a spatial and a random control split, validate each with HTML reports, and "
                       "train and evaluate the reference regressor and its baselines on the spatial split and the "
                       "control (with the [torch] extra; the SIFT baseline with the [colmap] extra).")
    p.add_argument("dir", metavar="DIR", type=Path, nargs="?", default=Path("demo"),
                   help="working folder (default: ./demo)")
    add_capture_options(p, min_locations=MIN_LOCATIONS)
    p.add_argument("--overwrite", action="store_true", help="replace results of an earlier demo in DIR")
    p.add_argument("--no-train", action="store_true", help="stop after the reports (no regressor)")
    p.add_argument("--epochs", type=int_in(1, 100_000), default=100,
                   help="most regressor training epochs (default 100; patience stops earlier)")
    p.set_defaults(func=run)


def _step(argv: list[str], quiet: bool = False) -> int:
    from lsi_tools.cli import main

    if quiet:
        return main([*argv, "-q"])
    out.print(f"[bold]$ lsi {escape(' '.join(argv))}[/bold]")
    return main(argv)


def run(args: argparse.Namespace) -> int:
    from lsi_tools.synth.check import compare_to_ground_truth

    quiet = getattr(args, "quiet", False)

    def step(argv: list[str]) -> int:
        return _step(argv, quiet)

    def show(text: str) -> None:
        if not quiet:
            out.print(text)

    d: Path = args.dir
    cap, ds, rig_ds = d / "capture", d / "dataset", d / "dataset-rig"
    ow = ["--overwrite"] if args.overwrite else []
    w, h = args.image_size
    rc = step(["synth", str(cap), "--locations", str(args.locations), "--image-size", f"{w}x{h}",
                "--seed", str(args.seed), *ow])
    rc = rc or step(["convert", "navvis-indoor", str(cap), str(ds), *ow])
    rc = rc or step(["convert", "rig", "--rig", str(cap / "rig.yaml"), "--trajectory", str(cap / "trajectory.txt"),
                      "--images", str(cap / "images.txt"), "--georef", str(cap / "georef.yaml"), str(rig_ds), *ow])
    if rc:
        return rc
    for name, path in (("navvis-indoor", ds), ("rig", rig_ds)):
        c = compare_to_ground_truth(cap, path)
        show(f"  {name} vs ground truth: {c['frames']} frames, largest error "
                  f"{c['max_position_error_m']:.1e} m, {c['max_rotation_error_deg']:.1e} deg")
    reports = []
    for name, mode in SPLITS:
        rc = step(["split", str(ds), "--name", name, *mode, *ow])
        html, js = d / f"report-{name}.html", d / f"report-{name}.json"
        rc = rc or step(["validate", str(ds), "--split", name, "--html", str(html), "--json", str(js), *ow])
        if rc:
            return rc
        reports.append(html)
    if args.no_train:
        show("regressor skipped (--no-train)")
    elif importlib.util.find_spec("torch") is None:
        show("regressor skipped: it needs the [torch] extra (pip install 'lsi-tools[torch]')")
    else:
        model = d / "models" / f"{TRAIN_SPLIT}-lstm.pt"
        rc = step(["train", str(ds), "--split", TRAIN_SPLIT, "--model", str(model), "--epochs", str(args.epochs),
                    *ow])
        rc = rc or step(["evaluate", str(ds), "--split", TRAIN_SPLIT, "--model", str(model), "--control", CONTROL,
                          "--intrinsics", str(cap / "rig.yaml"),
                          "--report", str(d / f"report-{TRAIN_SPLIT}.json"),
                          "--html", str(d / f"report-{TRAIN_SPLIT}.html"),
                          "--control-report", str(d / f"report-{CONTROL}.json"),
                          "--control-html", str(d / f"report-{CONTROL}.html"), *ow])
        if rc:
            return rc
    show(f"demo done in {d}: capture {cap}, dataset {ds}")
    for html in reports:
        show(f"  report: {html.resolve()}")
    return 0
