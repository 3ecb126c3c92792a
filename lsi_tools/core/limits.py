"""Size limits, stated once and checked before any work: a hostile file is refused before it is read into memory.

Each limit has a name, a default and a unit; a user with a real file past one sets ``LSI_LIMIT_<NAME>`` (for
example ``LSI_LIMIT_PIXELS=400000000``) and the refusal says so. The defaults sit far above every release lsi
reads (the largest NavVis XML is a few MB, a 10-million-image list about 600 MB) and far below what would
exhaust a 2-core, 24 GB machine.

| name | default | what |
|---|---|---|
| line_bytes | 1 MiB | one line of a text table, trajectory or image list |
| text_bytes | 8 GiB | one text table (trajectory, image list, CSV) |
| xml_bytes | 256 MiB | one XML file (NavVis scan, geo-reference) |
| yaml_bytes | 16 MiB | one YAML or JSON rig / configuration file |
| json_bytes | 512 MiB | one JSON document lsi reads back (manifest, report) |
| depth | 64 | nesting of YAML / JSON containers |
| pixels | 120 000 000 | pixels of one image (width x height, from its header, before decoding) |
| cameras | 1 000 | cameras of one rig |
| rows | 200 000 000 | rows of one frame table or split file |
| bytes_per_row | 1 | the fewest bytes of file per Parquet row (frames, splits): lsi's tightest tables take 5.8 |
| yaml_nodes | 200 000 | values (scalars, lists, mappings) of one YAML or JSON rig / configuration file |
| model_bytes | 256 MiB | one model file of `lsi train` (the default head is about 11 MB) |
| decoded_bytes | 4 GiB | the most one Parquet file (frames, split) decodes to (page headers and dictionaries) |
| decoded_per_byte | 256 | bytes a Parquet file decodes to per byte of file (64 MiB always): lsi's tightest take 60 |
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from lsi_tools.core.errors import LsiError, SourceLayoutError

DEFAULTS: dict[str, int] = {
    "line_bytes": 1 << 20,
    "text_bytes": 8 << 30,
    "xml_bytes": 256 << 20,
    "yaml_bytes": 16 << 20,
    "json_bytes": 512 << 20,
    "depth": 64,
    "pixels": 120_000_000,
    "cameras": 1_000,
    "rows": 200_000_000,
    "bytes_per_row": 1,
    "yaml_nodes": 200_000,  # a 1000-camera rig holds about 40 000; counted while the file is read
    "model_bytes": 256 << 20,
    "decoded_bytes": 4 << 30,
    "decoded_per_byte": 256,
}


def limit(name: str) -> int:
    """The limit ``name``: ``LSI_LIMIT_<NAME>`` from the environment when set (a positive integer), else the
    default. A malformed override is an error, never silently ignored."""
    raw = os.environ.get(f"LSI_LIMIT_{name.upper()}")
    if raw is None or raw == "":
        return DEFAULTS[name]
    if not raw.isascii() or not raw.isdigit() or int(raw) <= 0:
        raise LsiError(f"LSI_LIMIT_{name.upper()}={raw[:40]!r}: expected a positive integer")
    return int(raw)


def over(name: str, value: int) -> bool:
    return value > limit(name)


def refusal(name: str, found: str) -> str:
    """The 'found' text of a refusal: what was found, the limit, and how to raise it."""
    return f"{found} (limit {limit(name):,} {name.replace('_', ' ')}; set LSI_LIMIT_{name.upper()} to raise it)"


def check_file_size(path: str | Path, name: str, what: str) -> int:
    """The size of ``path`` in bytes; SourceLayoutError before it is read when it is over limit ``name``."""
    size = os.stat(path).st_size
    if over(name, size):
        raise SourceLayoutError(path, None, f"{what} of at most {limit(name):,} bytes",
                                refusal(name, f"{size:,} bytes"))
    return size


def check_pixels(path: str | Path, width: int, height: int) -> None:
    """Refuse an image whose header claims more pixels than limit ``pixels`` (before it is decoded)."""
    if over("pixels", int(width) * int(height)):
        raise SourceLayoutError(path, None, f"an image of at most {limit('pixels'):,} pixels",
                                refusal("pixels", f"{width}x{height}"))


def check_depth(obj: Any, path: str | Path, what: str = "a document") -> None:
    """Refuse containers nested deeper than limit ``depth`` (walked without recursion)."""
    cap = limit("depth")
    stack: list[tuple[Any, int]] = [(obj, 1)]
    while stack:
        o, d = stack.pop()
        if isinstance(o, dict):
            items: Iterable[Any] = o.values()
        elif isinstance(o, list | tuple):
            items = o
        else:
            continue
        if d > cap:
            raise SourceLayoutError(path, None, f"{what} nested at most {cap} levels deep",
                                    refusal("depth", "deeper nesting"))
        stack.extend((v, d + 1) for v in items if isinstance(v, dict | list | tuple))


def load_json(text: str | bytes, path: str | Path, what: str = "a JSON document") -> Any:
    """``json.loads`` with the size and depth limits; every failure is a SourceLayoutError naming ``path``."""
    if over("json_bytes", len(text)):
        raise SourceLayoutError(path, None, f"{what} of at most {limit('json_bytes'):,} bytes",
                                refusal("json_bytes", f"{len(text):,} bytes"))
    try:
        doc = json.loads(text)
    except RecursionError:
        raise SourceLayoutError(path, None, f"{what} nested at most {limit('depth')} levels deep",
                                "nesting too deep to read") from None
    except UnicodeDecodeError as e:
        raise SourceLayoutError(path, None, f"{what} in UTF-8", f"the byte at offset {e.start}") from None
    except json.JSONDecodeError as e:
        raise SourceLayoutError(path, e.lineno, what, f"invalid JSON ({e.msg} at column {e.colno})") from None
    except ValueError:  # int() past Python's digit limit
        raise SourceLayoutError(path, None, what, "a number of thousands of digits") from None
    check_depth(doc, path, what)
    return doc
