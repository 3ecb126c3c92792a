"""The report document checked against its own format (lsi_tools.validate.report's docstring) before it is
re-rendered or extended: a report JSON is a file anyone can edit, and its page runs in a browser.

``check_document(doc, where)`` and ``check_section(section, where)`` raise one LsiError that names ``where``
(the JSON file) and the JSON path of the first bad value, e.g.
``R.json: sections[2].figures[0].png_base64: expected base64 PNG data, found a string of 12 characters``.
Only what the page shows is constrained beyond JSON; ``data`` and unknown keys are kept as they are, but
every number anywhere must be finite (the report is written back with ``allow_nan=False``).
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from lsi_tools.core.errors import LsiError
from lsi_tools.validate.html_safe import is_blob, is_colour, is_number

VERDICT_LEVELS = ("high", "medium", "low", "unknown")
_NUMBER_TYPES = {int, float}  # exact types, as json.loads makes them (bool is an int subclass: not here)
_NUMBER_OR_NULL = {int, float, type(None)}
_SAFE_CELLS = {str, int, type(None)}  # a float may be NaN: cells with floats are checked one by one
FINDING_LEVELS = ("error", "warning", "info")


MISSING = type("Missing", (), {"__repr__": lambda self: "no value"})()  # a key that is absent, not null


class _Bad(Exception):
    def __init__(self, at: str, expected: str, value: Any) -> None:
        super().__init__(at, expected, value)
        self.at, self.expected, self.value = at, expected, value


def _show(v: Any) -> str:
    """A short, printable description of a bad value (never the whole of a hostile string)."""
    if v is MISSING:
        return "no value"
    if isinstance(v, str):
        return repr(v) if len(v) <= 40 else f"a string of {len(v)} characters starting {v[:24]!r}"
    if v is None or isinstance(v, bool):
        return json.dumps(v)
    if isinstance(v, int | float):
        return repr(v)[:40]
    return "an object" if isinstance(v, dict) else "a list" if isinstance(v, list) else type(v).__name__


def _need(ok: bool, at: str, expected: str, v: Any) -> None:
    if not ok:
        raise _Bad(at, expected, v)


def _str(v: Any, at: str) -> str:
    _need(isinstance(v, str), at, "a string", v)
    return v


def _obj(v: Any, at: str) -> dict[str, Any]:
    _need(isinstance(v, dict), at, "an object", v)
    return v


def _list(v: Any, at: str) -> list[Any]:
    _need(isinstance(v, list), at, "a list", v)
    return v


def _count(v: Any, at: str) -> int:
    _need(isinstance(v, int) and not isinstance(v, bool) and v >= 0, at, "a count (an integer >= 0)", v)
    return v


def _strs(v: Any, at: str) -> None:
    for i, s in enumerate(_list(v, at)):
        _str(s, f"{at}[{i}]")


def _table(t: Any, at: str) -> None:
    _obj(t, at)
    if "title" in t and t["title"] is not None:
        _str(t["title"], f"{at}.title")
    _strs(t.get("columns", MISSING), f"{at}.columns")
    n = len(t["columns"])
    for j, r in enumerate(_list(t.get("rows", MISSING), f"{at}.rows")):
        _need(isinstance(r, list) and len(r) == n, f"{at}.rows[{j}]", f"a list of {n} cells", r)
        if set(map(type, r)) <= _SAFE_CELLS:
            continue
        for k, c in enumerate(r):
            _need(c is None or isinstance(c, str) or is_number(c), f"{at}.rows[{j}][{k}]",
                  "a string, a finite number or null", c)


def _figure(f: Any, at: str) -> None:
    _obj(f, at)
    _str(f.get("title", ""), f"{at}.title")
    b = f.get("png_base64", MISSING)
    _need(is_blob(b, "png"), f"{at}.png_base64", "base64 PNG data", b)


def _strip(s: Any, at: str) -> None:
    _str(_obj(s, at).get("title", MISSING), f"{at}.title")
    for i, it in enumerate(_list(s.get("items", MISSING), f"{at}.items")):
        _str(_obj(it, f"{at}.items[{i}]").get("caption", MISSING), f"{at}.items[{i}].caption")
        b = it.get("jpeg_base64", MISSING)
        _need(is_blob(b, "jpeg"), f"{at}.items[{i}].jpeg_base64", "base64 JPEG data", b)


def _coords(v: Any, at: str, n: int | None, nulls: bool) -> int:
    """A list of finite numbers (or nulls): a 20k-point list is checked at C speed (types, then finiteness
    with numpy), item by item only to name a bad one."""
    what = "a list of finite numbers" + (" or nulls" if nulls else "")
    _need(isinstance(v, list) and (n is None or len(v) == n), at, what + ("" if n is None else f" ({n} long)"), v)
    if set(map(type, v)) <= (_NUMBER_OR_NULL if nulls else _NUMBER_TYPES):
        a = np.array(v, dtype=np.float64)  # None -> NaN: as many NaNs as nulls, and no infinity, is all finite
        if int(np.isnan(a).sum()) == (v.count(None) if nulls else 0) and not np.isinf(a).any():
            return len(v)
    for i, x in enumerate(v):  # numpy scalars (float subclasses) pass here; a bool, a string or NaN does not
        _need(is_number(x) or (nulls and x is None), f"{at}[{i}]", "a finite number" + (" or null" if nulls else ""),
              x)
    return len(v)


def _view3d(v: Any, at: str) -> None:
    _obj(v, at)
    for i, t in enumerate(_list(v.get("traces", MISSING), f"{at}.traces")):
        ta = f"{at}.traces[{i}]"
        _str(_obj(t, ta).get("name", MISSING), f"{ta}.name")
        c = t.get("color", MISSING)
        _need(is_colour(c), f"{ta}.color", "a colour #rgb or #rrggbb", c)
        n = _coords(t.get("x", MISSING), f"{ta}.x", None, False)
        _coords(t.get("y", MISSING), f"{ta}.y", n, False)
        _coords(t.get("z", MISSING), f"{ta}.z", n, False)
    rays = _obj(v.get("rays", MISSING), f"{at}.rays")
    n = _coords(rays.get("x", MISSING), f"{at}.rays.x", None, True)
    _coords(rays.get("y", MISSING), f"{at}.rays.y", n, True)
    _coords(rays.get("z", MISSING), f"{at}.rays.z", n, True)
    sot = v.get("shown_of_total", [0, 0])
    _need(isinstance(sot, list) and len(sot) == 2, f"{at}.shown_of_total", "[shown, total]", sot)
    _count(sot[0], f"{at}.shown_of_total[0]")
    _count(sot[1], f"{at}.shown_of_total[1]")


def _section(s: Any, at: str) -> None:
    _obj(s, at)
    _str(s.get("id", MISSING), f"{at}.id")
    _str(s.get("title", MISSING), f"{at}.title")
    _strs(s.get("text", []), f"{at}.text")
    for key, each in (("tables", _table), ("figures", _figure), ("images", _strip)):
        for i, x in enumerate(_list(s.get(key, []), f"{at}.{key}")):
            each(x, f"{at}.{key}[{i}]")
    if s.get("view3d") is not None:
        _view3d(s["view3d"], f"{at}.view3d")


def _head(doc: dict[str, Any]) -> None:
    version = doc.get("lsi_report", 1)  # absent in a report put together by hand: every other key is optional too
    _need(version == 1 and not isinstance(version, bool), "lsi_report", "1 (a report written by lsi validate)",
          version)
    _str(doc.get("root", ""), "root")
    _need(doc.get("split") is None or isinstance(doc["split"], str), "split", "a string or null", doc.get("split"))
    _need(isinstance(doc.get("ok", True), bool), "ok", "true or false", doc.get("ok"))
    counts = _obj(doc.get("counts", {}), "counts")
    for k in FINDING_LEVELS:
        _count(counts.get(k, 0), f"counts.{k}")
    v = doc.get("verdict")
    if v is not None:
        level = _obj(v, "verdict").get("level", MISSING)
        _need(level in VERDICT_LEVELS, "verdict.level", " or ".join(VERDICT_LEVELS), level)
        _str(v.get("line", MISSING), "verdict.line")
    for i, f in enumerate(_list(doc.get("findings", []), "findings")):
        level = _obj(f, f"findings[{i}]").get("level", MISSING)
        _need(level in FINDING_LEVELS, f"findings[{i}].level", " or ".join(FINDING_LEVELS), level)
        _str(f.get("code", MISSING), f"findings[{i}].code")
        _str(f.get("message", MISSING), f"findings[{i}].message")


def _non_finite(v: Any, at: str) -> None:
    """The JSON path of the first NaN or infinity anywhere (json.loads reads 'NaN' and '1e999')."""
    try:
        json.dumps(v, allow_nan=False)
        return
    except ValueError:
        pass
    stack: list[tuple[Any, str]] = [(v, at)]
    while stack:
        o, p = stack.pop()
        if isinstance(o, float) and not math.isfinite(o):
            raise _Bad(p, "a finite number", o)
        if isinstance(o, dict):
            stack.extend((x, f"{p}.{k}" if p else k) for k, x in reversed(list(o.items())))
        elif isinstance(o, list):
            stack.extend((x, f"{p}[{i}]") for i, x in reversed(list(enumerate(o))))


def _raise(where: str, bad: _Bad) -> None:
    at = f"{where}: {bad.at}" if bad.at else where
    raise LsiError(f"{at}: expected {bad.expected}, found {_show(bad.value)}") from None


def check_document(doc: Any, where: str, whole: bool = True) -> None:
    """LsiError naming ``where`` and the JSON path of the first value that breaks the report format.

    ``whole``: also refuse a NaN or infinity anywhere (also in ``data``, which the page does not show); the
    writer leaves that to its JSON encoder (``non_finite``) and the page checks each number it shows."""
    try:
        _obj(doc, "")
        _head(doc)
        ids: set[str] = set()
        for i, s in enumerate(_list(doc.get("sections", MISSING), "sections")):
            _section(s, f"sections[{i}]")
            _need(s["id"] not in ids, f"sections[{i}].id", "an id no other section has", s["id"])
            ids.add(s["id"])
        if whole:
            _non_finite(doc, "")
    except _Bad as bad:
        _raise(where, bad)


def non_finite(doc: Any, where: str) -> None:
    """LsiError naming the JSON path of the first NaN or infinity in ``doc`` (none: returns)."""
    try:
        _non_finite(doc, "")
    except _Bad as bad:
        _raise(where, bad)


def check_section(section: Any, where: str = "report section") -> None:
    """LsiError naming the bad field if ``section`` does not follow the section format."""
    try:
        _section(section, "")
        _non_finite(section, "")
    except _Bad as bad:
        bad.at = bad.at.lstrip(".")
        _raise(where, bad)
