"""Stopping a campaign: SIGINT, SIGTERM or SIGHUP to the campaign's process stop it without starting another
trial (`StopRequest`).

Each trial in flight ends in its run's own safe stop (the workers are told through a shared flag polled
between ticks, and SIGTERM/SIGHUP are forwarded to them, which the runner answers with the safe stop,
`PoolWorkers`), its result is collected and the campaign ends `interrupted`. A worker never outlives its
parent: on Linux the kernel sends it SIGTERM when the parent dies (`PR_SET_PDEATHSIG`), elsewhere a thread
watches the parent's pid; either way the trial in flight ends in its safe stop and the process exits
(`init_worker` for a local worker, `dask_worker_setup` for a Dask worker).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from cell.stop_signals import reason_for, take_pending

STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))
# The reasons of a run ended by a signal or by its campaign's stop (`cell.runner` gives the first three):
# such a trial did not run to its end, and `--resume` runs it again.
PARENT_DIED = "signal:parent_died"
CAMPAIGN_STOPPED = "campaign_stopped"
STOP_GRACE_S = 120.0  # after a stop, how long trials in flight get to end in their safe stop


def interrupted_reason(reason: str | None) -> bool:
    """Whether a trial's reason says it was stopped from outside (a signal, its campaign) before its end."""
    return bool(reason) and (reason == "operator_abort" or reason == CAMPAIGN_STOPPED
                             or str(reason).startswith("signal:"))


def is_complete(result: dict[str, Any]) -> bool:
    """A trial that ran to its own end (whatever its outcome); one stopped from outside is not."""
    return not result.get("interrupted") and not result.get("skipped") and not interrupted_reason(result.get("reason"))


_STOP_CODES = {0: None, -1: CAMPAIGN_STOPPED, -2: PARENT_DIED}


class WorkerState:
    """A worker process's view of its campaign: why to stop (a signal, the parent's flag, the parent's death)
    and whether a trial is running."""

    def __init__(self) -> None:
        self.parent_pid: int | None = None
        self.shared: Any = None  # the parent's stop flag: 0, a signal number, or a _STOP_CODES key
        self.reason: str | None = None
        self.in_trial = False
        self.parent_dead = False

    def stop_reason(self) -> str | None:
        """Polled by the run between ticks (`Run(should_abort=...)`): a reason once the trial must stop."""
        if self.reason is not None:
            return self.reason
        code = int(self.shared.value) if self.shared is not None else 0
        if code:
            return _STOP_CODES[code] if code in _STOP_CODES else reason_for(code)
        return None

    def check_parent(self) -> bool:
        """True (and the stop reason set) once the parent has died: this process is an orphan."""
        if self.parent_pid is not None and os.getppid() != self.parent_pid:
            self.parent_dead = True
            self.reason = self.reason or PARENT_DIED
        return self.parent_dead


WORKER = WorkerState()


def _on_worker_signal(signum: int, frame: Any) -> None:
    """A stop signal between trials (the runner has its own handlers while a run executes): no trial starts
    after it; an orphan exits at once, otherwise the process waits for the pool's shutdown."""
    WORKER.reason = WORKER.reason or reason_for(signum)
    if WORKER.check_parent() and not WORKER.in_trial:
        os._exit(0)


def _set_parent_death_signal() -> bool:
    """Linux: have the kernel send SIGTERM to this process when its parent dies. False where unavailable."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return int(libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)) == 0  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return False


def _watch_parent(interval_s: float = 0.5) -> None:
    """Where there is no PR_SET_PDEATHSIG: a thread polls the parent's pid; an orphan stops its trial (the run
    polls the reason) and exits as soon as no trial runs."""

    def watch() -> None:
        while not WORKER.check_parent():
            time.sleep(interval_s)
        while WORKER.in_trial:
            time.sleep(0.05)
        os._exit(0)

    threading.Thread(target=watch, name="campaign-parent-watch", daemon=True).start()


def init_worker(parent_pid: int, shared: Any) -> None:
    """The initializer of a campaign's worker process: signal handlers, and no life beyond the parent's."""
    WORKER.parent_pid, WORKER.shared = parent_pid, shared
    if threading.current_thread() is threading.main_thread():
        for signum in STOP_SIGNALS:
            signal.signal(signum, _on_worker_signal)
        if hasattr(signal, "pthread_sigmask"):
            signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
    if not _set_parent_death_signal():
        _watch_parent()
    if WORKER.check_parent():  # the parent died before the death signal was armed
        os._exit(0)


class StopRequest:
    """Why (and since when) a campaign is stopping: a signal to the campaign's process, or a worker's.

    `installed()` sets the handlers of SIGINT, SIGTERM and SIGHUP (main thread only) for as long as it is
    entered; a handler only records the signal (the engines act on it at their next poll)."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.reason: str | None = None
        self.since: float | None = None

    @property
    def requested(self) -> bool:
        return self.reason is not None

    def request(self, reason: str, signum: int | None = None) -> None:
        if self.reason is None:
            self.reason, self.signum, self.since = reason, signum, time.monotonic()

    def code(self) -> int:
        """The value of the workers' shared flag."""
        if self.signum is not None:
            return int(self.signum)
        return -1 if self.reason is not None else 0

    def overdue(self) -> bool:
        return self.since is not None and time.monotonic() - self.since > STOP_GRACE_S

    def _handler(self, signum: int, frame: Any) -> None:
        self.request(reason_for(signum), signum)

    def installed(self) -> Any:
        @contextlib.contextmanager
        def handlers() -> Any:
            previous: dict[int, Any] = {}
            try:
                if threading.current_thread() is threading.main_thread():
                    for signum in STOP_SIGNALS:
                        previous[signum] = signal.signal(signum, self._handler)
                    early = take_pending()  # a signal while the command was starting
                    if early is not None:
                        self.request(reason_for(early), early)
                yield self
            finally:
                for signum, old in previous.items():
                    signal.signal(signum, old)

        return handlers()


FORWARDED = tuple(s for s in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s is not None)


@contextlib.contextmanager
def stop_signals_blocked_for_new_workers() -> Any:
    """While worker processes start: SIGINT, SIGTERM and SIGHUP blocked here for the few milliseconds of the
    spawn, so that a worker starts with them blocked (the mask is kept across exec) until its initializer has
    installed its handlers and unblocks them. A signal meanwhile waits instead of killing a worker that is
    still importing (a Ctrl-C was a KeyboardInterrupt traceback there, a forwarded SIGTERM a dead worker:
    a broken pool). Nothing is lost here either: a signal to the campaign in that moment is delivered when
    the mask is restored. The resource tracker is started first: starting it unblocks SIGINT and SIGTERM."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    from multiprocessing import resource_tracker

    resource_tracker.ensure_running()
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


class PoolWorkers:
    """What the parent does to a pool's workers when the campaign stops: raise the shared flag (every worker
    polls it between ticks and before a trial), forward SIGTERM/SIGHUP (which the runner answers with the safe
    stop; the terminal's SIGINT reaches the whole process group by itself), and at last kill."""

    def __init__(self, pool: ProcessPoolExecutor, shared: Any) -> None:
        self.pool, self.shared, self.told = pool, shared, False

    def pids(self) -> list[int]:
        try:
            return list(getattr(self.pool, "_processes", None) or {})  # ProcessPoolExecutor's {pid: process}
        except RuntimeError:  # changed size while copied
            return []

    def tell(self, stop: StopRequest) -> None:
        if self.told:
            return
        self.told = True
        self.shared.value = stop.code()
        if stop.signum is not None and stop.signum in FORWARDED:
            self._send(stop.signum)

    def kill(self) -> None:
        self._send(getattr(signal, "SIGKILL", signal.SIGTERM))

    def _send(self, signum: int) -> None:
        for pid in self.pids():
            with contextlib.suppress(OSError):  # gone already
                os.kill(pid, signum)


def dask_worker_setup(parent_pid: int | None) -> None:
    """On each Dask worker (its event loop), as the campaign starts: no stop left from an earlier campaign
    (an existing cluster's workers outlive campaigns). The workers of the campaign's own local cluster
    (`parent_pid`) also take stop signals as a local worker does (the trial runs on another thread, where
    the runner installs no handler, and polls the reason) and stop their trial when the parent dies; an
    existing cluster's workers keep their own signal handling."""
    WORKER.parent_pid, WORKER.reason, WORKER.parent_dead = parent_pid, None, False
    if parent_pid is not None:
        if threading.current_thread() is threading.main_thread():
            for signum in STOP_SIGNALS:
                signal.signal(signum, _on_worker_signal)
        _defer_dask_orphan_exit()
        if not _set_parent_death_signal():
            _watch_parent()


class _OrphanExit:
    """`os` as `distributed.process` sees it, but for `_exit`: a Dask worker process whose parent died
    (Dask's thread reading the parent-alive pipe calls `os._exit` at once) first lets the trial in flight end
    in its safe stop (it polls the stop reason between ticks), for at most `STOP_GRACE_S`."""

    def __getattr__(self, name: str) -> Any:
        return getattr(os, name)

    @staticmethod
    def _exit(code: int) -> None:
        WORKER.parent_dead = True
        WORKER.reason = WORKER.reason or PARENT_DIED
        deadline = time.monotonic() + STOP_GRACE_S
        while WORKER.in_trial and time.monotonic() < deadline:
            time.sleep(0.05)
        os._exit(code)


def _defer_dask_orphan_exit() -> None:
    """Where `distributed.process` looks up `os._exit` for an orphaned worker, put `_OrphanExit` (a private
    detail of Dask's: where it differs, its immediate exit stays, and the trial in flight is cut short)."""
    try:
        import distributed.process as dask_process
    except ImportError:
        return
    if getattr(dask_process, "os", None) is os:
        dask_process.os = _OrphanExit()  # type: ignore[assignment]


def dask_worker_stop(reason: str) -> None:
    """On each Dask worker, as the campaign stops: its trial in flight stops safely, the queued ones skip."""
    WORKER.reason = WORKER.reason or reason
