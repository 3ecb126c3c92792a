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
import logging
import os
import shutil
import signal
import uuid
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from lsi_tools.core.errors import LsiError, OutputExistsError
from lsi_tools.core.inventory import TMP_NAME, refuse_foreign, register, write_inventory

log = logging.getLogger(__name__)
LIVE: set[Path] = set()  # temporaries being built by this process
HELD: dict[Path, int] = {}  # lock files this process holds -> their descriptors
_STOPS = {signal.SIGTERM, signal.SIGHUP, signal.SIGINT}
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _tmp_sibling(path: Path) -> Path:
    return path.parent / f".{path.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"


def writer_alive(pid: int) -> bool:
    """Whether the process that named a temporary still runs (then its temporary is not stale)."""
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
        m = TMP_NAME.search(cand)
        if m is None or writer_alive(int(m.group(1))):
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
            refuse_foreign(out)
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
