"""Campaigns: many assemblies on the simulated cell, for success rate, accuracy and cycle time.

A campaign is a list of `TrialSpec`s (plain, picklable data: the config as a dict, the trial seed, the log
path), run by one function, `run_trial(spec) -> dict`, on either engine:

- `local`: a `ProcessPoolExecutor` over this machine's cores (the default);
- `dask`: a Dask cluster (`dask.distributed`, imported only when asked for): a `LocalCluster` of worker
  processes, or an existing scheduler for campaigns that outgrow one machine. The trial code is the same;
  the logs are written where the worker runs, so a multi-machine cluster needs a shared `--out` folder.

Trial seeds come from the campaign seed through numpy's `SeedSequence` (`trial_seeds`), so a campaign is
reproducible and any of its trials can be re-run alone with `cell run --seed <trial seed>`. A sweep
(`parse_sweep`, `sweep_points`) runs the same trial seeds at every point of a grid of config overrides:
the points are compared on the same initial poses, stains and disturbances.

A trial that raises is recorded with outcome "error" and the exception text; a worker process that dies
takes only its trial with it (the trials it broke are re-run one per process, see `run_local`).
`summarise` turns trial results into the campaign summary (`cell campaign --json`).

Stopping (`StopRequest`): SIGINT, SIGTERM or SIGHUP to the campaign's process stop it without starting
another trial: each trial in flight ends in its run's own safe stop (the workers are told through a shared
flag polled between ticks, and SIGTERM/SIGHUP are forwarded to them, which the runner answers with the safe
stop), its result is collected and the campaign ends `interrupted`. A worker never outlives its parent: on
Linux the kernel sends it SIGTERM when the parent dies (`PR_SET_PDEATHSIG`), elsewhere a thread watches the
parent's pid; either way the trial in flight ends in its safe stop and the process exits.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import math
import multiprocessing
import os
import re
import signal
import sys
import threading
import time
import tomllib
import traceback
import uuid
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cell.config import CellConfig, ConfigError, config_from_dict, with_overrides
from cell.stop_signals import reason_for, take_pending

ERRORS = ("center_um", "depth_um", "attitude_deg")
PAPER_BOUNDS = {"center_um": 3.0, "depth_um": 2.0, "attitude_deg": 0.3}  # the paper's results, the bar
ENGINES = ("local", "dask")
MAX_TRIALS = 100_000  # trials x sweep points of one campaign
STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))
# The reasons of a run ended by a signal or by its campaign's stop (`cell.runner` gives the first three):
# such a trial did not run to its end, and `--resume` runs it again.
PARENT_DIED = "signal:parent_died"
CAMPAIGN_STOPPED = "campaign_stopped"
STOP_GRACE_S = 120.0  # after a stop, how long trials in flight get to end in their safe stop

TrialFn = Callable[["TrialSpec"], dict[str, Any]]
OnResult = Callable[[dict[str, Any]], None]


class CampaignError(ValueError):
    """A campaign that cannot be planned or run as asked (bad sweep, bad worker count, missing engine)."""


@dataclass(frozen=True)
class TrialSpec:
    """One trial: everything a worker needs, as plain data (pickles for a process pool and for Dask)."""

    point: int  # index of the sweep point (0 without a sweep)
    trial: int  # index of the trial within its point
    seed: int  # the trial seed (`cell run --seed` reproduces the trial)
    config: dict[str, Any]  # CellConfig.model_dump(mode="json"), overrides applied
    out: str  # the trial's MCAP log
    faults: tuple[str, ...] = ()
    overrides: dict[str, Any] = field(default_factory=dict)  # the sweep point, for the record


# --- planning ----------------------------------------------------------------------------------


def trial_seeds(seed: int, trials: int) -> list[int]:
    """`trials` distinct trial seeds (uint32), a deterministic function of the campaign seed.

    The first n seeds of a campaign are the same whatever its length, so a longer campaign extends a shorter.
    """
    if seed < 0:
        raise CampaignError(f"campaign seed must be >= 0, got {seed}")
    words = trials
    while True:
        drawn = np.random.SeedSequence(seed).generate_state(words, dtype=np.uint32).tolist()
        seeds = list(dict.fromkeys(int(v) for v in drawn))[:trials]  # distinct, in order (a prefix of a longer draw)
        if len(seeds) == trials:
            break
        words += trials - len(seeds)  # a collision (rare): draw a few more words
    return seeds


def _split_values(text: str) -> list[str]:
    """Split on commas outside quotes and brackets (so `"a,b"` and `[1, 2]` stay whole)."""
    parts: list[str] = []
    current: list[str] = []
    depth, quote = 0, ""
    for char in text:
        if quote:
            if char == quote:
                quote = ""
        elif char in "\"'":
            quote = char
        elif char in "[{":
            depth += 1
        elif char in "]}":
            depth -= 1
        elif char == "," and depth == 0:
            parts.append("".join(current).strip())
            current = []
            continue
        current.append(char)
    parts.append("".join(current).strip())
    return parts


def parse_scalar(text: str) -> Any:
    """A sweep value as a TOML value (`0.1`, `3`, `true`, `"x"`, `[1, 2]`); a bare word is a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_.\-/]*", text):
            return text  # e.g. run.profile=paper,optimised
        raise CampaignError(f"sweep value {text!r} is not a TOML value (quote strings: '\"{text}\"')") from None


def parse_sweep(text: str) -> tuple[str, list[Any]]:
    """`key=v1,v2,...` -> (dotted key, values)."""
    key, sep, values = text.partition("=")
    key = key.strip()
    if not sep or not key or not values.strip():
        raise CampaignError(f"--sweep expects key=v1,v2,... (e.g. control.centre.kp=0.04,0.05), got {text!r}")
    items = _split_values(values)
    if any(not item for item in items):
        raise CampaignError(f"--sweep {key}: empty value in {values!r}")
    return key, [parse_scalar(item) for item in items]


def sweep_points(sweeps: Sequence[tuple[str, Sequence[Any]]]) -> list[dict[str, Any]]:
    """The grid of several sweeps (their product, first key varying slowest); [{}] without a sweep."""
    keys = [key for key, _ in sweeps]
    duplicated = sorted(k for k, n in Counter(keys).items() if n > 1)
    if duplicated:
        raise CampaignError(f"--sweep: key {duplicated[0]!r} given more than once (list all its values in one)")
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(v for _, v in sweeps))]


def point_label(overrides: dict[str, Any]) -> str:
    """`key=value key=value`, or `default` for the point without overrides."""
    return " ".join(f"{k}={_toml_text(v)}" for k, v in overrides.items()) or "default"


def _toml_text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return value
    return str(value)


def plan_campaign(config: CellConfig, seed: int, trials: int, out: Path, *,
                  sweeps: Sequence[tuple[str, Sequence[Any]]] = (), faults: Sequence[str] = ()) -> list[TrialSpec]:
    """The trials of a campaign, every sweep point validated up front (ConfigError names a bad key/value).

    Logs: `out/trial-<i>-seed<s>.mcap`; with a sweep, `out/point-<k>/trial-....mcap` per point.
    """
    if trials < 1:
        raise CampaignError(f"--trials must be at least 1, got {trials}")
    n_points = math.prod(len(values) for _, values in sweeps)
    if trials * n_points > MAX_TRIALS:
        grid = f" x {n_points} sweep points" if sweeps else ""
        raise CampaignError(f"--trials {trials}{grid} is {trials * n_points} trials; a campaign runs at most "
                            f"{MAX_TRIALS}")
    seeds = trial_seeds(seed, trials)
    points = sweep_points(sweeps)
    width = max(3, len(str(trials - 1)))
    specs = []
    for k, overrides in enumerate(points):
        try:
            point_config = with_overrides(config, overrides) if overrides else config
        except ConfigError as error:
            raise ConfigError(f"--sweep {point_label(overrides)}: {error}") from None
        data = point_config.model_dump(mode="json")
        folder = out / f"point-{k:02d}" if sweeps else out
        for i, trial_seed in enumerate(seeds):
            specs.append(TrialSpec(k, i, trial_seed, data, str(folder / f"trial-{i:0{width}d}-seed{trial_seed}.mcap"),
                                   tuple(faults), dict(overrides)))
    return specs


# --- one trial ---------------------------------------------------------------------------------

# py_trees' blackboard is global to a process: trials in one process (a Dask worker with several threads)
# must run one at a time.
_TRIAL_LOCK = threading.Lock()


def _identity(spec: TrialSpec) -> dict[str, Any]:
    return {"point": spec.point, "trial": spec.trial, "seed": spec.seed, "overrides": spec.overrides,
            "log": spec.out}


def error_result(spec: TrialSpec, error: BaseException, wall_time_s: float = 0.0, *,
                 detail: str = "") -> dict[str, Any]:
    """The record of a trial that raised (or whose worker died): outcome "error" and the exception text."""
    return {**_identity(spec), "outcome": "error", "reason": f"error:{type(error).__name__}",
            "error": f"{type(error).__name__}: {error}", "traceback": detail, "failed_leaf": None,
            "ticks": 0, "sim_time_s": 0.0, "wall_time_s": round(wall_time_s, 3), "stages": {}, "measured": {},
            "truth": None}


def run_trial(spec: TrialSpec) -> dict[str, Any]:
    """Run one trial and return its result as JSON-ready data; never raises for a failing trial.

    The same function runs in a local worker process and on a Dask worker.
    """
    from cell.runner import run_assembly

    start = time.perf_counter()
    with _TRIAL_LOCK:
        cpu_start = time.thread_time()
        try:
            config = config_from_dict(spec.config, f"trial {spec.trial} config")
            result = run_assembly(config, spec.seed, Path(spec.out), faults=list(spec.faults),
                                  should_abort=_WORKER.stop_reason)
        except Exception as error:  # noqa: BLE001 - a trial that raises is a result, not a campaign crash
            return error_result(spec, error, time.perf_counter() - start, detail=traceback.format_exc())
        cpu_s = time.thread_time() - cpu_start  # the trial's thread only (not a Dask worker's own threads)
    return {**result.to_json(), **_identity(spec), "cpu_time_s": round(cpu_s, 3)}


# --- stopping ----------------------------------------------------------------------------------


def interrupted_reason(reason: str | None) -> bool:
    """Whether a trial's reason says it was stopped from outside (a signal, its campaign) before its end."""
    return bool(reason) and (reason == "operator_abort" or reason == CAMPAIGN_STOPPED
                             or str(reason).startswith("signal:"))


def is_complete(result: dict[str, Any]) -> bool:
    """A trial that ran to its own end (whatever its outcome); one stopped from outside is not."""
    return not result.get("interrupted") and not result.get("skipped") and not interrupted_reason(result.get("reason"))


_STOP_CODES = {0: None, -1: CAMPAIGN_STOPPED, -2: PARENT_DIED}


class _WorkerState:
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


_WORKER = _WorkerState()


def _on_worker_signal(signum: int, frame: Any) -> None:
    """A stop signal between trials (the runner has its own handlers while a run executes): no trial starts
    after it; an orphan exits at once, otherwise the process waits for the pool's shutdown."""
    _WORKER.reason = _WORKER.reason or reason_for(signum)
    if _WORKER.check_parent() and not _WORKER.in_trial:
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
        while not _WORKER.check_parent():
            time.sleep(interval_s)
        while _WORKER.in_trial:
            time.sleep(0.05)
        os._exit(0)

    threading.Thread(target=watch, name="campaign-parent-watch", daemon=True).start()


def _init_worker(parent_pid: int, shared: Any) -> None:
    """The initializer of a campaign's worker process: signal handlers, and no life beyond the parent's."""
    _WORKER.parent_pid, _WORKER.shared = parent_pid, shared
    if threading.current_thread() is threading.main_thread():
        for signum in STOP_SIGNALS:
            signal.signal(signum, _on_worker_signal)
        if hasattr(signal, "pthread_sigmask"):
            signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
    if not _set_parent_death_signal():
        _watch_parent()
    if _WORKER.check_parent():  # the parent died before the death signal was armed
        os._exit(0)


def _skipped(spec: TrialSpec, reason: str) -> dict[str, Any]:
    return {**_identity(spec), "skipped": True, "reason": reason}


def _in_worker(trial_fn: TrialFn, spec: TrialSpec) -> dict[str, Any]:
    """A trial in a worker process; not started once the campaign is stopping (a "skipped" marker instead).

    A signal during the trial ends it in its run's safe stop (the runner's handlers, or the stop reason it
    polls): the result comes back as usual, and this process starts no further trial. An orphan exits after
    its trial's safe stop (nobody is left to take the result)."""
    reason = _WORKER.stop_reason()
    if reason is not None:
        return _skipped(spec, reason)
    _WORKER.in_trial = True
    try:
        result = trial_fn(spec)
    except KeyboardInterrupt:  # a SIGINT with Python's default handler in place
        _WORKER.reason = _WORKER.reason or "operator_abort"
        result = {**error_result(spec, KeyboardInterrupt("interrupted")), "interrupted": True}
    finally:
        _WORKER.in_trial = False
    if interrupted_reason(result.get("reason")):
        _WORKER.reason = _WORKER.reason or str(result["reason"])
    if _WORKER.check_parent():
        os._exit(0)
    return result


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


# --- engines -----------------------------------------------------------------------------------


def default_workers(trials: int) -> int:
    """min(usable cores, trials)."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(cores, trials))


def _mp_context() -> Any:
    # spawn: workers start clean (no forked locks of the progress bar's thread), as on macOS and Windows
    return multiprocessing.get_context("spawn")


FORWARDED = tuple(s for s in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s is not None)


def run_local(specs: Sequence[TrialSpec], workers: int, on_result: OnResult | None = None,
              trial_fn: TrialFn = run_trial, stop: StopRequest | None = None) -> list[dict[str, Any]]:
    """Run the trials on a local process pool of `workers` processes; results in completion order.

    A worker that dies (a crash in native code, the OOM killer) breaks the pool: the trials it took down are
    re-run one per fresh process, so the one that kills its process is recorded as an error and the others
    complete. Once `stop` is requested no trial starts; those in flight end in their safe stop.
    """
    stop = stop or StopRequest()
    results: list[dict[str, Any]] = []

    def record(result: dict[str, Any]) -> None:
        results.append(result)
        if on_result is not None:
            on_result(result)

    broken: list[TrialSpec] = []
    context = _mp_context()
    shared = context.RawValue("i", 0)
    with _pool(max(1, min(workers, len(specs))), context, shared) as pool:
        futures: dict[Future[dict[str, Any]], TrialSpec] = {}
        for i, spec in enumerate(specs):
            if stop.requested:
                break
            with _sigint_ignored_by_new_workers() if i < workers else contextlib.nullcontext():
                futures[pool.submit(_in_worker, trial_fn, spec)] = spec  # the first ones start the workers
        _collect(futures, record, broken, stop, _Workers(pool, shared))
    for spec in sorted(broken, key=lambda s: (s.point, s.trial)):
        if stop.requested:
            recovered = result_from_log(spec)
            if recovered is not None:
                record(recovered)
            continue
        with _pool(1, context, shared) as alone:
            with _sigint_ignored_by_new_workers():
                lone = {alone.submit(_in_worker, trial_fn, spec): spec}
            again: list[TrialSpec] = []
            _collect(lone, record, again, stop, _Workers(alone, shared))
            for spec_again in again:
                if not stop.requested:
                    record(error_result(spec_again, RuntimeError("the worker process running this trial died")))
    return results


@contextlib.contextmanager
def _sigint_ignored_by_new_workers() -> Any:
    """While worker processes start: SIGINT ignored here for the few milliseconds of the spawn, so that a
    worker starts with it ignored (a disposition kept across exec) until its initializer installs the handler:
    the terminal's Ctrl-C while a worker imports would otherwise be a KeyboardInterrupt traceback there and a
    broken pool."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "SIGINT"):
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _pool(workers: int, context: Any, shared: Any) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_init_worker,
                               initargs=(os.getpid(), shared))


class _Workers:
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


def _collect(futures: dict[Future[dict[str, Any]], TrialSpec], record: OnResult, broken: list[TrialSpec],
             stop: StopRequest | None = None, workers: _Workers | None = None) -> None:
    """Record results as they come; the trials of a broken pool go to `broken`. Once `stop` is requested, the
    trials not started are cancelled (or skipped by their worker) and those in flight are waited for."""
    stop = stop or StopRequest()
    pending = set(futures)
    while pending:
        # a timeout, so that a stop is acted on promptly
        done, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
        for future in done:
            spec = futures[future]
            if future.cancelled():
                continue
            error = future.exception()
            if isinstance(error, BrokenProcessPool):
                broken.append(spec)
            elif error is not None:  # e.g. a result that does not pickle
                record(error_result(spec, error))
            else:
                result = future.result()
                if not result.get("skipped"):
                    record(result)
                if result.get("skipped") or interrupted_reason(result.get("reason")):
                    # a worker was signalled (or told to stop): the campaign stops as if it had been
                    stop.request(str(result.get("reason") or CAMPAIGN_STOPPED))
        if stop.requested:
            for future in pending:
                future.cancel()
            if workers is not None:
                workers.tell(stop)
                if stop.overdue():  # a trial that does not reach its safe stop: its worker is killed
                    workers.kill()
                    for future in pending:
                        if not future.done():
                            record({**error_result(futures[future], RuntimeError(
                                f"the trial did not stop within {STOP_GRACE_S:.0f} s of {stop.reason}")),
                                "interrupted": True})
                    return


def result_from_log(spec: TrialSpec) -> dict[str, Any] | None:
    """A trial's result from its log's run summary (a worker that ended its trial's safe stop but could not
    send the result); None without a complete log."""
    from logs.reader import read_log

    path = Path(spec.out)
    if not path.is_file():
        return None
    try:
        summary = read_log(path, topics={"/run/summary"}).last("/run/summary")
    except Exception:  # noqa: BLE001 - an unreadable log is no result
        return None
    if not summary:
        return None
    summary = {k: v for k, v in summary.items() if k != "tick"}
    return {**summary, **_identity(spec), "from_log": True}


def import_distributed() -> Any:
    """`dask.distributed`, or CampaignError with how to install it."""
    try:
        import dask.distributed as distributed
    except ImportError as error:
        raise CampaignError(
            f"--engine dask needs dask.distributed ({error}); install it with "
            "`pip install 'microcell[distributed]'` (or `pip install 'dask[distributed]'`)") from None
    return distributed


def run_dask(specs: Sequence[TrialSpec], workers: int, on_result: OnResult | None = None,
             trial_fn: TrialFn = run_trial, scheduler: str | None = None,
             stop: StopRequest | None = None) -> list[dict[str, Any]]:
    """Run the trials on Dask: a LocalCluster of `workers` single-threaded worker processes, or the
    cluster of the scheduler at `scheduler` (its workers should run one thread each; trials in one
    process run one at a time). A trial whose worker keeps dying is recorded as an error."""
    distributed = import_distributed()
    import dask

    level = "info" if logging.getLogger().isEnabledFor(logging.INFO) else "warning"  # `cell -v` shows Dask's
    logging.getLogger("distributed").setLevel(level.upper())
    with dask.config.set({"logging.distributed": level}):
        return _run_dask(distributed, specs, workers, on_result, trial_fn, scheduler, stop or StopRequest())


def _dask_worker_setup(parent_pid: int | None) -> None:
    """On each Dask worker (its event loop), as the campaign starts: no stop left from an earlier campaign
    (an existing cluster's workers outlive campaigns). The workers of the campaign's own local cluster
    (`parent_pid`) also take stop signals as a local worker does (the trial runs on another thread, where
    the runner installs no handler, and polls the reason) and stop their trial when the parent dies; an
    existing cluster's workers keep their own signal handling."""
    _WORKER.parent_pid, _WORKER.reason, _WORKER.parent_dead = parent_pid, None, False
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
        _WORKER.parent_dead = True
        _WORKER.reason = _WORKER.reason or PARENT_DIED
        deadline = time.monotonic() + STOP_GRACE_S
        while _WORKER.in_trial and time.monotonic() < deadline:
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


def _dask_worker_stop(reason: str) -> None:
    _WORKER.reason = _WORKER.reason or reason


def _run_dask(distributed: Any, specs: Sequence[TrialSpec], workers: int, on_result: OnResult | None,
              trial_fn: TrialFn, scheduler: str | None, stop: StopRequest) -> list[dict[str, Any]]:
    cluster = None
    if scheduler is None:
        # ":0": the dashboard (and the scheduler's HTTP routes) on a free port, never a clash on 8787
        cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                           dashboard_address=":0")
        client = distributed.Client(cluster)
    else:
        client = distributed.Client(scheduler)
    results: list[dict[str, Any]] = []
    futures: dict[Any, TrialSpec] = {}
    told = False
    try:
        client.run(_dask_worker_setup, os.getpid() if cluster is not None else None)
        token = uuid.uuid4().hex[:8]
        futures = {client.submit(_in_worker, trial_fn, spec, key=f"trial-{token}-{spec.point}-{spec.trial}",
                                 pure=False): spec for spec in specs}
        pending = set(futures)
        while pending:
            if stop.requested and not told:
                told = True
                client.run(_dask_worker_stop, stop.reason)  # trials in flight stop safely, queued ones skip
            if stop.requested and stop.overdue():
                client.cancel(list(pending))
                break
            try:
                done = distributed.wait(list(pending), timeout=0.5, return_when="FIRST_COMPLETED").done
            except (TimeoutError, distributed.TimeoutError):
                continue
            for future in done:
                pending.discard(future)
                spec = futures[future]
                try:
                    result = future.result()
                except Exception as error:  # noqa: BLE001 - a killed worker (KilledWorker) or a lost result
                    result = error_result(spec, error)
                if result.get("skipped") or interrupted_reason(result.get("reason")):
                    stop.request(str(result.get("reason") or CAMPAIGN_STOPPED))
                if result.get("skipped"):
                    continue
                results.append(result)
                if on_result is not None:
                    on_result(result)
    except BaseException:
        client.cancel(list(futures))
        raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return results


@dataclass
class CampaignRun:
    """The trial results of a campaign (ordered by point, then trial) and how it ran."""

    results: list[dict[str, Any]]
    specs: list[TrialSpec]
    engine: str
    workers: int
    wall_time_s: float
    interrupted: bool = False
    stop_reason: str | None = None
    resumed: int = 0  # trials taken from an earlier, interrupted run of the campaign (`--resume`)


def run_campaign(specs: Sequence[TrialSpec], *, engine: str = "local", workers: int | None = None,
                 on_result: OnResult | None = None, scheduler: str | None = None,
                 trial_fn: TrialFn = run_trial, stop: StopRequest | None = None) -> CampaignRun:
    """Run planned trials on an engine. A stop (SIGINT, SIGTERM, SIGHUP; handlers installed here unless the
    caller passes its own `stop`) ends it: no trial starts, those in flight end in their safe stop, the
    trials done so far are kept (interrupted)."""
    if engine not in ENGINES:
        raise CampaignError(f"unknown engine {engine!r} (choose from {', '.join(ENGINES)})")
    workers = default_workers(len(specs)) if workers is None else workers
    if workers < 1:
        raise CampaignError(f"--workers must be at least 1, got {workers}")
    if engine == "dask":
        import_distributed()  # fail before starting anything
    start = time.perf_counter()
    results: list[dict[str, Any]] = []

    def record(result: dict[str, Any]) -> None:
        results.append(result)
        if on_result is not None:
            on_result(result)

    own = stop is None
    stop = stop or StopRequest()
    with stop.installed() if own else contextlib.nullcontext(stop):
        try:
            if not specs:
                pass
            elif engine == "dask":
                run_dask(specs, workers, record, trial_fn, scheduler, stop)
            else:
                run_local(specs, workers, record, trial_fn, stop)
        except KeyboardInterrupt:  # not on the main thread (no handlers), or before they were in place
            stop.request("operator_abort")
    results.sort(key=lambda r: (r["point"], r["trial"]))
    return CampaignRun(results, list(specs), engine, workers, time.perf_counter() - start, stop.requested,
                       stop.reason)


# --- the summary -------------------------------------------------------------------------------


def _stats(values: Iterable[float], *, absolute: bool = True) -> dict[str, float | None]:
    a = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if absolute:
        a = np.abs(a)
    if a.size == 0:
        return {"mean": None, "p95": None, "max": None, "n": 0}
    return {"mean": float(a.mean()), "p95": float(np.percentile(a, 95)), "max": float(a.max()), "n": int(a.size)}


def failure_key(result: dict[str, Any]) -> str:
    """What a failure is counted under: its reason (`match_untrusted`, `fault:ltmi:dropout`, `error:...`)."""
    return str(result.get("reason") or result.get("outcome") or "unknown")


def summarise(results: Sequence[dict[str, Any]], *, campaign_wall_s: float | None = None,
              workers: int | None = None) -> dict[str, Any]:
    """The summary of a set of trials (one sweep point, or all of them).

    Errors are absolute values over the successful trials (a trial that did not assemble has no error to
    speak of); cycle and stage times likewise. Wall time covers every trial.
    """
    ok = [r for r in results if r.get("outcome") == "success"]
    failed = [r for r in results if r.get("outcome") != "success"]
    by_reason = Counter(failure_key(r) for r in failed)
    truth = {k: _stats(float(r["truth"][k]) for r in ok if r.get("truth") and k in r["truth"]) for k in ERRORS}
    measured = {k: _stats(float(r["measured"][k]) for r in ok if k in (r.get("measured") or {})) for k in ERRORS}
    within = sum(all(r.get("truth") and abs(float(r["truth"].get(k, math.inf))) <= bound
                     for k, bound in PAPER_BOUNDS.items()) for r in ok)
    stage_names: list[str] = []
    for r in ok:
        stage_names += [s for s in r.get("stages", {}) if s not in stage_names]
    stages = {s: _stats((float(r["stages"].get(s, 0.0)) for r in ok), absolute=False) for s in stage_names}
    # Cycle time: until A is released and the sucker lifted (the final inspection comes after it).
    cycle = _stats((float(r.get("cycle_time_s") or r["sim_time_s"]) for r in ok), absolute=False)
    wall = _stats((float(r.get("wall_time_s", 0.0)) for r in results), absolute=False)
    summary: dict[str, Any] = {
        "trials": len(results),
        "successes": len(ok),
        "success_rate": len(ok) / len(results) if results else None,
        "outcomes": dict(Counter(str(r.get("outcome")) for r in results)),
        "failures_by_reason": dict(by_reason.most_common()),
        "failures": [{"point": r.get("point"), "trial": r.get("trial"), "seed": r.get("seed"),
                      "outcome": r.get("outcome"), "reason": r.get("reason"), "failed_leaf": r.get("failed_leaf"),
                      "error": r.get("error"), "log": r.get("log")} for r in failed],
        "truth": truth,
        "truth_mean": {k: truth[k]["mean"] for k in ERRORS},
        "truth_p95": {k: truth[k]["p95"] for k in ERRORS},
        "truth_max": {k: truth[k]["max"] for k in ERRORS},
        "measured": measured,
        "paper_bounds": dict(PAPER_BOUNDS),
        "within_paper_bounds": within,
        "collisions": sum(int((r.get("truth") or {}).get("collisions", 0) or 0) for r in results),
        "released_uncured": sum(bool((r.get("truth") or {}).get("released_uncured")) for r in results),
        "cycle_time_s": cycle,
        "cycle_time_s_mean": cycle["mean"],
        "cycle_time_s_p95": cycle["p95"],
        "stages_s": stages,
        "wall_time_per_trial_s": wall,
    }
    if campaign_wall_s is not None:
        summary["campaign_wall_s"] = campaign_wall_s
        summary["trials_per_wall_minute"] = 60.0 * len(results) / campaign_wall_s if campaign_wall_s > 0 else None
    if workers is not None:
        summary["workers"] = workers
    return summary


def campaign_summary(run: CampaignRun, *, seed: int, out: Path, sweeps: Sequence[tuple[str, Sequence[Any]]] = (),
                     profile: str | None = None) -> dict[str, Any]:
    """The whole campaign: the pooled summary at the top level, one summary per sweep point in `points`."""
    summary = summarise(run.results, campaign_wall_s=run.wall_time_s, workers=run.workers)
    if run.resumed and run.wall_time_s > 0:  # the trials run now, not those kept from before
        summary["trials_per_wall_minute"] = 60.0 * (len(run.results) - run.resumed) / run.wall_time_s
    points = sweep_points(sweeps)
    per_point = []
    for k, overrides in enumerate(points):
        mine = [r for r in run.results if r["point"] == k]
        per_point.append({"point": k, "label": point_label(overrides), "overrides": overrides,
                          "log_dir": str(out / f"point-{k:02d}") if sweeps else str(out), **summarise(mine)})
    return {
        "seed": seed, "engine": run.engine, "profile": profile, "out": str(out),
        "trials_planned": len(run.specs), "interrupted": run.interrupted, "stop_reason": run.stop_reason,
        "trials_resumed": run.resumed,
        "sweep": {key: list(values) for key, values in sweeps},
        "trial_seeds": [spec.seed for spec in run.specs if spec.point == 0],
        **summary,
        "points": per_point,
    }
