"""Campaigns: many assemblies on the simulated cell, for success rate, accuracy and cycle time.

`run_campaign` runs the planned trials (`cell.campaign_plan`) on an engine (`cell.campaign_engines`: a local
process pool, the default, or a Dask cluster), each trial by one function, `run_trial(spec) -> dict`
(`cell.campaign_trial`). A stop (SIGINT, SIGTERM, SIGHUP) ends it without starting another trial, each trial
in flight in its safe stop (`cell.campaign_stop`). `cell.campaign_stats` turns the trial results into the
campaign summary (`cell campaign --json`), `cell.campaign_report` writes the campaign folder.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from cell.campaign_engines import default_workers, import_distributed, run_dask, run_local
from cell.campaign_plan import CampaignError, TrialSpec
from cell.campaign_stop import StopRequest
from cell.campaign_trial import OnResult, TrialFn, run_trial

ENGINES = ("local", "dask")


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
