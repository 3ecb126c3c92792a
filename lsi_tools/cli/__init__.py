"""The ``lsi`` command. This package is the only code that prints, draws progress bars or picks exit codes.

Exit codes: 0 ok, 1 the data or a check failed (one clear line naming file and line), 2 bad usage, 128 + the
signal's number when SIGINT (130), SIGTERM (143) or SIGHUP (129) stopped the run.

``main`` (the console script and ``python -m lsi_tools.cli``) lives in this module, which imports nothing but the
standard library on purpose: the first thing it does is block the stop signals, THEN it loads numpy, pyarrow and
rich (``cli._app``, about half a second) and installs its handler, and only then lets the signals in. A Ctrl-C
during start-up therefore waits and ends the run like one at any later moment: one line, exit 128 + N,
temporaries removed.

The handler records the first signal and raises once (KeyboardInterrupt or ``Terminated``); later ones are only
noted, so a second Ctrl-C cannot cut the clean-up short. A native library may turn the raised exception into an
error of its own (pyarrow's compute argument packing catches it and raises TypeError): whatever a run ends
with, a recorded signal is what gets reported. The command modules are listed in ``cli._app.COMMAND_MODULES``.
"""

from __future__ import annotations

import importlib
import signal
import threading
from collections.abc import Sequence
from typing import Any

STOPS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Terminated(BaseException):
    """SIGTERM or SIGHUP: unwinds like Ctrl-C, so every temporary file and folder is removed."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


class _Stop:
    """The signal handler of one run: remembers the first stop signal, raises for it once."""

    def __init__(self) -> None:
        self.signum = 0
        self.armed = True  # False once the run is over: a signal then is only noted, for the report

    def __call__(self, signum: int, _frame: object) -> None:
        if self.signum or not self.armed:
            self.signum = self.signum or signum
            return  # already unwinding or reporting: let that finish
        self.signum = signum
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise Terminated(signum)


def _drain() -> int:
    """Take the stop signals that arrived while blocked at the end of a run (they would otherwise be
    delivered to whatever handler the caller has, after the run's line was printed); returns the first."""
    first = 0
    while (info := signal.sigtimedwait(STOPS, 0)) is not None:
        first = first or info.si_signo
    return first


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``lsi ARGV`` (default ``sys.argv[1:]``) and return its exit code."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        _app = importlib.import_module("lsi_tools.cli._app")  # signals reach the main thread only

        state: dict[str, Any] = {}
        try:
            code = _app.run(argv, state)
        except BaseException as e:  # noqa: BLE001 - report() re-raises what it cannot describe
            return _app.report(e, 0, state, 0)
        return _app.report(None, code, state, 0)
    caller_mask = signal.pthread_sigmask(signal.SIG_BLOCK, STOPS)
    try:
        _app = importlib.import_module("lsi_tools.cli._app")
    except BaseException:
        signal.pthread_sigmask(signal.SIG_SETMASK, caller_mask)
        raise
    return _guarded(_app, argv, caller_mask)


def _guarded(app: Any, argv: Sequence[str] | None, caller_mask: set[int]) -> int:
    stop, state, code, failure = _Stop(), {}, 0, None  # type: ignore[var-annotated]
    old: dict[int, Any] = {}
    try:
        try:
            # a signal the caller ignores (nohup, a background job's SIGINT) stays ignored
            old = {s: signal.signal(s, stop) for s in STOPS if signal.getsignal(s) is not signal.SIG_IGN}
            signal.pthread_sigmask(signal.SIG_SETMASK, caller_mask)  # what came during start-up arrives now
            code = app.run(argv, state)
        finally:
            stop.armed = False  # a plain store: no handler can run between it and the block below
            signal.pthread_sigmask(signal.SIG_BLOCK, STOPS)  # nothing interrupts the report
    except BaseException as e:  # noqa: BLE001 - a signal may arrive as any exception a library wraps it in
        failure = e
    try:
        late = _drain()
        return int(app.report(failure, code, state, stop.signum or (late if late in old else 0)))
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        signal.pthread_sigmask(signal.SIG_SETMASK, caller_mask)


def __getattr__(name: str) -> Any:
    """``build_parser``, ``COMMAND_MODULES`` and the rest of the command's body, loaded on first use."""
    if name.startswith("__") or name == "_app":  # a failed import of _app must not come back here
        raise AttributeError(name)
    try:
        return getattr(importlib.import_module("lsi_tools.cli._app"), name)
    except AttributeError:
        raise AttributeError(f"module 'lsi_tools.cli' has no attribute {name!r}") from None
