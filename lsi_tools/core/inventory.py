"""The inventory of a folder lsi wrote: what ``--overwrite`` may replace, and nothing else.

Every folder lsi builds holds ``.lsi-output``: a header line, then every entry lsi wrote there, one a line, as a
kind letter (``f`` file, ``l`` link, ``d`` folder) and the path relative to the folder as a JSON string. A file
lsi writes later inside such a folder (a split, a cache entry, a model, a report) is appended to it (``register``).
``refuse_foreign`` lets ``--overwrite`` replace a folder only when the inventory lists every entry found in it,
each of the same kind: anything else (a user's file, a link the user turned into a file) is named and nothing is
deleted. A folder without a valid inventory (a user's folder holding a ``dataset.json``, a folder of an lsi that
kept no inventory) is never replaced.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterator
from pathlib import Path

from lsi_tools.core.errors import LsiError

MARKER = ".lsi-output"
_MARKER_HEAD = ("lsi_tools output inventory 2: --overwrite may replace this folder when it holds only the entries "
                "below (f file, l link, d folder)\n")
_LOCK_RE = re.compile(r"^\..+\.lock$")
TMP_NAME = re.compile(r"\.tmp-(\d+)-[0-9a-f]{8}$")  # a temporary sibling: .<name>.tmp-<pid>-<random>


def _kind(entry: os.DirEntry) -> str:  # type: ignore[type-arg]
    if entry.is_symlink():
        return "l"
    return "d" if entry.is_dir(follow_symlinks=False) else "f"


def _walk(root: Path) -> Iterator[tuple[str, str]]:
    """(kind, path relative to ``root``) of everything under it, links not followed, the inventory itself left out."""
    stack = [""]
    while stack:
        rel = stack.pop()
        with os.scandir(root / rel if rel else root) as it:
            for e in it:
                r = f"{rel}/{e.name}" if rel else e.name
                if r == MARKER:
                    continue
                k = _kind(e)
                yield k, r
                if k == "d":
                    stack.append(r)


_NEEDS_JSON = re.compile(r'[^\x20-\x7e]|["\\]')


def _line(kind: str, rel: str) -> str:
    """``kind "name"``: the name as a JSON string (plain ASCII names, nearly all, without calling json)."""
    if _NEEDS_JSON.search(rel) is None:
        return f'{kind} "{rel}"\n'
    return f"{kind} {json.dumps(rel, ensure_ascii=False)}\n"


def write_inventory(folder: Path) -> None:
    """Write ``folder/.lsi-output``: every entry now in ``folder`` (called on a finished temporary folder)."""
    with open(folder / MARKER, "w", encoding="utf-8", errors="surrogateescape") as fh:
        fh.write(_MARKER_HEAD)
        fh.writelines(_line(k, r) for k, r in sorted(_walk(folder), key=lambda kr: kr[1]))


def read_inventory(folder: Path) -> dict[str, str] | None:
    """{relative path: kind} from ``folder/.lsi-output``; None when there is no inventory (no marker, or the
    marker of an lsi that kept none), so the folder is not known to be lsi's."""
    try:
        with open(folder / MARKER, encoding="utf-8", errors="surrogateescape") as fh:
            head = fh.readline()
            if head != _MARKER_HEAD:
                return None
            out: dict[str, str] = {}
            for line in fh:
                kind, _, rel = line.rstrip("\n").partition(" ")
                if "\\" not in rel and len(rel) >= 2 and rel[0] == rel[-1] == '"' and '"' not in rel[1:-1]:
                    name = rel[1:-1]  # a plain name: what json.loads would give, without calling it
                else:
                    try:
                        name = json.loads(rel)
                    except ValueError:
                        return None  # not lsi's writing: trust none of it
                if kind not in ("f", "l", "d") or not isinstance(name, str):
                    return None
                out[name] = kind
            return out
    except (OSError, UnicodeDecodeError):
        return None


def owner(path: Path) -> Path | None:
    """The nearest folder above ``path`` that holds an lsi inventory, or None."""
    p = Path(os.path.abspath(path)).parent
    while True:
        if os.path.isfile(p / MARKER):
            return p
        if p.parent == p:
            return None
        p = p.parent


def register(path: Path) -> None:
    """Append ``path`` (a file or folder lsi just wrote) and the folders above it to the inventory of the lsi folder
    it lies in, if any: a later --overwrite of that folder then knows lsi wrote it. One append (O_APPEND) a call, so
    writers in several processes do not interleave within a line."""
    root = owner(path)
    if root is None:
        return
    rel = Path(os.path.abspath(path)).relative_to(root).parts
    lines = [_line("d", "/".join(rel[:i])) for i in range(1, len(rel))]
    lines.append(_line("d" if os.path.isdir(path) and not os.path.islink(path) else
                       ("l" if os.path.islink(path) else "f"), "/".join(rel)))
    if os.path.isdir(path) and not os.path.islink(path):  # a folder built elsewhere: everything inside it too
        base = "/".join(rel)
        lines.extend(_line(k, f"{base}/{r}") for k, r in _walk(Path(path)))
        if os.path.isfile(Path(path) / MARKER):
            lines.append(_line("f", f"{base}/{MARKER}"))
    data = "".join(lines).encode("utf-8", "surrogateescape")
    fd = os.open(root / MARKER, os.O_WRONLY | os.O_APPEND)
    try:
        os.write(fd, data)
    finally:
        os.close(fd)


def transient_name(name: str) -> bool:
    """A lock or temporary sibling lsi makes beside a target while writing it."""
    return bool(TMP_NAME.search(name) and name.startswith(".")) or bool(_LOCK_RE.match(name))


def _transient(rel: str) -> bool:
    return transient_name(rel.rsplit("/", 1)[-1])


def refuse_foreign(out: Path) -> None:
    """--overwrite replaces a folder only when its inventory lists everything in it (an empty folder too)."""
    if not out.is_dir() or out.is_symlink():
        raise LsiError(f"{out}: exists and is not a folder lsi wrote; refusing to replace it (remove it yourself "
                       "or choose another destination)")
    with os.scandir(out) as it:
        if not any(True for _ in it):
            return
    known = read_inventory(out)
    if known is None and (out / MARKER).is_file():
        raise LsiError(f"{out}: exists and was not written by lsi as far as it can tell ({MARKER} holds no "
                       "inventory: an older lsi wrote it, or not lsi); --overwrite replaces only folders whose "
                       "inventory lists all they hold: nothing deleted (remove it yourself or choose another "
                       "destination)")
    if known is None:
        raise LsiError(f"{out}: exists and was not written by lsi (no inventory {MARKER} in it); --overwrite replaces "
                       "only folders lsi wrote: nothing deleted (remove it yourself or choose another destination)")
    skip: list[str] = []  # temporaries and locks lsi leaves while writing (a dead writer's too), with their insides
    for kind, rel in _walk(out):
        if any(rel.startswith(t + "/") for t in skip):
            continue
        if _transient(rel):
            skip.append(rel)
            continue
        if known.get(rel) != kind:
            what = "was not written by lsi" if rel not in known else "was changed since lsi wrote it"
            raise LsiError(f"{out / rel}: {what}; --overwrite replaces only what lsi wrote: nothing deleted "
                           f"(move it out of {out}, or choose another destination)")
