"""``StringColumn``: strings held in one Arrow array, handed out one at a time.

Checks that name rows in their messages, and ``PoseDataset`` that hands out ids and paths, need a string per
row only now and then; turning a column of a million strings into Python objects up front costs about
60 bytes per row and a second or so. This wrapper indexes like a numpy object array and keeps no per-row
Python object (forked DataLoader workers then share its pages instead of copying them on reference counting).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any, overload

import numpy as np
import pyarrow as pa


class StringColumn(Sequence[str]):
    """Read-only strings of one Arrow array: ``col[i]`` is a ``str`` (None for a null), ``col[idx]`` with a
    slice, an index or a bool array another ``StringColumn``; ``tolist()`` and ``np.asarray(col)`` as for a
    numpy object array; ``arrow()`` the array itself."""

    __slots__ = ("_a",)

    def __init__(self, values: pa.Array | pa.ChunkedArray) -> None:
        self._a = values.combine_chunks() if isinstance(values, pa.ChunkedArray) else values

    def __len__(self) -> int:
        return len(self._a)

    @overload
    def __getitem__(self, index: int) -> str: ...

    @overload
    def __getitem__(self, index: slice | np.ndarray | Sequence[int]) -> StringColumn: ...

    def __getitem__(self, index: Any) -> Any:
        if isinstance(index, int | np.integer):
            return self._a[int(index)].as_py()
        if isinstance(index, slice):
            return StringColumn(self._a.take(pa.array(np.arange(len(self._a))[index], pa.int64())))
        idx = np.asarray(index)
        if idx.dtype == bool:
            idx = np.flatnonzero(idx)
        return StringColumn(self._a.take(pa.array(idx.astype(np.int64))))

    def __iter__(self) -> Iterator[str]:
        return iter(self._a.to_pylist())

    def tolist(self) -> list[str]:
        return self._a.to_pylist()

    def arrow(self) -> pa.Array:
        return self._a

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        return np.asarray(self._a.to_pylist(), dtype=object if dtype is None else dtype)

    def __repr__(self) -> str:
        return f"StringColumn({len(self)} strings)"
