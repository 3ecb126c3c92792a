"""Checked values for options and names: each is an argparse ``type`` (raising ``ArgumentTypeError``, which
argparse turns into exit 2 naming the option) and a plain function the library calls on its own arguments.

``safe_name`` is for anything that becomes a file or folder name (sequence, scene, rig id, split name).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path

from lsi_tools.core import numbers

MAX_NAME_BYTES = 200


def _number(text: str | float, kind: type) -> float:
    """A number from an option: text follows ``core.numbers`` (no '1_0', no other scripts' digits), so an option
    reads the same numbers a source file does."""
    try:
        if isinstance(text, str):
            text = text.strip(" \t")
            v = numbers.to_float(text, finite=False) if kind is float else numbers.to_int(text)
        else:
            v = kind(text)
    except OverflowError:
        raise argparse.ArgumentTypeError(f"expected a number in range, got {text!r}") from None
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return v


def finite_float(text: str | float) -> float:
    return float(_number(text, float))


def positive_float(text: str | float) -> float:
    v = finite_float(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return v


def non_negative_float(text: str | float) -> float:
    v = finite_float(text)
    if not v >= 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return v


def fraction(text: str | float) -> float:
    """Strictly between 0 and 1."""
    v = finite_float(text)
    if not 0 < v < 1:
        raise argparse.ArgumentTypeError(f"expected a number between 0 and 1 (exclusive), got {text!r}")
    return v


def int_in(lo: int, hi: int | None = None) -> Callable[[str | int], int]:
    """An integer type with inclusive bounds (``hi`` None: no upper bound)."""
    def parse(text: str | int) -> int:
        try:
            v = numbers.to_int(text.strip(" \t")) if isinstance(text, str) else int(text)
        except (TypeError, ValueError, OverflowError):
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if v < lo or (hi is not None and v > hi):
            rng = f">= {lo}" if hi is None else f"between {lo} and {hi}"
            raise argparse.ArgumentTypeError(f"expected an integer {rng}, got {text!r}")
        return v
    parse.__name__ = "integer"
    return parse


def safe_name(text: str) -> str:
    """A name that is safe as one path component: not empty, no '/', '\\' or NUL, not '.' or '..', not starting
    with '.', at most 200 bytes."""
    if not isinstance(text, str) or not text.strip():
        raise argparse.ArgumentTypeError("expected a non-empty name")
    if any(c in text for c in "/\\\x00") or text.startswith((".", "-")) or any(ord(c) < 32 for c in text):
        raise argparse.ArgumentTypeError(f"expected a name without '/', '\\', control characters or a leading "
                                         f"'.' or '-', got {text!r}")
    if len(text.encode("utf-8")) > MAX_NAME_BYTES:
        raise argparse.ArgumentTypeError(f"expected a name of at most {MAX_NAME_BYTES} bytes, got "
                                         f"{len(text.encode('utf-8'))}")
    return text


def path_arg(text: str) -> Path:
    """A path to read: not empty (an empty path would silently mean the current folder), no NUL byte."""
    if not isinstance(text, str) or not text.strip():
        raise argparse.ArgumentTypeError("expected a path, got an empty one (it would mean the current folder)")
    return Path(text)


def non_empty(text: str) -> str:
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a non-empty value")
    return text


def float_in(lo: float, hi: float) -> Callable[[str | float], float]:
    """A finite float type with inclusive bounds."""
    def parse(text: str | float) -> float:
        v = finite_float(text)
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"expected a number between {lo:g} and {hi:g}, got {text!r}")
        return v
    parse.__name__ = "number"
    return parse
