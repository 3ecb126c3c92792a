"""Training work that runs in a second Python process beside the caller (``python -m lsi_tools.torch.worker``).

Why not ``multiprocessing``: its spawn method runs the caller's main module again in the child, which fails
for a user's script without an ``if __name__ == "__main__"`` guard, and fork is unsafe once torch has started
its threads. A child started here imports only lsi_tools.

Protocol: pickles over the child's stdin and stdout. The first object in is the job, ``(kind, kwargs)``;
a job may read more objects (the refit reads the selection's verdict after every epoch). The last object out
is ``("ok", value)`` or ``("error", message)``. When its stdin closes early (the caller finished, failed or was
killed), the child stops and removes whatever it was writing.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import queue
import signal
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from typing import IO, Any

import lsi_tools
from lsi_tools.core.errors import LsiError


class Child:
    """A worker process running one job. ``send`` never blocks the caller (a writer thread feeds the pipe,
    so the first, large message does not wait for the child's imports); ``result`` waits for the answer."""

    def __init__(self, kind: str, **kwargs: Any) -> None:
        env = dict(os.environ)
        here = str(Path(lsi_tools.__file__).resolve().parent.parent)  # the child imports this very lsi_tools
        env["PYTHONPATH"] = os.pathsep.join(p for p in (here, env.get("PYTHONPATH")) if p)
        self._err = tempfile.TemporaryFile()
        self.kind = kind
        self.proc = subprocess.Popen([sys.executable, "-m", "lsi_tools.torch.worker"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=self._err, env=env)
        self._out: queue.Queue[Any] = queue.Queue()
        self._writer = threading.Thread(target=self._write, daemon=True)
        self._writer.start()
        self.send((kind, kwargs))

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
            raise LsiError(f"the {self.kind} run in a second process failed: {value}")
        return value

    def _last_error_line(self) -> str:
        with contextlib.suppress(OSError, ValueError):
            self._err.seek(0)
            lines = [ln.strip() for ln in self._err.read().decode("utf-8", "replace").splitlines() if ln.strip()]
            if lines:
                return f" ({lines[-1][:200]})"
        return ""

    def close(self) -> None:
        """End the child (its stdin closes, so a job still running stops) and wait for it."""
        self._out.put(None)
        self._writer.join(5)
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        if self.proc.stdout is not None:  # (the stderr file stays readable for result(); it goes with self)
            with contextlib.suppress(OSError):
                self.proc.stdout.close()


class _Stop(BaseException):  # not an Exception: no broad `except Exception` may swallow it
    pass


def _stop(_signum: int, _frame: object) -> None:
    raise _Stop


def _watch(stream: IO[bytes]) -> None:
    """For jobs that read nothing more: the caller closing the pipe early means stop (SIGTERM to ourselves,
    so the main thread unwinds through its cleanup)."""
    with contextlib.suppress(OSError, ValueError):
        while stream.read(65536):
            pass
    os.kill(os.getpid(), signal.SIGTERM)


def _train(stdin: IO[bytes], root: str, split_name: str, cfg: dict[str, Any], path: str, overwrite: bool) -> None:
    from lsi_tools.torch.train import TrainConfig, save_model, train_regressor

    threading.Thread(target=_watch, args=(stdin,), daemon=True).start()
    save_model(path, train_regressor(root, split_name, TrainConfig.from_dict(cfg)), overwrite=overwrite)


def main() -> int:
    from lsi_tools.core.atomic import remove_live

    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr  # nothing but answers may reach the answer pipe
    for s in (signal.SIGTERM, signal.SIGHUP, signal.SIGINT):
        signal.signal(s, _stop)
    answer: tuple[str, Any]
    try:
        kind, kwargs = pickle.load(stdin)
        if kind == "refit":
            from lsi_tools.torch.train import refit_beside

            answer = ("ok", refit_beside(lambda: pickle.load(stdin), **kwargs))
        elif kind == "train":
            _train(stdin, **kwargs)
            answer = ("ok", None)
        else:
            answer = ("error", f"unknown job {kind!r}")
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
