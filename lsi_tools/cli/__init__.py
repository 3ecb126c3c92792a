"""The ``lsi`` command. This package is the only code that prints, draws progress bars or picks exit codes.

Each command lives in its own module here with ``register(sub)`` (adds its argparse sub-parser and sets
``func``); ``COMMAND_MODULES`` is the explicit list, in the order ``lsi --help`` shows them.

Exit codes: 0 ok, 1 the data or a check failed (one clear line naming file and line), 2 bad usage.
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Sequence

from rich.markup import escape

from lsi_tools import __version__
from lsi_tools.cli._console import err
from lsi_tools.core.errors import LsiError, UsageError, ValidationError

COMMAND_MODULES: tuple[str, ...] = (
    "demo",
    "synth",
    "convert",
    "split",
    "validate",
    "export",
    "prepare",
    "train",
    "schema",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="lsi", description="Visual-localization datasets: convert, split, "
                                     "validate. Exit codes: 0 ok, 1 data or check failed, 2 bad usage.")
    parser.add_argument("--version", action="version", version=f"lsi_tools {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f"lsi_tools.cli.{name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ValidationError as e:
        for p in e.problems:
            err.print(f"[red]error[/red]: {escape(str(p))}")
        return 1
    except UsageError as e:
        err.print(f"[red]error[/red]: {escape(str(e))}")
        return 2
    except LsiError as e:
        err.print(f"[red]error[/red]: {escape(str(e))}")
        return 1
    except KeyboardInterrupt:
        err.print("interrupted")
        return 130
