"""What may reach the report's HTML page, and how: the one place the page's escaping rules live.

Every value of the page comes from a JSON document that may have been edited by anyone, so nothing is
pasted in as it is:

- text and attribute values go through ``text`` (``&<>"'`` escaped; attributes are always double-quoted);
- numbers through ``number``: only a finite int or float (never a bool or a string that looks like one);
- embedded pictures through ``data_uri``: the base64 alphabet, a whole number of 4-character groups, and
  decoded bytes that start with the signature of the type the URI claims (PNG or JPEG);
- colours through ``colour``: ``#rgb`` or ``#rrggbb`` only, so no CSS text ever comes from the data;
- JSON for a ``<script type="application/json">`` block through ``json_script``: JSON encoding of the whole
  value, ASCII only (U+2028/2029 and every other non-ASCII character as \\u escapes) and ``<``, ``>``, ``&``
  as \\u escapes, so neither ``</script>`` nor ``<!--`` can appear inside the block.

The checks answer True/False (``is_*``) so the document check (report_check) can name the JSON path of a
bad value; the renderers call the raising forms, which cannot fail on a checked document.
"""

from __future__ import annotations

import base64
import binascii
import html
import json
import math
import re
from typing import Any

SIGNATURES = {"png": b"\x89PNG\r\n\x1a\n", "jpeg": b"\xff\xd8\xff"}
_B64 = re.compile(r"[A-Za-z0-9+/]*={0,2}")
_COLOUR = re.compile(r"#[0-9a-fA-F]{3}(?:[0-9a-fA-F]{3})?")


def text(v: str) -> str:
    """``v`` escaped for an HTML text node or a double-quoted attribute value."""
    if not isinstance(v, str):
        raise TypeError(f"expected a string, found {type(v).__name__}")
    return html.escape(v, quote=True)


def is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def number(v: Any) -> str:
    """A finite number as the JSON writes it (so the page's numbers can be found in the JSON)."""
    if not is_number(v):
        raise ValueError(f"expected a finite number, found {type(v).__name__}")
    return json.dumps(v)


def is_blob(v: Any, kind: str) -> bool:
    """Whether ``v`` is base64 text of a ``kind`` ('png' or 'jpeg') file: alphabet, padding, signature."""
    if not isinstance(v, str) or len(v) < 16 or len(v) % 4 or not _B64.fullmatch(v):
        return False
    try:  # the signature sits in the first 12 bytes: decoding 16 characters is enough
        head = base64.b64decode(v[:16], validate=True)
    except (binascii.Error, ValueError):
        return False
    return head.startswith(SIGNATURES[kind])


def data_uri(v: Any, kind: str) -> str:
    """``data:image/KIND;base64,...`` for a checked blob (the alphabet needs no escaping)."""
    if not is_blob(v, kind):
        raise ValueError(f"expected base64 {kind.upper()} data")
    return f"data:image/{kind};base64,{v}"


def is_colour(v: Any) -> bool:
    return isinstance(v, str) and _COLOUR.fullmatch(v) is not None


def colour(v: Any) -> str:
    if not is_colour(v):
        raise ValueError("expected a colour #rgb or #rrggbb")
    return v


def json_script(v: Any) -> str:
    """``v`` as JSON that is safe inside ``<script type="application/json">`` (read back with JSON.parse)."""
    s = json.dumps(v, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return s.replace("&", "\\u0026").replace("<", "\\u003c").replace(">", "\\u003e")
