"""Paths that source files name, checked against the source root once per folder, not once per image.

The policy, the same for every converter:

- a named path must be relative and must not climb out (``..``), hold a NUL byte or be empty;
- spellings that mean the same file (``seq1/./a.png``, ``seq1//a.png``) are made one (``seq1/a.png``), so a
  duplicate is seen as one;
- symlinks are followed while they stay inside the source root: a folder or file whose real path leaves
  it is refused, naming the image and the file and line that named it;
- existence is learnt by listing each folder once (a stat per image is slow for a million).

``locate(i)`` gives the (file, line) that named path ``i``; it is only called to word an error, so a
converter whose lines are costly to find (the rig image list) pays nothing on the happy path.
"""

from __future__ import annotations

import os
import posixpath
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from lsi_tools.core.errors import SourceLayoutError

Locate = Callable[[int], tuple["str | Path", "int | str | None"]]
# Spellings worth a closer look: absolute, climbing, doubled or dotted separators, a trailing '/', NUL.
_ODD = r"(^/|^\\|^\.\.?(/|$)|/\.\.?(/|$)|//|/$|\x00|^$)"


@dataclass(frozen=True)
class _Listing:
    files: list[str]                      # regular files (not links)
    links: dict[str, os.DirEntry[str]]    # links, resolved only when a path names one


class SourceRoot:
    """A source folder, resolved once; relative paths found in its files are checked against it."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.real = os.path.realpath(self.root)
        self._folders: dict[str, str] = {}          # folder relative to root -> its real path
        self._listings: dict[str, _Listing | None] = {}
        self._keys: dict[str, pa.Array] = {}            # folder -> its files as find() matches them

    def _inside(self, real: str) -> bool:
        return real == self.real or real.startswith(self.real.rstrip(os.sep) + os.sep)

    def clean(self, rels: Sequence[str] | np.ndarray, locate: Locate) -> np.ndarray:
        """The paths as one spelling each (object array), refusing absolute, climbing, empty or NUL paths."""
        arr = np.asarray(rels, dtype=object)
        if not len(arr):
            return arr
        odd = pc.match_substring_regex(pa.array(arr, pa.string()), _ODD).to_numpy(zero_copy_only=False)
        out = arr.copy()
        for i in np.flatnonzero(odd).tolist():
            rel = str(arr[i])
            norm = posixpath.normpath(rel) if rel else ""
            if (not rel or "\x00" in rel or rel.startswith(("/", "\\")) or norm == ".."
                    or norm.startswith("../") or norm == "."):
                path, line = locate(i)
                raise SourceLayoutError(path, line, f"a relative path inside the source root {self.root}", repr(rel))
            out[i] = norm
        return out

    def refuse_duplicates(self, rels: np.ndarray, locate: Locate, what: str = "each image listed once") -> None:
        """No path twice (after ``clean``); the error names the second line and where the first one was."""
        col = pa.array(rels, pa.string())
        if len(pc.unique(col)) == len(col):
            return
        first: dict[str, int] = {}
        for i, p in enumerate(rels.tolist()):
            if p in first:
                path, line = locate(i)
                where, wline = locate(first[p])
                also = Path(where).name + (f":{wline}" if wline is not None else "")
                raise SourceLayoutError(path, line, what, f"{p}, also at {also}")
            first[p] = i

    def _folder_real(self, folder: str, row: int, rel: str, locate: Locate) -> str:
        real = self._folders.get(folder)
        if real is None:
            real = os.path.realpath(self.root / folder)
            if not self._inside(real):
                path, line = locate(row)
                raise SourceLayoutError(path, line, f"an image inside the source root {self.root}",
                                        f"{rel!r}, whose folder {folder!r} leads to {real}")
            self._folders[folder] = real
        return real

    def _listing(self, real: str) -> _Listing | None:
        if real not in self._listings:
            try:
                with os.scandir(real) as it:
                    entries = list(it)  # type flags come with the listing: no stat per entry
                files = [e.name for e in entries if e.is_file(follow_symlinks=False)]
                links = ({e.name: e for e in entries if e.is_symlink()}
                         if any(map(os.DirEntry.is_symlink, entries)) else {})
                self._listings[real] = _Listing(files, links)
            except (FileNotFoundError, NotADirectoryError):
                self._listings[real] = None
            except OSError as e:
                raise SourceLayoutError(real, None, "a readable folder", e.strerror or str(e)) from None
        return self._listings[real]

    def regular_names(self, folder: str) -> set[str]:
        """The names in ``folder`` that its listing typed as regular files (links and other kinds left out)."""
        listing = self._listing(self._folder_real("./" + folder.strip("/"), 0, folder, lambda i: (self.root, None)))
        return set() if listing is None else set(listing.files)

    def names(self, folder: str) -> list[str]:
        """Regular files and links in ``folder`` (relative to the root, refused if it leads outside), listed once
        and shared with ``find``; empty if the folder does not exist."""
        listing = self._listing(self._folder_real("./" + folder.strip("/"), 0, folder, lambda i: (self.root, None)))
        return [] if listing is None else listing.files + list(listing.links)

    def find(self, rels: np.ndarray, locate: Locate) -> np.ndarray:
        """Which of the (cleaned) paths are files, as a bool array; links leaving the root are refused."""
        if not len(rels):
            return np.zeros(0, bool)
        rel_a = pc.binary_join_element_wise("./", pa.array(rels, pa.string()), "")
        folders = pc.list_element(pc.split_pattern(rel_a, "/", max_splits=1, reverse=True), 0)
        uniq = pc.unique(folders)
        first = pc.index_in(uniq, value_set=folders).to_numpy()
        files, links = [], []
        for d, i in zip(uniq.to_pylist(), first.tolist(), strict=True):
            listing = self._listing(self._folder_real(d, int(i), str(rels[i]), locate))
            if listing is not None:
                keys = self._keys.get(d)
                if keys is None:  # the folder's files as './folder/name', made once per folder
                    keys = pc.binary_join_element_wise(d + "/", pa.array(listing.files, pa.string()), "")
                    self._keys[d] = keys
                files.append(keys)
                links += [(d + "/" + name, e) for name, e in listing.links.items()]
        keys = pa.concat_arrays(files) if files else pa.array([], pa.string())
        exists = pc.is_in(rel_a, value_set=keys).to_numpy(zero_copy_only=False)
        if links:  # only rows naming a link pay for resolving it
            by_key = dict(links)
            linked = pc.is_in(rel_a, value_set=pa.array(list(by_key), pa.string())).to_numpy(zero_copy_only=False)
            for i in np.flatnonzero(linked).tolist():
                entry = by_key["./" + str(rels[i])]
                real = os.path.realpath(entry.path)
                if not self._inside(real):
                    path, line = locate(i)
                    raise SourceLayoutError(path, line, f"an image inside the source root {self.root}",
                                            f"{rels[i]!r}, a link to {real}")
                exists[i] = entry.is_file()
        return exists

    def sources(self, rels: np.ndarray, exists: np.ndarray) -> list[str | None]:
        """Absolute source path strings of the files that exist (None elsewhere), as io transfers them."""
        base = str(self.root.absolute()) + os.sep
        return [base + r if e else None for r, e in zip(rels.tolist(), exists.tolist(), strict=True)]
