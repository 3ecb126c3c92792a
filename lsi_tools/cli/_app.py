"""The ``lsi`` command. This package is the only code that prints, draws progress bars or picks exit codes.

Each command lives in its own module here with ``register(sub)`` (adds its argparse sub-parser and sets
``func``); ``COMMAND_MODULES`` is the explicit list, in the order ``lsi --help`` shows them.

Exit codes: 0 ok, 1 the data or a check failed (one clear line naming file and line), 2 bad usage.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import re
import signal
import sys
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import NoReturn

import numpy as np
from rich.markup import escape

from lsi_tools import __version__
from lsi_tools.cli._console import err
from lsi_tools.cli._guard import check_destinations, normalise_argv, require_extras
from lsi_tools.core.atomic import remove_live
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


class _Parser(argparse.ArgumentParser):
    """Bad usage is one line naming the option (argparse's default prints the whole usage block first)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="lsi", description="Visual-localization datasets: convert, split, "
                                     "validate. Exit codes: 0 ok, 1 data or check failed, 2 bad usage.")
    parser.add_argument("--version", action="version", version=f"lsi_tools {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f"lsi_tools.cli.{name}").register(sub)
    for leaf in _leaves(parser):
        _add_common(leaf)
    return parser


def _leaves(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    """The parsers that run a command (those without sub-commands of their own)."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        return [parser]
    return [leaf for s in subs for p in dict.fromkeys(s.choices.values()) for leaf in _leaves(p)]


def _add_common(p: argparse.ArgumentParser) -> None:
    """-q and -v on every command."""
    have = {o for a in p._actions for o in a.option_strings}
    if "-q" not in have:
        p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    p.add_argument("-v", "--verbose", action="store_true", help="log what is read and written (to stderr)")


_TMP = re.compile(r"/\.([^/]+)\.tmp-\d+-[0-9a-f]{8}")


def _error(text: str) -> None:
    """One line on stderr, whatever the message holds (YAML errors carry newlines of their own)."""
    err.print(f"[red]error[/red]: {escape(' '.join(text.split()))}")


def _destination(args: argparse.Namespace) -> str:
    """What the command was writing, for an OS error that names no file (disk full inside a library)."""
    if args.command == "split" and getattr(args, "name", None):
        return f"while writing {Path(args.out) / 'splits' / (args.name + '.parquet')}"
    for name in ("out", "dest", "dir", "json", "html", "model"):
        v = getattr(args, name, None)
        if v is not None and (name != "out" or args.command == "convert"):
            return f"while writing {v}"
    return ""


class Terminated(BaseException):
    """SIGTERM or SIGHUP: unwinds like Ctrl-C, so every temporary file and folder is removed."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _on_signal(signum: int, _frame: object) -> None:
    raise Terminated(signum)


@contextmanager
def _signals_unwind() -> Iterator[None]:
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, _on_signal) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@contextmanager
def _logging(verbose: bool) -> Iterator[None]:
    if not verbose:
        yield
        return
    log = logging.getLogger("lsi_tools")
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    log.addHandler(handler)
    old = log.level
    log.setLevel(logging.INFO)
    try:
        yield
    finally:
        log.removeHandler(handler)
        log.setLevel(old)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    raw = list(sys.argv[1:] if argv is None else argv)
    try:
        commands = [n for a in parser._actions if isinstance(a, argparse._SubParsersAction) for n in a.choices]
        raw = normalise_argv(raw, commands)
    except UsageError as e:
        err.print(f"[red]error[/red]: {escape(str(e))}")
        return 2
    try:
        args = parser.parse_args(raw)
    except SystemExit as e:  # argparse has printed usage (exit 2) or --help / --version (exit 0)
        return int(e.code or 0) if not isinstance(e.code, str) else 2
    try:
        # numpy's overflow warnings would be a second stderr line: the checks after them refuse the values
        with _signals_unwind(), _logging(getattr(args, "verbose", False)), np.errstate(all="ignore"):
            require_extras(args)
            check_destinations(args)
            return int(args.func(args))
    except ValidationError as e:
        for p in e.problems:
            _error(str(p))
        return 1
    except UsageError as e:
        _error(str(e))
        return 2
    except LsiError as e:
        _error(str(e))
        return 1
    except OSError as e:  # permission, disk full, name too long, a folder where a file is expected, ...
        path = e.filename2 or e.filename  # a failed rename names its destination second
        where = _TMP.sub(r"/\1", str(path)) if path else _destination(args)  # the target, not its temp twin
        _error((f"{where}: " if where else "") + (e.strerror or str(e)) + " (nothing was left half-written)")
        return 1
    except KeyboardInterrupt:
        remove_live()
        err.print("interrupted (nothing was left half-written)")
        return 130
    except Terminated as e:
        remove_live()
        err.print(f"terminated by {signal.Signals(e.signum).name} (nothing was left half-written)")
        return 128 + e.signum
