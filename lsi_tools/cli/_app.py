"""The body of the ``lsi`` command: the parser, running a command, and turning how it ended into one line and
an exit code (``lsi_tools.cli.main`` calls ``run`` then ``report``, with the stop signals arranged around them).

Each command lives in its own module here with ``register(sub)`` (adds its argparse sub-parser and sets
``func``); ``COMMAND_MODULES`` is the explicit list, in the order ``lsi --help`` shows them.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import logging
import os
import re
import signal
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from lsi_tools import __version__
from lsi_tools.cli import Terminated
from lsi_tools.cli._console import StreamError, clean, err, escape, stderr, stdout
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
        self.exit(2, f"{self.prog}: error: {clean(message)} (see {self.prog} --help)\n")

    def _print_message(self, message: str, file: Any = None) -> None:
        if message:  # through the safe streams: an argument holding non-UTF-8 bytes is echoed escaped
            (stderr if file is None or file is sys.stderr else stdout).write(message)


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
    """One line on stderr, whatever the message holds (YAML errors carry newlines of their own, a file name
    may hold control characters or bytes that are not UTF-8)."""
    err.print(f"[red]error[/red]: {escape(text)}")


def _destination(args: argparse.Namespace | None) -> str:
    """What the command was writing, for an OS error that names no file (disk full inside a library)."""
    if args is None:
        return ""
    if args.command == "split" and getattr(args, "name", None):
        return f"while writing {Path(args.out) / 'splits' / (args.name + '.parquet')}"
    for name in ("out", "dest", "dir", "json", "html", "model"):
        v = getattr(args, name, None)
        if isinstance(v, (str, Path)) and (name != "out" or args.command == "convert"):  # not `schema --json`
            return f"while writing {v}"
    return ""


def _not_utf8(raw: Sequence[str]) -> None:
    """Refuse an argument holding bytes that are not UTF-8 (Python passes them as surrogate escapes): the
    Parquet library opens paths by their UTF-8 text only, so such a name cannot be read or written."""
    for a in raw:
        try:
            a.encode("utf-8")
        except UnicodeEncodeError:
            raise UsageError(f"argument '{clean(a)}' holds bytes that are not UTF-8; lsi reads and writes "
                             "UTF-8 names only (rename it)") from None


@contextmanager
def _logging(verbose: bool) -> Iterator[None]:
    if not verbose:
        yield
        return
    log = logging.getLogger("lsi_tools")
    handler = logging.StreamHandler(stderr)  # type: ignore[arg-type]
    handler.setFormatter(logging.Formatter("%(message)s"))
    log.addHandler(handler)
    old = log.level
    log.setLevel(logging.INFO)
    try:
        yield
    finally:
        log.removeHandler(handler)
        log.setLevel(old)


def run(argv: Sequence[str] | None, state: dict[str, Any]) -> int:
    """Parse and run one command; its failure propagates (to ``report``). ``state['args']`` holds the parsed
    arguments once there are any."""
    parser = build_parser()
    raw = list(sys.argv[1:] if argv is None else argv)
    _not_utf8(raw)
    commands = [n for a in parser._actions if isinstance(a, argparse._SubParsersAction) for n in a.choices]
    raw = normalise_argv(raw, commands)
    try:
        args = parser.parse_args(raw)
    except SystemExit as e:  # argparse has printed usage (exit 2) or --help / --version (exit 0)
        return int(e.code or 0) if not isinstance(e.code, str) else 2
    state["args"] = args
    # numpy's overflow warnings would be a second stderr line: the checks after them refuse the values
    with _logging(getattr(args, "verbose", False)), np.errstate(all="ignore"):
        require_extras(args)
        check_destinations(args)
        code = int(args.func(args))
    stdout.flush()  # a full disk behind stdout shows here, not at exit
    return code


def _signal_in(e: BaseException | None) -> int:
    """The stop signal an exception carries, directly or in its chain (a library that wraps it)."""
    seen: set[int] = set()
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, KeyboardInterrupt):
            return int(signal.SIGINT)
        if isinstance(e, Terminated):
            return e.signum
        e = e.__cause__ or e.__context__
    return 0


def _abandon_stdout() -> None:
    """Point a stdout that can take no more (closed pipe, full disk) at /dev/null, so the interpreter's own
    flush at exit does not print a second error."""
    with suppress(OSError, ValueError, AttributeError, __import__("io").UnsupportedOperation):
        fd = sys.stdout.fileno()
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, fd)
        os.close(null)


def report(failure: BaseException | None, code: int, state: dict[str, Any], signum: int) -> int:
    """Print how the run ended (at most one line) and return the exit code; re-raises what is not a data,
    usage, system or signal failure (a bug: its traceback is the report)."""
    signum = signum or _signal_in(failure)
    if signum:
        remove_live()
        name = "interrupted" if signum == signal.SIGINT else f"terminated by {signal.Signals(signum).name}"
        _quiet_error(f"{name} (nothing was left half-written)")
        return 128 + signum
    if failure is None:
        return code
    if isinstance(failure, StreamError) and failure.filename == "stdout":
        _abandon_stdout()
        if failure.errno != errno.EPIPE:  # the reader went away (`lsi schema | head`): nothing to say
            _error(f"stdout: {failure.strerror}")
            return 1
        return 128 + signal.SIGPIPE
    if isinstance(failure, ValidationError):
        for p in failure.problems:
            _error(str(p))
        return 1
    if isinstance(failure, UsageError):
        _error(str(failure))
        return 2
    if isinstance(failure, LsiError):
        _error(str(failure))
        return 1
    if isinstance(failure, UnicodeEncodeError) and "surrogate" in str(failure.reason):
        name = clean(str(failure.object)) if isinstance(failure.object, str) else "a name"
        _error(f"{name}: a file or folder name holds bytes that are not UTF-8; lsi reads and writes UTF-8 names "
               "only (rename it; nothing was left half-written)")
        return 1
    if isinstance(failure, OSError):  # permission, disk full, name too long, a folder where a file is expected
        path = failure.filename2 or failure.filename  # a failed rename names its destination second
        where = _TMP.sub(r"/\1", str(path)) if path else _destination(state.get("args"))  # not its temp twin
        _error((f"{where}: " if where else "") + (failure.strerror or str(failure))
               + " (nothing was left half-written)")
        return 1
    raise failure


def _quiet_error(line: str) -> None:
    """The signal's line: stderr may be gone too (a closed terminal sends SIGHUP)."""
    with suppress(OSError):
        err.print(clean(line))
