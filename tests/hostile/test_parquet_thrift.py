"""A small reader and writer of Parquet's footer (Thrift compact protocol), to craft footers that lie.

A Parquet file ends with ``FileMetaData`` (Thrift compact), its length (4 bytes, little-endian) and ``PAR1``.
``read_footer`` turns it into nested lists a test can edit; ``write_footer`` puts an edited one back, so a
legitimate small file written by pyarrow becomes one whose footer claims what the test wants:

    meta = read_footer(path)
    set_field(meta, [3], 10**12)               # FileMetaData.num_rows
    set_field(meta, [4, 0, 3], 10**12)         # row_groups[0].num_rows
    write_footer(path, meta)

A struct is a list of ``[field_id, type, value]``; a list is ``("list", elem_type, [values])``. Field ids of
the Parquet format (parquet.thrift): FileMetaData 2 schema, 3 num_rows, 4 row_groups; RowGroup 1 columns,
2 total_byte_size, 3 num_rows; ColumnChunk 3 meta_data; ColumnMetaData 5 num_values, 6 total_uncompressed_size,
7 total_compressed_size; SchemaElement 5 num_children.
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

STOP, TRUE, FALSE, I8, I16, I32, I64, DOUBLE, BINARY, LIST, SET, MAP, STRUCT = range(13)


def _varint(buf: bytes, i: int) -> tuple[int, int]:
    shift = out = 0
    while True:
        b = buf[i]
        i += 1
        out |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return out, i


def _unzig(n: int) -> int:
    return (n >> 1) ^ -(n & 1)


def _value(buf: bytes, i: int, t: int) -> tuple[Any, int]:
    if t in (TRUE, FALSE):  # inside a list a bool is one byte of its own
        return buf[i] == TRUE, i + 1
    if t == I8:
        return struct.unpack_from("b", buf, i)[0], i + 1
    if t in (I16, I32, I64):
        n, i = _varint(buf, i)
        return _unzig(n), i
    if t == DOUBLE:
        return struct.unpack_from("<d", buf, i)[0], i + 8
    if t == BINARY:
        n, i = _varint(buf, i)
        return bytes(buf[i:i + n]), i + n
    if t in (LIST, SET):
        head = buf[i]
        i += 1
        n, et = head >> 4, head & 0x0F
        if n == 15:
            n, i = _varint(buf, i)
        items = []
        for _ in range(n):
            v, i = _value(buf, i, et)
            items.append(v)
        return ("list", et, items), i
    if t == STRUCT:
        return _struct(buf, i)
    raise ValueError(f"thrift type {t} not handled")


def _struct(buf: bytes, i: int) -> tuple[list[list[Any]], int]:
    fields: list[list[Any]] = []
    last = 0
    while True:
        head = buf[i]
        i += 1
        if head == STOP:
            return fields, i
        delta, t = head >> 4, head & 0x0F
        if delta:
            fid = last + delta
        else:
            n, i = _varint(buf, i)
            fid = _unzig(n)
        if t in (TRUE, FALSE):
            v = t == TRUE
        else:
            v, i = _value(buf, i, t)
        fields.append([fid, t, v])
        last = fid


def _w_varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _zig(n: int) -> int:
    return (n << 1) ^ (n >> 63)


def _w_value(v: Any, t: int) -> bytes:
    if t in (TRUE, FALSE):
        return bytes([TRUE if v else FALSE])
    if t == I8:
        return struct.pack("b", v)
    if t in (I16, I32, I64):
        return _w_varint(_zig(v) & ((1 << 64) - 1))
    if t == DOUBLE:
        return struct.pack("<d", v)
    if t == BINARY:
        return _w_varint(len(v)) + v
    if t in (LIST, SET):
        _, et, items = v
        head = bytes([(len(items) << 4) | et]) if len(items) < 15 else bytes([0xF0 | et]) + _w_varint(len(items))
        return head + b"".join(_w_value(x, et) for x in items)
    if t == STRUCT:
        return _w_struct(v)
    raise ValueError(f"thrift type {t} not handled")


def _w_struct(fields: list[list[Any]]) -> bytes:
    out = bytearray()
    last = 0
    for fid, t, v in fields:
        tt = (TRUE if v else FALSE) if t in (TRUE, FALSE) else t
        if 0 < fid - last <= 15:
            out.append(((fid - last) << 4) | tt)
        else:
            out.append(tt)
            out += _w_varint(_zig(fid))
        if t not in (TRUE, FALSE):
            out += _w_value(v, t)
        last = fid
    out.append(STOP)
    return bytes(out)


def read_footer(path: Path) -> list[list[Any]]:
    data = Path(path).read_bytes()
    n = struct.unpack("<I", data[-8:-4])[0]
    meta, end = _struct(data, len(data) - 8 - n)
    assert end == len(data) - 8, "footer not read to its end"
    return meta


def footer_bytes(meta: list[list[Any]]) -> bytes:
    body = _w_struct(meta)
    return body + struct.pack("<I", len(body)) + b"PAR1"


def write_footer(path: Path, meta: list[list[Any]], old: int | None = None) -> None:
    """Replace the footer of ``path`` by ``meta`` (the data pages stay where they are)."""
    data = Path(path).read_bytes()
    n = struct.unpack("<I", data[-8:-4])[0] if old is None else old
    Path(path).write_bytes(data[:len(data) - 8 - n] + footer_bytes(meta))


def field(node: list[list[Any]], fid: int) -> list[Any]:
    for f in node:
        if f[0] == fid:
            return f
    raise KeyError(fid)


def at(meta: list[list[Any]], where: list[int]) -> Any:
    """The value at a path of field ids and list indices: [4, 0, 3] = row_groups[0].num_rows."""
    node: Any = meta
    k = 0
    while k < len(where):
        node = field(node, where[k])[2]
        k += 1
        if isinstance(node, tuple) and k < len(where):  # a list: the next step is an index
            node = node[2][where[k]]
            k += 1
    return node


def set_field(meta: list[list[Any]], where: list[int], value: Any) -> None:
    parent = at(meta, where[:-1]) if len(where) > 1 else meta
    field(parent, where[-1])[2] = value


def row_groups(meta: list[list[Any]]) -> list[list[list[Any]]]:
    return field(meta, 4)[2][2]


def column_meta(rg: list[list[Any]], k: int) -> list[list[Any]]:
    return field(field(rg, 1)[2][2][k], 3)[2]


# --------------------------------------------------------------------------- the helper's own checks
def test_footer_round_trips_byte_for_byte(tmp_path):
    t = pa.table({"a": pa.array([f"id{i}" for i in range(300)]), "b": pa.array(range(300), pa.float64()),
                  "c": pa.array([[1.0, 2.0]] * 300, pa.list_(pa.float64(), 2)), "d": [True, False] * 150})
    path = tmp_path / "t.parquet"
    pq.write_table(t, path, row_group_size=100, write_statistics=True,
                   sorting_columns=[pq.SortingColumn(0)], compression="zstd")
    data = path.read_bytes()
    meta = read_footer(path)
    assert footer_bytes(meta) == data[len(data) - 8 - struct.unpack("<I", data[-8:-4])[0]:]
    assert at(meta, [3]) == 300 and [at(meta, [4, k, 3]) for k in range(3)] == [100, 100, 100]


def test_an_edited_footer_is_what_pyarrow_reads(tmp_path):
    path = tmp_path / "t.parquet"
    pq.write_table(pa.table({"a": list(range(10))}), path)
    meta = read_footer(path)
    old = len(footer_bytes(meta)) - 8
    set_field(meta, [3], 10**12)
    write_footer(path, meta, old)
    assert pq.ParquetFile(path).metadata.num_rows == 10**12
