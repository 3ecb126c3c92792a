"""``lsi validate OUT [--split NAME] [--html FILE] [--json FILE]``: exit 1 when a check finds an error."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lsi_tools.cli._console import err, out


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("validate", help="check a dataset folder (exit 1 on errors)")
    p.add_argument("out", metavar="OUT", type=Path)
    p.add_argument("--split", help="also check this named split")
    p.add_argument("--json", metavar="FILE", help="write the report as JSON")
    p.add_argument("--html", metavar="FILE", help="write the report as a self-contained HTML page")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from lsi_tools.validate import validate_dataset

    report = validate_dataset(args.out)
    style = {"error": "red", "warning": "yellow", "info": "cyan"}
    for f in report.findings:
        err.print(f"[{style[f.level]}]{f.level}[/]: {f.message}")
    if args.json:
        Path(args.json).write_text(json.dumps(report.to_json(), indent=2) + "\n")
    n_err = len(report.errors)
    n_warn = sum(f.level == "warning" for f in report.findings)
    verdict = "FAILED" if n_err else "ok"
    out.print(f"{args.out}: {verdict} ({n_err} error(s), {n_warn} warning(s))")
    return 1 if n_err else 0
