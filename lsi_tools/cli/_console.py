"""Consoles and progress bars shared by the command modules."""

from __future__ import annotations

import argparse
import re
import sys
from contextlib import contextmanager

from rich.console import Console
from rich.markup import escape as _markup_escape

__all__ = ["StreamError", "clean", "err", "escape", "out", "progress", "say", "stderr", "stdout"]

_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f]")


class StreamError(OSError):
    """Writing to stdout or stderr failed (disk full, a closed pipe): names the stream, not a file."""


class _Stream:
    """``sys.stdout`` / ``sys.stderr`` as looked up at each write (tests redirect them), made safe to print to:
    text the stream cannot encode (a file name holding bytes that are not UTF-8 arrives as surrogates) is
    written with backslash escapes instead of failing, and a failed write raises ``StreamError`` naming the
    stream (an OSError from ``write`` names no file, so the CLI could not tell it from a failed output file)."""

    def __init__(self, name: str) -> None:
        self.name = name

    @property
    def _f(self):  # type: ignore[no-untyped-def]
        return getattr(sys, self.name)

    def write(self, text: str) -> int:
        try:
            try:
                return int(self._f.write(text))
            except UnicodeEncodeError:
                return int(self._f.write(printable(text, getattr(self._f, "encoding", None) or "utf-8")))
        except OSError as e:
            raise StreamError(e.errno, e.strerror, self.name) from None

    def flush(self) -> None:
        try:
            self._f.flush()
        except OSError as e:
            raise StreamError(e.errno, e.strerror, self.name) from None

    def isatty(self) -> bool:
        try:
            return bool(self._f.isatty())
        except (OSError, ValueError):
            return False

    def fileno(self) -> int:
        return int(self._f.fileno())

    @property
    def encoding(self) -> str:
        return getattr(self._f, "encoding", None) or "utf-8"


def printable(text: str, encoding: str = "utf-8") -> str:
    """``text`` as ``encoding`` can carry it: bytes a file name held that are not UTF-8 (Python's surrogate
    escapes) come out as ``\\xff``, other characters the encoding lacks as ``\\u....``."""
    try:
        raw = text.encode("utf-8", "surrogateescape")
    except UnicodeEncodeError:  # lone surrogates that are not escaped bytes
        raw = text.encode("utf-8", "backslashreplace")
    return raw.decode("utf-8", "backslashreplace").encode(encoding, "backslashreplace").decode(encoding)


def clean(text: str) -> str:
    """One printable line: whitespace runs (newlines of a YAML error) become one space, control characters
    (a terminal escape sequence in a file name) are shown as ``\\x1b``, never sent to the terminal."""
    return _CONTROL.sub(lambda m: f"\\x{ord(m.group()):02x}", " ".join(printable(text).split()))


def escape(text: str) -> str:
    """``text`` to put in a rich message: one clean line, its square brackets not read as markup."""
    return _markup_escape(clean(text))


stdout, stderr = _Stream("stdout"), _Stream("stderr")
err = Console(file=stderr, highlight=False, soft_wrap=True)  # type: ignore[arg-type]
out = Console(file=stdout, highlight=False, soft_wrap=True)  # type: ignore[arg-type]


@contextmanager
def progress(args: argparse.Namespace, label: str, total: int | None = None):  # type: ignore[no-untyped-def]
    """A rich progress bar on stderr (count, rate, elapsed and time left; it stays on screen when done), or
    nothing when stderr is not a terminal or --quiet is set. ``total`` None draws a bar without an end.

    Yields ``tick(n=1)``, to call as work gets done.
    """
    if getattr(args, "quiet", False) or not sys.stderr.isatty():
        yield lambda n=1: None
        return
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        ProgressColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )
    from rich.text import Text

    class Rate(ProgressColumn):
        def render(self, task):  # type: ignore[no-untyped-def]
            return Text(f"{task.speed:,.0f}/s" if task.speed else "")

    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), Rate(),
                  TimeElapsedColumn(), TimeRemainingColumn(), console=err, transient=False) as bar:
        task = bar.add_task(label, total=total)
        yield lambda n=1: bar.advance(task, n)
        if total is None:
            bar.update(task, total=bar.tasks[0].completed or 1, completed=bar.tasks[0].completed or 1)


def say(args: argparse.Namespace, msg: str) -> None:
    """A status line on stderr, unless --quiet."""
    if not getattr(args, "quiet", False):
        err.print(msg)
