"""YAML and JSON documents that remember where each value came from, so errors can name the line.

``load_lined`` returns plain dicts and lists carrying ``.line`` (and per key / item ``.lines``);
``get_field`` and ``get_numbers`` fetch typed values or raise a ``SourceLayoutError`` at that line.

The YAML read is deliberately smaller than YAML 1.1 (what PyYAML's loaders implement), so that a file means
what it says and a hostile one is refused before it costs anything. Documents are built here from the parser's
event stream (libyaml's when present), without recursion, and refused at their line when they hold:

- an anchor ``&a``, an alias ``*a`` or a merge key ``<<`` (an alias bomb of a few hundred bytes expands to
  gigabytes; a rig file has no use for them), or an explicit tag (``!!str``, ``!!python/...``);
- a key twice in one mapping (YAML loaders keep the last silently): refused at the second;
- containers nested deeper than limit ``depth`` (core.limits), counted as the events arrive, so a 100 000-deep
  document stops at level 65; more values than limit ``yaml_nodes`` (a 100 000-camera rig stops there, before
  it is built); more than one document; a file over limit ``yaml_bytes`` (checked by stat);
- a byte that is not UTF-8, or a byte order mark anywhere but at the very start (the YAML and JSON specs allow
  one there, and there only: it is skipped).

Plain (unquoted) scalars are read by one rule, YAML 1.2's core schema without its surprises:

- ``null`` ``Null`` ``NULL`` ``~`` and nothing: None; ``true`` ``True`` ``TRUE`` / ``false`` ``False`` ``FALSE``: bool;
- a decimal integer without leading zeros (``-12``, ``+3``, ``0``): int; a decimal with a point and/or an
  exponent (``1.5``, ``.5``, ``5.``, ``1e-3``, ``2.5E+4``): float; ``.inf``, ``-.inf``, ``.nan`` (any of YAML's
  three spellings): float, and refused where a number is read (a number must be finite);
- a number of more than MAX_NUMBER_CHARS characters is refused (a 100 000-digit integer is no calibration);
- everything else is a string, exactly as written. So YAML 1.1's sexagesimal ``5:20`` (320 there), octal
  ``010`` / ``0o10`` (8), hex ``0x1F``, ``1_000``, ``yes/no/on/off`` (booleans there), timestamps
  ``2001-12-14`` (dates there) and ``=`` are strings here, and refused where a number or a bool is expected,
  with the text as found. Quote a value to make it a string; quoted and block scalars are always strings.

JSON files are first read by ``json`` (their syntax is JSON's; ``NaN`` / ``Infinity`` are refused), then the
same text by the event builder above for the lines (JSON is YAML); duplicate keys, depth and long numbers are
refused the same way. Tabs between JSON tokens become spaces for the YAML pass (same lines).
"""

from __future__ import annotations

import contextlib
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.core.limits import check_file_size, limit, refusal

MAX_NUMBER_CHARS = 400  # far above any float64 written out in full (about 25 characters)
BOM = "\ufeff"
_INT = re.compile(r"[-+]?(?:0|[1-9][0-9]*)")
_FLOAT = re.compile(r"[-+]?(?:(?:0|[1-9][0-9]*)(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]+)?")
_WORDS: dict[str, Any] = {
    **dict.fromkeys(("", "~", "null", "Null", "NULL"), None),
    **dict.fromkeys(("true", "True", "TRUE"), True), **dict.fromkeys(("false", "False", "FALSE"), False),
    **{s + inf: float(s + "inf") for s in ("", "+", "-") for inf in (".inf", ".Inf", ".INF")},
    **dict.fromkeys((".nan", ".NaN", ".NAN"), math.nan),
}
_NO_KEY = object()  # a mapping on the stack waiting for its next key


class _Map(dict):  # type: ignore[type-arg]
    line: int = 0
    lines: dict[Any, int]


class _Seq(list):  # type: ignore[type-arg]
    line: int = 0
    lines: list[int]


def plain_scalar(path: Path, line: int, text: str) -> Any:
    """The value of an unquoted YAML scalar under the rule in the module docstring."""
    if text in _WORDS:
        return _WORDS[text]
    if not ("0" <= text[0] <= "9" or text[0] in "+-."):
        return text
    is_int = _INT.fullmatch(text) is not None
    if not is_int and _FLOAT.fullmatch(text) is None:
        return text
    if len(text) > MAX_NUMBER_CHARS:
        raise SourceLayoutError(path, line, f"a number of at most {MAX_NUMBER_CHARS} characters",
                                f"a number of {len(text):,} characters")
    return int(text) if is_int else float(text)


def _parser(text: str) -> Any:
    import yaml

    return getattr(yaml, "CSafeLoader", yaml.SafeLoader)(text)  # only its parser (events) is used


def compose(path: Path, text: str) -> Any:
    """The document in ``text`` built from YAML events with an explicit stack (no recursion), refusing
    anchors, aliases, tags, merge and duplicate keys, more than one document and nesting over limit ``depth``."""
    from yaml import events as ev

    cap, budget = limit("depth"), limit("yaml_nodes")
    parser = _parser(text)
    stack: list[list[Any]] = []  # [container, pending key or _NO_KEY, line of that key]
    root: Any = None
    docs = 0
    try:
        while parser.check_event():
            e = parser.get_event()
            kind = type(e)
            line = e.start_mark.line + 1
            if kind is ev.DocumentStartEvent:
                docs += 1
                if docs > 1:
                    raise SourceLayoutError(path, line, "one YAML document", "a second document ('---')")
                continue
            if kind in (ev.StreamStartEvent, ev.StreamEndEvent, ev.DocumentEndEvent):
                continue
            if kind is ev.AliasEvent:
                raise SourceLayoutError(path, line, "values written out (anchors and aliases are not read)",
                                 f"the alias *{e.anchor}")
            if kind is ev.MappingEndEvent or kind is ev.SequenceEndEvent:
                stack.pop()
                continue
            if e.anchor is not None:
                raise SourceLayoutError(path, line, "values written out (anchors and aliases are not read)",
                                 f"the anchor &{e.anchor}")
            if e.tag is not None:
                raise SourceLayoutError(path, line, "a value without a YAML tag", f"the tag {e.tag}")
            budget -= 1
            if budget < 0:
                raise SourceLayoutError(path, line, f"a document of at most {limit('yaml_nodes'):,} values",
                                 refusal("yaml_nodes", "more"))
            if kind is ev.ScalarEvent:
                value = plain_scalar(path, line, e.value) if e.implicit[0] else e.value
                is_plain = bool(e.implicit[0])
            else:
                if len(stack) >= cap:
                    raise SourceLayoutError(path, line, f"a document nested at most {cap} levels deep",
                                     refusal("depth", "deeper nesting"))
                value = _Map() if kind is ev.MappingStartEvent else _Seq()
                value.line, value.lines = line, ({} if kind is ev.MappingStartEvent else [])
                is_plain = False
            if not stack:
                root = value
            else:
                _attach(path, stack[-1], value, line, kind is ev.ScalarEvent, is_plain)
            if kind is not ev.ScalarEvent:
                stack.append([value, _NO_KEY, 0])
    finally:
        parser.dispose()
    return root


def _attach(path: Path, top: list[Any], value: Any, line: int, scalar: bool, plain: bool) -> None:
    """Put ``value`` into the container on top of the stack: an item of a list, or a key / its value."""
    c = top[0]
    if isinstance(c, _Seq):
        c.append(value)
        c.lines.append(line)
    elif top[1] is _NO_KEY:
        if not scalar:
            raise SourceLayoutError(path, line, "a plain key (a string or a number)", "a mapping or list as a key")
        if plain and value == "<<":
            raise SourceLayoutError(path, line, "values written out (merge keys '<<' are not read)", "the merge key <<")
        if value in c.lines:
            raise SourceLayoutError(path, line, "each key once in a mapping",
                             f"{str(value)[:60]!r} again (first at line {c.lines[value]})")
        c.lines[value] = line
        top[1], top[2] = value, line
    else:
        c[top[1]] = value
        top[1] = _NO_KEY


def _text(path: Path) -> str:
    """The file as text: size checked before reading, UTF-8 strictly, a BOM at the start only (then dropped)."""
    check_file_size(path, "yaml_bytes", "a YAML or JSON file")
    data = Path(path).read_bytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SourceLayoutError(path, data.count(b"\n", 0, e.start) + 1, "UTF-8 text",
                                f"the byte 0x{data[e.start]:02x}") from None
    text = text[1:] if text.startswith(BOM) else text
    if (at := text.find(BOM)) >= 0:
        raise SourceLayoutError(path, text.count("\n", 0, at) + 1, "a byte order mark only at the start of the file",
                                f"U+FEFF at character {at + 1}")
    return text


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


class _DuplicateKey(Exception):
    pass


def _pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out = dict(pairs)
    if len(out) != len(pairs):
        seen: set[str] = set()
        raise _DuplicateKey(next(k for k, _ in pairs if k in seen or seen.add(k)))  # type: ignore[func-returns-value]
    return out


def _read_json(path: Path, text: str) -> Any:
    import yaml

    try:
        return json.loads(text, parse_constant=_no_constant, object_pairs_hook=_pairs)
    except _DuplicateKey as e:
        with contextlib.suppress(yaml.YAMLError):
            compose(path, text.replace("\t", " "))  # refuses it at the line of the second
        raise SourceLayoutError(path, None, "each key once in a mapping", f"{str(e)[:60]!r} again") from None
    except RecursionError:
        raise SourceLayoutError(path, None, f"a document nested at most {limit('depth')} levels deep",
                                refusal("depth", "deeper nesting")) from None
    except json.JSONDecodeError as e:
        raise SourceLayoutError(path, e.lineno, "valid JSON", e.msg) from None
    except ValueError as e:  # NaN / Infinity, or an integer past Python's digit limit
        raise SourceLayoutError(path, None, "valid JSON with finite numbers", str(e)[:80]) from None


def load_lined(path: Path) -> Any:
    """YAML or JSON, with ``.line`` (and per key/item ``.lines``) on every mapping and list."""
    import yaml

    path = Path(path)
    text = _text(path)
    plain_json = None
    if path.suffix.lower() == ".json":
        plain_json = _read_json(path, text)
        text = text.replace("\t", " ")  # JSON allows tabs where YAML does not; lines stay the same
    try:
        doc = compose(path, text)
    except yaml.MarkedYAMLError as e:
        if plain_json is not None:  # valid JSON libyaml cannot read (surrogate-pair escapes): values, no lines
            return _checked_json(path, plain_json)
        mark = e.problem_mark or e.context_mark
        if "nesting depth" in str(e.problem):  # libyaml's own bound (1000), met while it scans ahead of us
            raise SourceLayoutError(path, mark.line + 1 if mark else None, f"a document nested at most "
                                    f"{limit('depth')} levels deep", refusal("depth", "deeper nesting")) from None
        raise SourceLayoutError(path, mark.line + 1 if mark else None, "valid YAML",
                                str(e.problem or e.context)) from None
    except yaml.YAMLError as e:  # ReaderError: a control character (a position, not a mark)
        pos = getattr(e, "position", None)
        raise SourceLayoutError(path, text.count("\n", 0, pos) + 1 if isinstance(pos, int) else None,
                                "valid YAML", str(getattr(e, "reason", e))[:80]) from None
    except RecursionError:  # never expected (the builder does not recurse): still one line, not a traceback
        raise SourceLayoutError(path, None, f"a document nested at most {limit('depth')} levels deep",
                                "nesting too deep to read") from None
    if plain_json is not None and doc != plain_json:
        return _checked_json(path, plain_json)
    return doc


def _checked_json(path: Path, doc: Any) -> Any:
    from lsi_tools.core.limits import check_depth

    check_depth(doc, path)
    return doc
def line_of(obj: Any, key: Any = None) -> int | None:
    if key is not None and hasattr(obj, "lines"):
        try:
            return int(obj.lines[key])
        except (KeyError, IndexError, TypeError):
            pass
    return getattr(obj, "line", None)


def get_field(path: Path, obj: Any, key: str, kind: type | tuple[type, ...], what: str, default: Any = ...) -> Any:
    if not isinstance(obj, dict):
        raise SourceLayoutError(path, line_of(obj), f"a mapping with {key!r}", type(obj).__name__)
    if key not in obj:
        if default is not ...:
            return default
        raise SourceLayoutError(path, line_of(obj), f"{key!r} ({what})", "no such key")
    v = obj[key]
    bool_ok = kind is bool or (isinstance(kind, tuple) and bool in kind)
    if not isinstance(v, kind) or (isinstance(v, bool) and not bool_ok):
        raise SourceLayoutError(path, line_of(obj, key), f"{key!r}: {what}", repr(v)[:60])
    if isinstance(v, float) and not math.isfinite(v):
        raise SourceLayoutError(path, line_of(obj, key), f"{key!r}: a finite number ({what})", repr(v))
    return v


def get_numbers(path: Path, obj: Any, key: str, n: int | None, what: str) -> np.ndarray:
    v = get_field(path, obj, key, list, what)
    if (n is not None and len(v) != n) or not all(isinstance(x, int | float) and not isinstance(x, bool)
                                                  for x in v):
        raise SourceLayoutError(path, line_of(obj, key), f"{key!r}: {what}", repr(v)[:60])
    out = np.asarray(v, dtype=np.float64)
    if not np.isfinite(out).all():
        raise SourceLayoutError(path, line_of(obj, key), f"{key!r}: finite numbers ({what})", repr(v)[:60])
    return out
