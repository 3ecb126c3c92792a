"""YAML and JSON documents that remember where each value came from, so errors can name the line.

``load_lined`` returns plain dicts and lists carrying ``.line`` (and per key / item ``.lines``);
``get_field`` and ``get_numbers`` fetch typed values or raise a ``SourceLayoutError`` at that line. Files are
UTF-8, strictly (a byte that is not is refused at its line), and a number must be finite: YAML's ``.nan``
and ``.inf`` are refused where a number is read, at its line.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from lsi_tools.core.errors import SourceLayoutError


class _Map(dict):  # type: ignore[type-arg]
    line: int = 0
    lines: dict[Any, int]


class _Seq(list):  # type: ignore[type-arg]
    line: int = 0
    lines: list[int]


def _loader() -> type:
    import yaml

    class LineLoader(yaml.SafeLoader):
        pass

    def mapping(loader: Any, node: Any) -> _Map:
        loader.flatten_mapping(node)
        out = _Map()
        out.line, out.lines = node.start_mark.line + 1, {}
        for k, v in node.value:
            key = loader.construct_object(k, deep=True)
            out[key] = loader.construct_object(v, deep=True)
            out.lines[key] = k.start_mark.line + 1
        return out

    def sequence(loader: Any, node: Any) -> _Seq:
        out = _Seq(loader.construct_object(v, deep=True) for v in node.value)
        out.line, out.lines = node.start_mark.line + 1, [v.start_mark.line + 1 for v in node.value]
        return out

    LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, mapping)
    LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, sequence)
    return LineLoader


def load_lined(path: Path) -> Any:
    """YAML or JSON, with ``.line`` (and per key/item ``.lines``) on every mapping and list."""
    import yaml

    data = Path(path).read_bytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SourceLayoutError(path, data.count(b"\n", 0, e.start) + 1, "UTF-8 text",
                                f"the byte 0x{data[e.start]:02x}") from None
    if path.suffix.lower() == ".json":
        try:
            json.loads(text)
        except json.JSONDecodeError as e:
            raise SourceLayoutError(path, e.lineno, "valid JSON", e.msg) from None
        text = text.replace("\t", " ")  # JSON allows tabs where YAML does not; lines stay the same
    try:
        return yaml.load(text, Loader=_loader())  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        raise SourceLayoutError(path, mark.line + 1 if mark else None, "valid YAML",
                                str(getattr(e, "problem", e))) from None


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
