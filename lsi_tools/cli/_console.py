"""Consoles and progress bars shared by the command modules."""

from __future__ import annotations

import argparse
import sys
from contextlib import contextmanager

from rich.console import Console
from rich.markup import escape

__all__ = ["err", "escape", "out", "progress", "say"]

err = Console(stderr=True, highlight=False, soft_wrap=True)
out = Console(highlight=False, soft_wrap=True)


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
