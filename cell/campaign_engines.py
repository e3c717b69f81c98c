"""The engines of a campaign: where its trials run, each by `run_trial` (`cell.campaign_trial`).

- `local`: a `ProcessPoolExecutor` over this machine's cores (the default, `run_local`); a worker process
  that dies takes only its trial with it (the trials it broke are re-run one per process);
- `dask`: a Dask cluster (`dask.distributed`, imported only when asked for, `run_dask`): a `LocalCluster` of
  worker processes, or an existing scheduler for campaigns that outgrow one machine. The trial code is the
  same; the logs are written where the worker runs, so a multi-machine cluster needs a shared `--out`
  folder.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import uuid
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from cell.campaign_plan import CampaignError, TrialSpec
from cell.campaign_stop import (
    CAMPAIGN_STOPPED,
    STOP_GRACE_S,
    PoolWorkers,
    StopRequest,
    dask_worker_setup,
    dask_worker_stop,
    init_worker,
    interrupted_reason,
    stop_signals_blocked_for_new_workers,
)
from cell.campaign_trial import OnResult, TrialFn, error_result, in_worker, result_from_log, run_trial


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
            with stop_signals_blocked_for_new_workers() if i < workers else contextlib.nullcontext():
                futures[pool.submit(in_worker, trial_fn, spec)] = spec  # the first ones start the workers
        _collect(futures, record, broken, stop, PoolWorkers(pool, shared))
    for spec in sorted(broken, key=lambda s: (s.point, s.trial)):
        if stop.requested:
            recovered = result_from_log(spec)
            if recovered is not None:
                record(recovered)
            continue
        with _pool(1, context, shared) as alone:
            with stop_signals_blocked_for_new_workers():
                lone = {alone.submit(in_worker, trial_fn, spec): spec}
            again: list[TrialSpec] = []
            _collect(lone, record, again, stop, PoolWorkers(alone, shared))
            for spec_again in again:
                if not stop.requested:
                    record(error_result(spec_again, RuntimeError("the worker process running this trial died")))
    return results


def _pool(workers: int, context: Any, shared: Any) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=init_worker,
                               initargs=(os.getpid(), shared))


def _collect(futures: dict[Future[dict[str, Any]], TrialSpec], record: OnResult, broken: list[TrialSpec],
             stop: StopRequest | None = None, workers: PoolWorkers | None = None) -> None:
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
        # Trials not started are skipped by their worker (it sees the stop first), never cancelled here: a
        # cancelled future makes Python 3.11's pool crash its manager thread if the pool then breaks
        # (InvalidStateError in terminate_broken), and the campaign would wait for ever.
        if stop.requested and workers is not None:
            workers.tell(stop)
            if stop.overdue():  # a trial that does not reach its safe stop: its worker is killed
                workers.kill()
                for future in pending:
                    if not future.done():
                        record({**error_result(futures[future], RuntimeError(
                            f"the trial did not stop within {STOP_GRACE_S:.0f} s of {stop.reason}")),
                            "interrupted": True})
                return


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
        client.run(dask_worker_setup, os.getpid() if cluster is not None else None)
        token = uuid.uuid4().hex[:8]
        futures = {client.submit(in_worker, trial_fn, spec, key=f"trial-{token}-{spec.point}-{spec.trial}",
                                 pure=False): spec for spec in specs}
        pending = set(futures)
        while pending:
            if stop.requested and not told:
                told = True
                client.run(dask_worker_stop, stop.reason)  # trials in flight stop safely, queued ones skip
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
