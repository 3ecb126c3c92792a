"""``lsi validate OUT [--split NAME] [--html FILE] [--json FILE]``: exit 1 when a check finds an error."""

from __future__ import annotations

import argparse
from pathlib import Path

from lsi_tools.cli._console import err, escape, out, progress
from lsi_tools.core.values import path_arg, safe_name


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("validate", help="check a dataset folder and a split's leakage (exit 1 on errors)",
                       description="Integrity checks of a dataset folder; with --split, also the split's checks, "
                       "its leakage (nearest training images, near-duplicates, pose-oracle and mean-pose "
                       "baselines) and a verdict. Exit 1 on errors; warnings do not fail.")
    p.add_argument("out", metavar="OUT", type=Path)
    p.add_argument("--split", metavar="NAME", type=safe_name, help="also check this named split and its leakage")
    p.add_argument("--json", metavar="FILE", type=path_arg, help="write the report as JSON (the source of truth)")
    p.add_argument("--html", metavar="FILE", type=path_arg,
                   help="write the report as one self-contained HTML page with plots (needs matplotlib)")
    p.add_argument("--overwrite", action="store_true", help="replace existing report files")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from lsi_tools.validate import validate_dataset
    from lsi_tools.validate.report import build_document, check_target, write_report

    for path in (args.json, args.html):
        if path is not None:
            check_target(path, args.overwrite)  # before the work, not after it
    with progress(args, f"validating {args.out}") as tick:
        report = validate_dataset(args.out, split=args.split)
        tick()
    style = {"error": "red", "warning": "yellow", "info": "cyan"}
    for f in report.findings:
        if f.level == "error" or not args.quiet:
            err.print(f"[{style[f.level]}]{f.level}[/]: {escape(f.message)}")
    if args.json or args.html:
        doc = build_document(report, figures=args.html is not None or _have_matplotlib())
        write_report(doc, json_path=args.json, html_path=args.html, overwrite=args.overwrite)
    n_err = len(report.errors)
    n_warn = sum(f.level == "warning" for f in report.findings)
    verdict = "FAILED" if n_err else "ok"
    if args.quiet:
        return 1 if n_err else 0
    out.print(f"{escape(str(args.out))}: {verdict} ({n_err} error(s), {n_warn} warning(s))")
    for path in (args.json, args.html):
        if path is not None:
            out.print(f"wrote {escape(str(path))}")
    return 1 if n_err else 0


def _have_matplotlib() -> bool:
    import importlib.util

    return importlib.util.find_spec("matplotlib") is not None
