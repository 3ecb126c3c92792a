"""Training work that runs in a second Python process beside the caller (``python -m lsi_tools.torch.worker``).

Why not ``multiprocessing``: its spawn method runs the caller's main module again in the child, which fails
for a user's script without an ``if __name__ == "__main__"`` guard, and fork is unsafe once torch has started
its threads. A child started here imports only lsi_tools.

Protocol: pickles over the child's stdin and stdout. The first object in is the job, ``("module:function",
kwargs)`` naming a function of lsi_tools that is called as ``function(recv, **kwargs)``; ``recv()`` reads the
next object the caller sends (the refit reads the selection's verdict after every epoch). The last object out
is ``("ok", value)`` or ``("error", message)``. A job that reads nothing more calls ``stop_when_input_closes``:
when its stdin closes early (the caller failed or was killed), the child stops and removes whatever it was
writing.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import pickle
import queue
import signal
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import lsi_tools
from lsi_tools.core.errors import LsiError


class Child:
    """A worker process running one job. ``send`` never blocks the caller (a writer thread feeds the pipe,
    so the first, large message does not wait for the child's imports); ``result`` waits for the answer."""

    def __init__(self, target: str, label: str | None = None, **kwargs: Any) -> None:
        env = dict(os.environ)
        here = str(Path(lsi_tools.__file__).resolve().parent.parent)  # the child imports this very lsi_tools
        env["PYTHONPATH"] = os.pathsep.join(p for p in (here, env.get("PYTHONPATH")) if p)
        self._err = tempfile.TemporaryFile()
        self.label = label or target
        # -P: not the current folder first on sys.path (a folder named lsi_tools there would be imported instead)
        self.proc = subprocess.Popen([sys.executable, "-P", "-m", "lsi_tools.torch.worker"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=self._err, env=env)
        self._out: queue.Queue[Any] = queue.Queue()
        self._writer = threading.Thread(target=self._write, daemon=True)
        self._writer.start()
        self.send((target, kwargs))

    def _write(self) -> None:
        pipe = self.proc.stdin
        assert pipe is not None
        try:
            while (obj := self._out.get()) is not None:
                pickle.dump(obj, pipe, protocol=pickle.HIGHEST_PROTOCOL)
                pipe.flush()
        except (OSError, ValueError):  # the child is gone; result() says why
            pass
        finally:
            with contextlib.suppress(OSError):
                pipe.close()

    def send(self, obj: Any) -> None:
        self._out.put(obj)

    def result(self) -> Any:
        """The job's value; LsiError with the child's message (or its exit code and last stderr line)."""
        assert self.proc.stdout is not None
        try:
            kind, value = pickle.load(self.proc.stdout)
        except (EOFError, OSError, ValueError, pickle.UnpicklingError):  # ValueError: closed already
            code = self.proc.wait()
            kind, value = "error", f"it ended with exit code {code}{self._last_error_line()}"
        if kind != "ok":
            raise LsiError(f"the {self.label} in a second process failed: {value}")
        return value

    def _last_error_line(self) -> str:
        with contextlib.suppress(OSError, ValueError):
            self._err.seek(0)
            lines = [ln.strip() for ln in self._err.read().decode("utf-8", "replace").splitlines() if ln.strip()]
            if lines:
                return f" ({lines[-1][:200]})"
        return ""

    def alive(self) -> bool:
        return self.proc.poll() is None

    def close(self) -> None:
        """End the child (its stdin closes, so a job still running stops; its answer pipe closes, so one
        blocked writing an answer nobody reads stops too) and wait for it."""
        self._out.put(None)
        self._writer.join(5)
        if self.proc.stdout is not None:  # (the stderr file stays readable for result(); it goes with self)
            with contextlib.suppress(OSError):
                self.proc.stdout.close()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


class _Stop(BaseException):  # not an Exception: no broad `except Exception` may swallow it
    pass


def _stop(_signum: int, _frame: object) -> None:
    raise _Stop


def stop_when_input_closes(recv: Callable[[], Any]) -> None:
    """For a job that reads nothing more: a thread waits on the caller's pipe, and its closing (the caller
    failed, was interrupted or killed) sends SIGTERM to this process, so the main thread unwinds through its
    cleanup. The caller closes the pipe only after it has read the answer."""

    def watch() -> None:
        with contextlib.suppress(BaseException):
            while True:
                recv()
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, daemon=True).start()


def _job(target: str) -> Callable[..., Any]:
    module, _, name = target.partition(":")
    if not module.startswith("lsi_tools.") or not name.isidentifier():
        raise LsiError(f"unknown job {target!r}")
    func = getattr(importlib.import_module(module), name, None)
    if not callable(func):
        raise LsiError(f"unknown job {target!r}")
    return func  # type: ignore[no-any-return]


def main() -> int:
    from lsi_tools.core.atomic import remove_live

    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr  # nothing but answers may reach the answer pipe
    for s in (signal.SIGTERM, signal.SIGHUP, signal.SIGINT):
        signal.signal(s, _stop)
    answer: tuple[str, Any]
    try:
        target, kwargs = pickle.load(stdin)
        answer = ("ok", _job(target)(lambda: pickle.load(stdin), **kwargs))
    except (_Stop, EOFError, BrokenPipeError, KeyboardInterrupt):
        remove_live()
        return 1  # the caller is gone or stopped us: nobody reads an answer
    except LsiError as e:
        answer = ("error", str(e))
    except Exception as e:  # noqa: BLE001 - any failure reaches the caller as one line
        answer = ("error", f"{type(e).__name__}: {e}")
    finally:
        remove_live()
    with contextlib.suppress(OSError):
        pickle.dump(answer, stdout, protocol=pickle.HIGHEST_PROTOCOL)
        stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
