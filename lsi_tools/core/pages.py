"""What a Parquet file really decodes to, from its page headers, checked before a column is decoded.

The footer's sizes are claims nobody verifies: a 2 KB file whose footer says a chunk holds 300 bytes may carry
a dictionary page of 50 MB, and pyarrow decompresses what the PAGE header says. So before anything is decoded,
``scan_leaves`` walks every column chunk's page headers (Thrift compact ``PageHeader``s, read with small
``os.pread``s; page bodies are never read): each header inside its chunk and the file, sizes >= 0, no more data
pages than values, at most one dictionary page and first, and the pages' uncompressed bytes and values no more
than the footer claims. A page whose body decompresses past its header's size is refused by pyarrow itself.

From the headers comes a bound on the bytes a chunk decodes to: its pages' uncompressed bytes plus, per value,
the width of its type (4 for a string's offset or a dictionary index) and 4 for its levels. A string column
read through its dictionary is bounded only after reading (one entry of 100 KB repeated 10^5 times is a
664-byte file that would expand to 10 GB): ``expanded_bytes`` adds the length of the entry each row refers to.
The total a file may decode to is ``decoded_budget``: limit ``decoded_per_byte`` times the file's size (at
least ``BUDGET_FLOOR``), never above limit ``decoded_bytes``.

Strings encoded DELTA_BYTE_ARRAY (each value a prefix of the one before plus a suffix) can expand without a
bound the headers show: lsi never writes them and refuses them.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.core.limits import limit, refusal

BUDGET_FLOOR = 64 << 20  # any file may decode to this much (a small table of long strings)
LEVEL_BYTES = 4  # a definition and a repetition level, int16 each
WIDTH = {"BOOLEAN": 1, "INT32": 4, "INT64": 8, "INT96": 12, "FLOAT": 4, "DOUBLE": 8, "BYTE_ARRAY": 4}
DATA, INDEX, DICTIONARY, DATA_V2 = 0, 1, 2, 3
DICT_ENCODINGS = (2, 8)  # PLAIN_DICTIONARY, RLE_DICTIONARY
DELTA_BYTE_ARRAY = 7
FIRST_READ = 512  # a page header with statistics of short strings takes well under this
MAX_HEADER = 16 << 20
MAX_DEPTH = 16  # structs within structs in a page header (statistics inside a data page header: 3)


def refuse(path: Path, expected: str, found: str) -> SourceLayoutError:
    """The refusal of a Parquet file (footer.py's checks and these share its wording)."""
    return SourceLayoutError(path, None, f"a Parquet file with {expected}", found)


class PageError(Exception):
    """Not what a Parquet page header must be (the text says what)."""


# The parser below reads a buffer that may end inside the header: indexing past its end raises IndexError,
# and a skip past its end is caught by comparing the position with its length, so the caller reads more.
def _varint(buf: bytes, i: int) -> tuple[int, int]:
    out = shift = 0
    while shift < 70:
        b = buf[i]
        i += 1
        out |= (b & 0x7F) << shift
        if b < 0x80:
            return out, i
        shift += 7
    raise PageError("a varint longer than 10 bytes")


def _skip(buf: bytes, i: int, t: int, depth: int) -> int:
    """Past one value of Thrift compact type ``t`` (booleans in a list or map take one byte)."""
    if t in (4, 5, 6):
        return _varint(buf, i)[1]
    if t == 8:
        n, i = _varint(buf, i)
        return i + n
    if t == 12:
        return _struct(buf, i, depth + 1)[1]
    if t in (1, 2, 3):
        return i + 1
    if t == 7:
        return i + 8
    if t in (9, 10):
        n, et = buf[i] >> 4, buf[i] & 0x0F
        i += 1
        if n == 15:
            n, i = _varint(buf, i)
        for _ in range(n):
            i = _skip(buf, i, et, depth)
            if i > len(buf):
                raise IndexError
        return i
    if t == 11:
        n, i = _varint(buf, i)
        if n:
            kt, vt = buf[i] >> 4, buf[i] & 0x0F
            i += 1
            for _ in range(n):
                i = _skip(buf, _skip(buf, i, kt, depth), vt, depth)
                if i > len(buf):
                    raise IndexError
        return i
    raise PageError(f"Thrift type {t} in a page header")


def _struct(buf: bytes, i: int, depth: int = 0) -> tuple[dict[int, Any], int]:
    """A struct's integer fields and sub-structs by field id; other values skipped."""
    if depth > MAX_DEPTH:
        raise PageError("a page header of structs nested too deep")
    out: dict[int, Any] = {}
    fid = 0
    while True:
        head = buf[i]
        i += 1
        if not head:
            return out, i
        t = head & 0x0F
        if head > 0x0F:
            fid += head >> 4
        else:
            z, i = _varint(buf, i)
            fid = (z >> 1) ^ -(z & 1)
        if t in (4, 5, 6):
            z, i = _varint(buf, i)
            out[fid] = (z >> 1) ^ -(z & 1)
        elif t == 12:
            out[fid], i = _struct(buf, i, depth + 1)
        elif t == 9 and buf[i] & 0x0F in (5, 6, 12):  # a list of integers or structs: kept
            out[fid], i = _list(buf, i, depth)
        elif t > 2:  # a boolean field is its type alone
            i = _skip(buf, i, t, depth)


def _list(buf: bytes, i: int, depth: int) -> tuple[list[Any], int]:
    n, et = buf[i] >> 4, buf[i] & 0x0F
    i += 1
    if n == 15:
        n, i = _varint(buf, i)
    items: list[Any] = []
    for _ in range(n):
        if et == 12:
            item, i = _struct(buf, i, depth + 1)
            items.append(item)
        else:
            z, i = _varint(buf, i)
            items.append((z >> 1) ^ -(z & 1))
    return items, i


def parse_footer(buf: bytes) -> dict[int, Any]:
    """A footer's FileMetaData (Thrift compact): integer fields, structs and lists of them by field id; PageError or
    IndexError when it is not one."""
    return _struct(buf, 0)[0]


def _header(fd: int, at: int, end: int) -> tuple[dict[int, Any], int]:
    """The page header at file offset ``at`` (which must end before ``end``) and its length in bytes."""
    want = FIRST_READ
    while True:
        n = min(want, end - at)
        buf = os.pread(fd, n, at)
        try:
            head, used = _struct(buf, 0)
            if used <= len(buf):
                return head, used
        except IndexError:
            pass
        if n >= end - at or n >= MAX_HEADER:
            raise PageError(f"a page header running past its column chunk ({n:,} bytes read)")
        want *= 16


def _fields(head: dict[int, Any], where: str) -> tuple[int, int, int, int, int]:
    """A page header's type, uncompressed and compressed sizes, count of values and encoding (-1 where the page
    has none), each checked to be an integer >= 0."""
    kind, size, comp = head.get(1), head.get(2), head.get(3)
    if not all(isinstance(v, int) and v >= 0 for v in (kind, size, comp)):
        raise PageError(f"{where}: type, sizes >= 0 (found {kind}, {size}, {comp})")
    sub = head.get({DATA: 5, DICTIONARY: 7, DATA_V2: 8}.get(int(kind), -1))  # type: ignore[arg-type]
    if kind not in (DATA, DATA_V2, DICTIONARY):
        return int(kind), int(size), int(comp), 0, -1  # type: ignore[arg-type]
    n = sub.get(1) if isinstance(sub, dict) else None
    enc = sub.get(2 if kind == DATA else 4, -1) if isinstance(sub, dict) else -1
    if not (isinstance(n, int) and n >= 0 and isinstance(enc, int)):
        raise PageError(f"{where}: without a count of values >= 0")
    return int(kind), int(size), int(comp), n, enc  # type: ignore[arg-type]


def _chunk(fd: int, c: pq.ColumnChunkMetaData, width: int, data_end: int, where: str) -> tuple[int, bool]:
    """Walk one column chunk's pages: (bytes it decodes to at most, whether it has dictionary-encoded pages).
    Raises PageError with what is wrong."""
    dpo, start = c.dictionary_page_offset, c.data_page_offset
    if c.num_values == 0 and c.total_compressed_size == 0:
        return 0, False  # an empty chunk (a table of no rows): no page to walk, nothing to decode
    if dpo is not None and 0 < dpo and (dpo < start or start == 0):  # pyarrow writes an empty chunk as a lone
        start = dpo                                                    # dictionary page, data offset 0
    end = start + c.total_compressed_size
    if start < 4 or end > data_end:
        raise PageError(f"{where}: a chunk at bytes {start:,}..{end:,} of a file whose data ends at {data_end:,}")
    at, pages, values, unc, dict_entries, dict_pages, dict_coded = start, 0, 0, 0, 0, 0, False
    is_bytes = c.physical_type == "BYTE_ARRAY"
    while at < end:
        head, used = _header(fd, at, end)
        kind, size, comp, n, enc = _fields(head, f"{where}: page {pages}")
        if at + used + comp > end:
            raise PageError(f"{where}: page {pages} of {comp:,} bytes running past its chunk")
        if kind == DICTIONARY:
            if dict_pages or pages:
                raise PageError(f"{where}: a dictionary page that is not the chunk's first and only one")
            dict_pages, dict_entries = 1, n
        elif kind in (DATA, DATA_V2):
            if is_bytes and enc == DELTA_BYTE_ARRAY:
                raise PageError(f"{where}: strings encoded DELTA_BYTE_ARRAY (their decoded size has no bound lsi can "
                           "check before decoding)")
            dict_coded |= enc in DICT_ENCODINGS
            values += n
        pages += 1
        unc += size
        at += used + comp
        if pages - dict_pages > max(1, c.num_values):
            raise PageError(f"{where}: more pages than its {c.num_values:,} values")
    if values > c.num_values or unc > c.total_uncompressed_size:
        raise PageError(f"{where}: pages holding {values:,} values in {unc:,} bytes uncompressed where the footer "
                   f"claims {c.num_values:,} values in {c.total_uncompressed_size:,}")
    return unc + values * (width + LEVEL_BYTES) + dict_entries * WIDTH["BYTE_ARRAY"], is_bytes and (
        dict_coded or dict_pages > 0)


def footer_dictionaries(md: pq.FileMetaData) -> list[bool]:
    """Per leaf column: whether the footer says a row group of it holds dictionary-encoded strings."""
    out = []
    for k in range(md.num_columns):
        coded = False
        if md.schema.column(k).physical_type == "BYTE_ARRAY":
            for i in range(md.num_row_groups):
                c = md.row_group(i).column(k)
                coded |= c.has_dictionary_page or "PLAIN_DICTIONARY" in c.encodings or "RLE_DICTIONARY" in c.encodings
        out.append(coded)
    return out


def scan_leaves(path: Path, md: pq.FileMetaData, size: int, footer: int, leaves: list[int],
                listed: list[bool]) -> list[int]:
    """The page headers of every chunk of the ``leaves`` (leaf column indices), walked and checked (see the
    module text): the bytes each leaf decodes to at most. ``footer`` is the footer's length (the pages lie
    before it); ``listed`` says which leaves the footer lists as dictionary-encoded strings, which are read
    through their dictionary: pages of one that the footer does not list would be expanded unchecked."""
    data_end = size - 8 - footer
    out = []
    fd = os.open(path, os.O_RDONLY)
    try:
        for k in leaves:
            col = md.schema.column(k)
            width = WIDTH.get(col.physical_type, max(col.length or 0, 0))
            total = 0
            for i in range(md.num_row_groups):
                c = md.row_group(i).column(k)
                where = f"row group {i} column {c.path_in_schema[:80]!r}"
                try:
                    dec, coded = _chunk(fd, c, width, data_end, where)
                    if coded and not listed[k]:
                        raise PageError(f"{where}: dictionary-encoded pages its footer does not list")
                except PageError as e:
                    raise refuse(path, "page headers agreeing with its footer and with its size", str(e)) from None
                total += dec
            out.append(total)
    finally:
        os.close(fd)
    return out


def decoded_budget(size: int) -> tuple[int, str]:
    """The bytes a file of ``size`` bytes may decode to, and the limit that sets it."""
    ratio = max(BUDGET_FLOOR, limit("decoded_per_byte") * size)
    if ratio < limit("decoded_bytes"):
        return ratio, "decoded_per_byte"
    return limit("decoded_bytes"), "decoded_bytes"


def check_budget(path: Path, size: int, spent: int) -> None:
    cap, name = decoded_budget(size)
    if spent > cap:
        what = f"{limit(name)} times its size, at least {BUDGET_FLOOR:,}" if name == "decoded_per_byte" else ""
        raise refuse(path, f"columns decoding to at most {cap:,} bytes{f' ({what})' if what else ''}",
                      refusal(name, f"{spent:,} bytes in a file of {size:,}"))


def _dictionaries(arr: pa.Array) -> list[pa.DictionaryArray]:
    """The dictionary arrays inside ``arr`` (itself, or the values of its lists and fields), walked without
    recursion."""
    out, stack = [], [arr]
    while stack:
        a = stack.pop()
        if isinstance(a, pa.DictionaryArray):
            out.append(a)
        elif isinstance(a, pa.ListArray | pa.LargeListArray | pa.FixedSizeListArray | pa.MapArray):
            stack.append(a.values)
        elif isinstance(a, pa.StructArray):
            stack.extend(a.field(i) for i in range(a.type.num_fields))
    return out


def expanded_bytes(col: pa.ChunkedArray) -> int:
    """The bytes a column read through its dictionary takes once every row holds its own copy: the sum over
    its values of the length of the entry each refers to (vectorised: entries' lengths weighted by their
    counts)."""
    total = 0
    for chunk in col.chunks:
        for d in _dictionaries(chunk):
            if not (pa.types.is_string(d.type.value_type) or pa.types.is_binary(d.type.value_type)
                    or pa.types.is_large_string(d.type.value_type) or pa.types.is_large_binary(d.type.value_type)):
                continue
            lengths = pc.fill_null(pc.binary_length(d.dictionary), 0).to_numpy(zero_copy_only=False)
            idx = d.indices.drop_null().to_numpy(zero_copy_only=False)
            if len(idx) and len(lengths):
                total += int(np.bincount(idx, minlength=len(lengths))[: len(lengths)] @ lengths.astype(np.int64))
    return total
