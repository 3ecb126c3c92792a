"""Safe writing: every folder and file lsi writes is built beside its target and swapped into place.

- **Atomic:** a target is built in a hidden temporary sibling ``.<name>.tmp-<pid>-<random>`` and renamed into
  place when complete. A folder that already exists is replaced by an atomic exchange (Linux
  ``renameat2(RENAME_EXCHANGE)``), so a reader sees the old or the new folder at every instant, never none;
  where the exchange is unavailable it is renamed aside first. The old copy is removed only after the swap.
- **Crash-safe:** temporary siblings carry the writer's pid; each write first removes the siblings of its
  target whose writer is gone (killed with SIGKILL, power cut), so nothing accumulates.
- **One writer per target:** ``.<name>.lock`` beside the target is held with ``flock`` while it is written;
  a second writer fails at once naming the holder's pid. The kernel drops the lock when a process dies.
- **No overlap:** ``refuse_overlap`` refuses a destination that is, contains or lies inside an input.
- **Replace only what lsi wrote:** every folder lsi builds holds ``.lsi-output``, an inventory of every entry it
  wrote there (one JSON string a line, after a kind letter: ``f`` file, ``l`` link, ``d`` folder); a file lsi
  writes later inside such a folder (a split, a cache entry, a model, a report) is appended to it. ``--overwrite``
  replaces a folder only when its inventory lists every entry found in it, each of the same kind: anything else (a
  user's file, a file turned into a link) refuses the run by name and nothing is deleted. A folder without an
  inventory (a user's folder with a ``dataset.json``, one from an lsi before the inventory) is never replaced.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import glob
import json
import logging
import os
import re
import shutil
import signal
import uuid
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from lsi_tools.core.errors import LsiError, OutputExistsError

log = logging.getLogger(__name__)
MARKER = ".lsi-output"  # the inventory of every folder lsi makes: --overwrite replaces only what it lists
_MARKER_HEAD = ("lsi_tools output inventory 2: --overwrite may replace this folder when it holds only the entries "
                "below (f file, l link, d folder)\n")
_LOCK_RE = re.compile(r"^\..+\.lock$")
LIVE: set[Path] = set()  # temporaries being built by this process
HELD: dict[Path, int] = {}  # lock files this process holds -> their descriptors
_STOPS = {signal.SIGTERM, signal.SIGHUP, signal.SIGINT}
_TMP_RE = re.compile(r"\.tmp-(\d+)-[0-9a-f]{8}$")
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _tmp_sibling(path: Path) -> Path:
    return path.parent / f".{path.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def remove_stale(path: Path) -> int:
    """Remove temporary siblings of ``path`` left by writers that no longer run; returns how many."""
    n = 0
    for cand in glob.glob(os.path.join(glob.escape(str(path.parent)), f".{glob.escape(path.name)}.tmp-*")):
        m = _TMP_RE.search(cand)
        if m is None or _alive(int(m.group(1))):
            continue
        if os.path.isdir(cand) and not os.path.islink(cand):
            shutil.rmtree(cand, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                os.unlink(cand)
        log.info("removed %s, left by writer pid %s that no longer runs", cand, m.group(1))
        n += 1
    return n


@contextmanager
def target_lock(path: Path) -> Iterator[None]:
    """Hold ``.<name>.lock`` beside ``path`` (flock, exclusive, non-blocking) for the duration of a write.

    The lock file is removed when the write ends (while still held); a writer that locked a file that was
    removed meanwhile notices (the path no longer names its inode) and locks the new one instead."""
    lock = path.parent / f".{path.name}.lock"
    fd, locked = -1, False
    # Signals wait while the lock is taken and registered, so an interrupted run always knows its lock file.
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, _STOPS) if hasattr(signal, "pthread_sigmask") else None
    try:
        while True:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "unknown"
                raise LsiError(f"{path}: another lsi process (pid {holder}) is writing it; nothing done "
                               "(run again when it has finished)") from None
            locked = True
            try:
                same = os.stat(lock).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)  # locked a file another writer removed: take the one that is there now
            fd, locked = -1, False
        HELD[lock] = fd
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        if mask is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
            mask = None
        yield
    finally:
        if mask is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        if HELD.pop(lock, None) is not None:  # only the holder removes the lock file (never another writer's)
            with contextlib.suppress(OSError):
                os.unlink(lock)
            os.close(fd)  # releases the lock
        elif not locked and fd >= 0:  # opened, never locked (another writer holds it)
            os.close(fd)
        # locked but no longer in HELD: remove_live already removed and released it


def _libc_renameat2():  # type: ignore[no-untyped-def]
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


_RENAMEAT2 = _libc_renameat2()


def exchange(a: Path, b: Path) -> bool:
    """Swap two existing paths atomically; False where the system cannot (then nothing was changed)."""
    if _RENAMEAT2 is None:
        return False
    if _RENAMEAT2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _replace_dir(tmp: Path, out: Path) -> None:
    if not (out.exists() or out.is_symlink()):
        os.rename(tmp, out)
    elif out.is_dir() and not out.is_symlink() and exchange(tmp, out):
        log.info("replaced %s (atomic exchange), removing the old copy", out)
        shutil.rmtree(tmp, ignore_errors=True)  # the old folder, now under the temporary name
    else:
        trash = _tmp_sibling(out)
        os.rename(out, trash)
        os.rename(tmp, out)
        if trash.is_dir() and not trash.is_symlink():
            shutil.rmtree(trash, ignore_errors=True)
        else:
            trash.unlink(missing_ok=True)


@contextmanager
def atomic_file(path: str | Path, overwrite: bool = True, lock: bool = False) -> Iterator[Path]:
    """Yield a temporary sibling of ``path`` to write; it replaces ``path`` only when the block succeeds.

    ``lock`` holds the target's lock and cleans stale siblings first (for user-facing targets: split files,
    reports, models); caches that write thousands of files leave it off. ``overwrite=False`` refuses an
    existing target, checked again under the lock.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with target_lock(path) if lock else contextlib.nullcontext():
        if lock:
            remove_stale(path)
        if not overwrite and (path.exists() or path.is_symlink()):
            raise OutputExistsError(path)
        if path.exists() and not path.is_file():
            raise LsiError(f"{path}: exists and is not a regular file (a folder or a device?); refusing to "
                           "replace it")
        tmp = _tmp_sibling(path)
        LIVE.add(tmp)
        try:
            yield tmp
            os.replace(tmp, path)
            register(path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        finally:
            LIVE.discard(tmp)


def remove_live() -> None:
    """Remove every temporary this process is still building (the CLI calls it when a signal ends a run: a
    signal can land where no ``except`` of the builder sees it, e.g. between its ``yield`` and the block)."""
    for tmp in list(LIVE):
        if tmp.is_dir() and not tmp.is_symlink():
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                tmp.unlink(missing_ok=True)
        LIVE.discard(tmp)
    for lock, fd in list(HELD.items()):  # locks whose writer never reached its finally: remove, then release
        with contextlib.suppress(OSError):
            os.unlink(lock)
        with contextlib.suppress(OSError):
            os.close(fd)
        HELD.pop(lock, None)


@contextmanager
def atomic_dir(out: str | Path, overwrite: bool = False) -> Iterator[Path]:
    """Build a folder in a temporary sibling and swap it into place only when the block succeeds.

    Refuses an existing ``out`` unless ``overwrite`` (checked before and again under the target's lock); on
    any failure the temporary folder is removed and ``out`` is left as it was. Every folder lsi writes
    (datasets, exports, captures) goes through here.
    """
    out = Path(out)
    if (out.exists() or out.is_symlink()) and not overwrite:
        raise OutputExistsError(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with target_lock(out):
        remove_stale(out)
        if (out.exists() or out.is_symlink()) and not overwrite:
            raise OutputExistsError(out)
        if out.exists():
            _refuse_foreign(out)
        tmp = _tmp_sibling(out)
        LIVE.add(tmp)  # before it exists: a signal between mkdir and the block still finds it (remove_live)
        try:
            tmp.mkdir()
            yield tmp
            write_inventory(tmp)
            _replace_dir(tmp, out)
            register(out)  # a folder built inside another lsi folder (an export into a dataset's own subfolder)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        finally:
            LIVE.discard(tmp)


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
    return bool(_TMP_RE.search(name) and name.startswith(".")) or bool(_LOCK_RE.match(name))


def _transient(rel: str) -> bool:
    return transient_name(rel.rsplit("/", 1)[-1])


def _refuse_foreign(out: Path) -> None:
    """--overwrite replaces a folder only when its inventory lists everything in it (an empty folder too)."""
    if not out.is_dir() or out.is_symlink():
        raise LsiError(f"{out}: exists and is not a folder lsi wrote; refusing to replace it (remove it yourself "
                       "or choose another destination)")
    with os.scandir(out) as it:
        if not any(True for _ in it):
            return
    known = read_inventory(out)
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


def _real(p: str | Path) -> Path:
    return Path(os.path.realpath(p))


def refuse_overlap(dest: str | Path, inputs: Iterable[str | Path], roots: Iterable[str | Path] = (),
                   what: str = "the destination") -> None:
    """Refuse (LsiError naming both paths) a ``dest`` that is, contains or lies inside any of ``inputs``, or
    that is or contains any of ``roots`` (folders whose files are read, but inside which writing is fine)."""
    d = _real(dest)
    for raw in inputs:
        r = _real(raw)
        if d == r or r.is_relative_to(d) or d.is_relative_to(r):
            rel = "is" if d == r else ("contains" if r.is_relative_to(d) else "lies inside")
            raise LsiError(f"{dest}: {what} {rel} the input {raw}; choose a destination apart from the inputs "
                           "(nothing was written, nothing deleted)")
    for raw in roots:
        r = _real(raw)
        if d == r or r.is_relative_to(d):
            raise LsiError(f"{dest}: {what} {'is' if d == r else 'contains'} the dataset {raw} it reads; choose "
                           "a destination apart from it (nothing was written, nothing deleted)")
