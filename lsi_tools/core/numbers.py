"""The one grammar for numbers read from text sources (tables, trajectories, lists, XML element text).

Python's ``float``, ``int`` and ``Decimal`` read far more than any of our formats means: ``'1_000'`` (1000),
full-width or Arabic-Indic digits (``'１２'`` is 12), surrounding Unicode spaces, ``'Infinity'``, ``'nan'``;
``int`` raises past 4300 digits; numpy's ``astype(float)`` follows ``float``; pyarrow reads ``'0x10'`` as an
int64 16 and ``'inf'`` as a float. Every reader applies THIS grammar to the WHOLE token instead, in its fast
and its slow path alike:

- float: ``[+-]? (digits [. digits?] | . digits) ([eE] [+-]? digits)?`` with ASCII digits only, and the
  value must be finite (``1e400`` overflows: refused; ``inf``/``nan`` are not numbers here), except in text
  table columns (``to_float(tok, finite=False)``): there ``nan``, ``inf``, ``infinity`` (ASCII, any case,
  signed) read as what they spell, so the reader refuses them by meaning ("a finite position") at the line;
- int: ``[+-]? digits`` (ASCII), within int64 (at most 19 digits are converted: no digit-limit traceback);
- decimal seconds: the float grammar, read EXACTLY (scientific notation included, never cut) to integer
  nanoseconds, rounding half away from zero at the nanosecond, within int64.

Tokens are matched as given: callers strip the separators their format allows (ASCII blanks) first.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

FLOAT = r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
INT = r"[+-]?[0-9]+"
_FLOAT_RE = re.compile(FLOAT)
_FLOAT_B = re.compile(FLOAT.encode())
_INT_RE = re.compile(INT)
_BLANKED_B = re.compile(rb"[ \t\r\n]*" + FLOAT.encode() + rb"[ \t\r\n]*")
_WORDS = ("inf", "infinity", "nan")
INT64 = (-(1 << 63), (1 << 63) - 1)
NS_PER_S = 1_000_000_000
MAX_WHOLE_S = 9_223_372_035  # whole seconds whose nanoseconds (plus a fraction) surely fit int64


def is_float(tok: str | bytes) -> bool:
    """Whether ``tok`` is a number of the float grammar (finite or not: '1e400' matches, 'inf' does not)."""
    if isinstance(tok, bytes):
        return _FLOAT_B.fullmatch(tok) is not None
    return _FLOAT_RE.fullmatch(tok) is not None


def non_finite_word(tok: str) -> bool:
    """Whether ``tok`` is one of the words other readers take for infinity or NaN (for a clearer refusal)."""
    return tok.isascii() and tok.lstrip("+-").lower() in _WORDS and len(tok) - len(tok.lstrip("+-")) <= 1


def all_floats(tokens: Sequence[bytes]) -> bool:
    """Whether every token is a float of the grammar, allowing ASCII blanks around it (XML element text); the
    match runs in C per token (one regex over the joined tokens is 30x slower in Python's engine)."""
    return all(map(_BLANKED_B.fullmatch, tokens))


def maybe_extra(text: str | bytes) -> bool:
    """Whether ``text`` may hold a token that Python's (and numpy's) float reads but the grammar refuses, other
    than the inf/nan words (which a finiteness check catches): a '_' or any non-ASCII character. A fast path
    that converts with numpy hands such text to its slow path, which checks every token."""
    return not text.isascii() or ("_" in text if isinstance(text, str) else b"_" in text)


def to_float(tok: str, finite: bool = True) -> float:
    """A finite float of the grammar; ValueError otherwise. ``finite=False`` (text-table columns, whose readers
    refuse NaN and infinity by the column's meaning, at its line) also reads the words 'nan', 'inf' and
    'infinity' (ASCII, any case, signed) and an overflow such as '1e400' as the non-finite values they spell."""
    if _FLOAT_RE.fullmatch(tok) is None:
        if not finite and non_finite_word(tok):
            return float(tok)
        raise ValueError(f"not a number: {tok[:40]!r}")
    v = float(tok)
    if finite and v - v != 0.0:  # inf (nan cannot come out of the grammar)
        raise ValueError(f"not a finite number: {tok[:40]!r}")
    return v


def to_float_or_non_finite(tok: str) -> float:
    return to_float(tok, finite=False)


def to_int(tok: str) -> int:
    """An int64 of the grammar; ValueError when it is not one, OverflowError when it is past int64."""
    if _INT_RE.fullmatch(tok) is None:
        raise ValueError(f"not an integer: {tok[:40]!r}")
    digits = tok.lstrip("+-").lstrip("0")
    if len(digits) > 19:  # past int64 whatever the digits; int() of thousands of them would raise
        raise OverflowError(tok[:40])
    v = -int(digits or "0") if tok.startswith("-") else int(digits or "0")
    if not INT64[0] <= v <= INT64[1]:
        raise OverflowError(tok[:40])
    return v


def to_ns(tok: str) -> int:
    """Decimal seconds of the float grammar -> integer nanoseconds, exactly (no float64 on the way: epoch
    seconds in a float64 keep only ~0.2 us), half away from zero; ValueError / OverflowError (past int64)."""
    from decimal import Decimal

    if _FLOAT_RE.fullmatch(tok) is None:
        raise ValueError(f"not a number of seconds: {tok[:40]!r}")
    sign, digits, exp = Decimal(tok).as_tuple()   # exact: the digits (no leading zeros) and a power of ten
    n = len(digits)
    keep = n + int(exp) + 9                         # digits of the value that lie at or above 1 ns
    if digits == (0,) or keep < 0:                  # zero, or below 0.1 ns: rounds to 0
        return 0
    if keep > 19:                                   # 10**19 ns or more: past int64
        raise OverflowError(tok[:40])
    text = "".join(map(str, digits[:keep]))         # at most 19 digits reach int()
    ns = int(text) * 10 ** max(keep - n, 0) if text else 0
    if keep < n and digits[keep] >= 5:              # half away from zero: only the first dropped digit counts
        ns += 1
    ns = -ns if sign else ns
    if not INT64[0] <= ns <= INT64[1]:
        raise OverflowError(tok[:40])
    return ns
