"""Signals that end a run: each one asks for the safe stop instead of killing the process mid-motion.

SIGINT (Ctrl-C), SIGTERM (a service manager, `kill`) and SIGHUP (the terminal went away) all request a safe
abort at the end of the current tick; the run then stops, lifts A clear, closes its log and exits 1.
SIGXFSZ (a file-size limit reached) is ignored so that the write fails with an OSError the runner can
answer with the safe stop, rather than the default action killing the process with the UV lamp on.
Handlers can only be installed on the main thread; elsewhere (a Dask worker's thread) nothing changes.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Callable, Iterator
from typing import Any

STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))


def reason_for(signum: int) -> str:
    """The run's abort reason for a signal: Ctrl-C is the operator's abort; the others name themselves."""
    if signum == signal.SIGINT:
        return "operator_abort"
    try:
        return f"signal:{signal.Signals(signum).name}"
    except ValueError:  # a number no Signals member has
        return f"signal:{signum}"


_pending: list[int] = []  # stop signals caught by `catch_early` before a run or campaign took over


def _note_early(signum: int, frame: Any) -> None:
    _pending.append(signum)


def catch_early() -> None:
    """From the CLI's first line: a stop signal that comes while the program is still starting (imports,
    config, devices) is kept for the run or campaign to answer as soon as its own handlers are in."""
    if threading.current_thread() is threading.main_thread():
        for signum in STOP_SIGNALS:
            signal.signal(signum, _note_early)


def release_early() -> None:
    """Give the stop signals their usual actions back (a command with nothing to stop safely), taking the
    one caught early, if any, now."""
    if threading.current_thread() is not threading.main_thread():
        return
    for signum in STOP_SIGNALS:
        signal.signal(signum, signal.default_int_handler if signum == signal.SIGINT else signal.SIG_DFL)
    early = take_pending()
    if early is not None:
        os.kill(os.getpid(), early)


def take_pending() -> int | None:
    """The first stop signal caught early (and forget them all), or None."""
    first = _pending[0] if _pending else None
    _pending.clear()
    return first


@contextlib.contextmanager
def stop_signals(request_abort: Callable[[str], None]) -> Iterator[None]:
    """While inside: SIGINT/SIGTERM/SIGHUP call `request_abort(reason)` (which must only set a flag) and
    SIGXFSZ is ignored; the previous handlers come back on the way out. A signal caught early (see
    `catch_early`) is answered at once."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous: dict[int, Any] = {}

    def handler(signum: int, frame: Any) -> None:
        request_abort(reason_for(signum))

    try:
        for signum in STOP_SIGNALS:
            previous[signum] = signal.signal(signum, handler)
        if hasattr(signal, "SIGXFSZ"):
            previous[signal.SIGXFSZ] = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        early = take_pending()
        if early is not None:
            request_abort(reason_for(early))
        yield
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)
