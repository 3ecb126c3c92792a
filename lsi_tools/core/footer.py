"""The one way lsi opens a Parquet file of a dataset folder: its footer is checked before any column is read.

A Parquet reader trusts the footer: it allocates for the rows, row groups and sizes the footer claims. A
480-row file whose footer claims 10^12 rows, or 1 MB holding 10^8 rows of a constant column, would take
gigabytes before a single value is checked. ``open_parquet`` reads the footer alone and refuses (one
SourceLayoutError naming the file) a file whose claims are impossible or past the limits of ``core.limits``:

- the file: ``PAR1`` at both ends, a footer shorter than the file and than ``MAX_FOOTER_BYTES``;
- the schema: at most ``MAX_COLUMNS`` leaf columns, types nested at most ``MAX_NESTING`` deep (the frame
  table's deepest, a list of float64, is 2);
- the rows: at most limit ``rows``, the row groups' rows adding up to the file's, no more row groups than
  rows (+1), and at least limit ``bytes_per_row`` bytes of file per row (the tightest table lsi writes,
  identical orientations on a grid, takes 5.9; real poses take 50); a caller may cap the rows further (a
  split file has no more rows than its frame table);
- the column chunks: sizes >= 0 whose compressed total fits in the file, and none claiming to expand more
  than ``MAX_EXPANSION`` times past ``EXPANSION_FLOOR`` bytes (zstd on a constant column of 128Ki rows gives
  far less than the floor; a decompression bomb gives far more).

What pyarrow raises on a corrupt file (ArrowInvalid, OSError, MemoryError, ...) becomes the same one line.
The checks read only the footer pyarrow has already parsed: well under a millisecond per row group.

The footer's sizes are claims: the file it yields is a ``CheckedParquetFile``, whose ``read`` first walks the
page headers of the columns it reads and keeps them, and the strings read through their dictionary, to the
file's decoding budget (``core.pages``). Its other readers (``iter_batches``, ``read_row_group(s)``) are
pyarrow's own, unchecked: lsi uses ``read``.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from lsi_tools.core import pages
from lsi_tools.core.errors import LsiError, SourceLayoutError
from lsi_tools.core.limits import limit, refusal

MAX_FOOTER_BYTES = 64 << 20  # 200M rows in 128Ki-row groups with statistics take a few MB
MAX_COLUMNS = 1024  # the frame table has 22
MAX_NESTING = 8
MAX_EXPANSION = 1000
EXPANSION_FLOOR = 64 << 20

# what a corrupt or hostile file makes pyarrow raise (ArrowMemoryError is a MemoryError, ArrowCapacityError
# and ArrowInvalid ArrowException's, ...)
READ_ERRORS = (pa.ArrowException, OSError, MemoryError, ValueError, TypeError, KeyError, IndexError,
               OverflowError, RecursionError)


def check_ends(path: Path) -> tuple[int, int]:
    """The file's size and its footer's, after its magic bytes and footer length are checked (before pyarrow
    parses it)."""
    size = os.stat(path).st_size
    with open(path, "rb") as f:
        head = f.read(4)
        f.seek(max(0, size - 8))
        tail = f.read(8)
    if size < 12 or head != b"PAR1" or tail[4:] != b"PAR1":
        raise pages.refuse(path, "PAR1 at its start and end", f"{size:,} bytes without them")
    footer = struct.unpack("<I", tail[:4])[0]
    if footer + 12 > size:
        raise pages.refuse(path, "its footer inside it", f"a footer of {footer:,} bytes in a file of "
                                                                f"{size:,}")
    if footer > MAX_FOOTER_BYTES:
        raise pages.refuse(path, f"a footer of at most {MAX_FOOTER_BYTES:,} bytes", f"{footer:,} bytes")
    return size, footer


def check_chunk_metadata(path: Path, pf: pq.ParquetFile, size: int, footer: int) -> None:
    """What pyarrow checks only as it builds a row group's or column chunk's metadata object, where a failure is
    an exception Python cannot catch (lsi would abort): every row group holds one chunk per leaf column, and a
    chunk's level histograms (its size statistics) have one count per level of its column. Read from the
    footer's bytes with the Thrift reader of ``core.pages``, before any such object is made."""
    with open(path, "rb") as f:
        f.seek(size - 8 - footer)
        buf = f.read(footer)
    try:
        groups = pages.parse_footer(buf).get(4, [])
    except (pages.PageError, IndexError):
        return  # pyarrow parsed it; a footer this reader does not follow has no chunk metadata it reads
    schema = pf.schema
    leaves = len(schema)
    levels = [(schema.column(k).max_repetition_level, schema.column(k).max_definition_level) for k in range(leaves)]
    for i, rg in enumerate(groups if isinstance(groups, list) else []):
        chunks = rg.get(1, []) if isinstance(rg, dict) else None
        if not isinstance(chunks, list) or len(chunks) != leaves:
            raise pages.refuse(path, f"row groups of {leaves} column chunks (one per column)",
                          f"row group {i}: {len(chunks) if isinstance(chunks, list) else 'none'}")
        for k, chunk in enumerate(chunks):
            meta = chunk.get(3) if isinstance(chunk, dict) else None
            stats = meta.get(16) if isinstance(meta, dict) else None
            if not isinstance(stats, dict):
                continue
            for fid, want, what in ((2, levels[k][0], "repetition"), (3, levels[k][1], "definition")):
                got = stats.get(fid, [])
                if isinstance(got, list) and len(got) not in (0, want + 1):
                    raise pages.refuse(path, f"{what} level histograms of {want + 1} count(s)",
                                  f"row group {i} column {schema.column(k).path[:80]!r}: {len(got)}")


def _depth(t: pa.DataType) -> int:
    """How deep a type nests (a list of float64: 2), walked without recursion."""
    deepest, stack = 0, [(t, 1)]
    while stack:
        t, d = stack.pop()
        deepest = max(deepest, d)
        if d <= MAX_NESTING:
            stack.extend((t.field(i).type, d + 1) for i in range(t.num_fields))
    return deepest


def check_schema(path: Path, pf: pq.ParquetFile) -> None:
    md = pf.metadata
    if md.num_columns > MAX_COLUMNS:
        raise pages.refuse(path, f"at most {MAX_COLUMNS} columns", f"{md.num_columns:,} columns")
    for f in pf.schema_arrow:
        if _depth(f.type) > MAX_NESTING:
            raise pages.refuse(path, f"columns nested at most {MAX_NESTING} deep", f"column {f.name[:80]!r} deeper")


def check_rows(path: Path, md: pq.FileMetaData, size: int, max_rows: int | None, max_what: str) -> None:
    n, groups = md.num_rows, md.num_row_groups
    if n < 0 or n > limit("rows"):
        raise pages.refuse(path, f"at most {limit('rows'):,} rows", refusal("rows", f"a footer claiming {n:,}"))
    if max_rows is not None and n > max_rows:
        raise pages.refuse(path, f"at most {max_rows:,} rows ({max_what})", f"a footer claiming {n:,}")
    per_row = limit("bytes_per_row")
    if n * per_row > size:
        raise pages.refuse(path, f"at least {per_row} byte(s) of file per row",
                      refusal("bytes_per_row", f"a footer claiming {n:,} rows in {size:,} bytes"))
    if groups > n + 1:
        raise pages.refuse(path, "no more row groups than rows", f"{groups:,} row groups for {n:,} rows")
    claimed = [md.row_group(i).num_rows for i in range(groups)]
    if any(r < 0 for r in claimed) or sum(claimed) != n:
        raise pages.refuse(path, f"row groups adding up to the footer's {n:,} rows", f"{sum(claimed):,} in {groups}"
                                                                              " row groups")


def check_chunks(path: Path, md: pq.FileMetaData, size: int) -> None:
    """Column chunk sizes: not negative, inside the file, and no decompression bomb."""
    packed = 0
    for i in range(md.num_row_groups):
        rg = md.row_group(i)
        for k in range(rg.num_columns):
            c = rg.column(k)
            comp, unc = c.total_compressed_size, c.total_uncompressed_size
            if comp < 0 or unc < 0 or c.num_values < 0:
                raise pages.refuse(path, "column chunk sizes >= 0", f"row group {i} column {c.path_in_schema[:80]!r}: "
                                                              f"{comp}, {unc} bytes, {c.num_values} values")
            if unc > EXPANSION_FLOOR and unc > MAX_EXPANSION * max(comp, 1):
                raise pages.refuse(path, f"column chunks expanding at most {MAX_EXPANSION}x when decompressed",
                              f"row group {i} column {c.path_in_schema[:80]!r}: {comp:,} bytes claiming {unc:,}")
            packed += comp
    if packed > size:
        raise pages.refuse(path, "column chunks inside the file", f"{packed:,} bytes of chunks in a file of {size:,}")


def check_footer(path: Path, pf: pq.ParquetFile, size: int, max_rows: int | None = None,
                 max_what: str = "") -> None:
    """Every footer check above, on an opened file (nothing of its data read yet)."""
    md = pf.metadata
    check_schema(path, pf)
    check_rows(path, md, size, max_rows, max_what)
    check_chunks(path, md, size)


class CheckedParquetFile(pq.ParquetFile):
    """A ``pq.ParquetFile`` whose ``read`` keeps to the file's decoding budget (``core.pages``): the columns'
    page headers walked and their bound counted before decoding, then the expansion of strings read through
    their dictionary, over every read of this opened file; those columns come back as plain strings."""

    lsi_path: Path
    lsi_size: int
    lsi_footer: int  # the footer's length
    lsi_listed: list[bool]  # per leaf: dictionary-encoded strings, read through the dictionary
    lsi_schema: pa.Schema  # the types a read without dictionaries gives
    lsi_scanned: set[int]
    lsi_spent: int = 0

    def read(self, columns=None, use_threads=True, use_pandas_metadata=False):  # type: ignore[no-untyped-def]
        chosen = self._get_column_indices(columns, use_pandas_metadata)
        leaves = list(range(self.metadata.num_columns)) if chosen is None else list(chosen)
        todo = [k for k in dict.fromkeys(leaves) if k not in self.lsi_scanned]
        self.lsi_spent += sum(pages.scan_leaves(self.lsi_path, self.metadata, self.lsi_size, self.lsi_footer,
                                                todo, self.lsi_listed))
        self.lsi_scanned.update(todo)
        pages.check_budget(self.lsi_path, self.lsi_size, self.lsi_spent)
        table = super().read(columns, use_threads, use_pandas_metadata)
        if not any(self.lsi_listed[k] for k in leaves):
            return table
        for col in table.columns:
            self.lsi_spent += pages.expanded_bytes(col)
        pages.check_budget(self.lsi_path, self.lsi_size, self.lsi_spent)
        plain = [self.lsi_schema.field(n) if self.lsi_schema.get_field_index(n) >= 0 else f
                 for n, f in zip(table.column_names, table.schema, strict=True)]
        return table.cast(pa.schema(plain, metadata=table.schema.metadata))


@contextmanager
def open_parquet(path: str | Path, max_rows: int | None = None, max_what: str = "") -> Iterator[pq.ParquetFile]:
    """A checked, memory-mapped ``pq.ParquetFile`` (footer and page headers checked, reads kept to the decoding
    budget); anything pyarrow raises while it is open (reading columns included) becomes a SourceLayoutError
    naming the file."""
    path = Path(path)
    try:
        size, footer = check_ends(path)
        with pq.ParquetFile(path, memory_map=True) as pf:  # the file reader alone: no dataset layer to import
            check_chunk_metadata(path, pf, size, footer)  # first: before any row group's metadata is made
            check_footer(path, pf, size, max_rows, max_what)
            md, schema = pf.metadata, pf.schema_arrow
        listed = pages.footer_dictionaries(md)
        by_dict = [k for k, coded in enumerate(listed) if coded] or None
        with CheckedParquetFile(path, metadata=md, read_dictionary=by_dict, memory_map=True) as pf:
            pf.lsi_path, pf.lsi_size, pf.lsi_footer, pf.lsi_listed = path, size, footer, listed
            pf.lsi_schema, pf.lsi_scanned = schema, set()
            yield pf
    except LsiError:
        raise
    except READ_ERRORS as e:
        raise SourceLayoutError(path, None, "a Parquet file", " ".join(str(e).split())[:120] or
                                type(e).__name__) from None


def footer_rows(path: str | Path) -> int | None:
    """The rows a Parquet file's footer claims, or None when it cannot be read (the checked read says why)."""
    try:
        with pq.ParquetFile(path) as pf:
            return int(pf.metadata.num_rows)
    except READ_ERRORS:
        return None
