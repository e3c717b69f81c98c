"""One trial of a campaign: `run_trial(spec) -> dict`, the same function on either engine.

A trial that raises is recorded with outcome "error" and the exception text (`error_result`). In a worker
process a trial runs inside `in_worker`, which starts no trial once the campaign is stopping
(`cell.campaign_stop`). `result_from_log` recovers a trial's result from its log's run summary.
"""

from __future__ import annotations

import os
import threading
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from cell.campaign_plan import TrialSpec
from cell.campaign_stop import WORKER, interrupted_reason
from cell.config import config_from_dict

TrialFn = Callable[["TrialSpec"], dict[str, Any]]
OnResult = Callable[[dict[str, Any]], None]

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
                                  should_abort=WORKER.stop_reason)
        except Exception as error:  # noqa: BLE001 - a trial that raises is a result, not a campaign crash
            return error_result(spec, error, time.perf_counter() - start, detail=traceback.format_exc())
        cpu_s = time.thread_time() - cpu_start  # the trial's thread only (not a Dask worker's own threads)
    return {**result.to_json(), **_identity(spec), "cpu_time_s": round(cpu_s, 3)}


def _skipped(spec: TrialSpec, reason: str) -> dict[str, Any]:
    return {**_identity(spec), "skipped": True, "reason": reason}


def in_worker(trial_fn: TrialFn, spec: TrialSpec) -> dict[str, Any]:
    """A trial in a worker process; not started once the campaign is stopping (a "skipped" marker instead).

    A signal during the trial ends it in its run's safe stop (the runner's handlers, or the stop reason it
    polls): the result comes back as usual, and this process starts no further trial. An orphan exits after
    its trial's safe stop (nobody is left to take the result)."""
    reason = WORKER.stop_reason()
    if reason is not None:
        return _skipped(spec, reason)
    WORKER.in_trial = True
    try:
        result = trial_fn(spec)
    except KeyboardInterrupt:  # a SIGINT with Python's default handler in place
        WORKER.reason = WORKER.reason or "operator_abort"
        result = {**error_result(spec, KeyboardInterrupt("interrupted")), "interrupted": True}
    finally:
        WORKER.in_trial = False
    if interrupted_reason(result.get("reason")):
        WORKER.reason = WORKER.reason or str(result["reason"])
    if WORKER.check_parent():
        os._exit(0)
    return result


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
