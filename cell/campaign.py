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
"""

from __future__ import annotations

import itertools
import logging
import math
import multiprocessing
import os
import re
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

ERRORS = ("center_um", "depth_um", "attitude_deg")
PAPER_BOUNDS = {"center_um": 3.0, "depth_um": 2.0, "attitude_deg": 0.3}  # the paper's results, the bar
ENGINES = ("local", "dask")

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
            result = run_assembly(config, spec.seed, Path(spec.out), faults=list(spec.faults))
        except Exception as error:  # noqa: BLE001 - a trial that raises is a result, not a campaign crash
            return error_result(spec, error, time.perf_counter() - start, detail=traceback.format_exc())
        cpu_s = time.thread_time() - cpu_start  # the trial's thread only (not a Dask worker's own threads)
    return {**result.to_json(), **_identity(spec), "cpu_time_s": round(cpu_s, 3)}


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


def run_local(specs: Sequence[TrialSpec], workers: int, on_result: OnResult | None = None,
              trial_fn: TrialFn = run_trial) -> list[dict[str, Any]]:
    """Run the trials on a local process pool of `workers` processes; results in completion order.

    A worker that dies (a crash in native code, the OOM killer) breaks the pool: the trials it took down are
    re-run one per fresh process, so the one that kills its process is recorded as an error and the others
    complete.
    """
    results: list[dict[str, Any]] = []

    def record(result: dict[str, Any]) -> None:
        results.append(result)
        if on_result is not None:
            on_result(result)

    broken: list[TrialSpec] = []
    with ProcessPoolExecutor(max_workers=max(1, min(workers, len(specs))), mp_context=_mp_context()) as pool:
        futures: dict[Future[dict[str, Any]], TrialSpec] = {pool.submit(_in_worker, trial_fn, spec): spec
                                                            for spec in specs}
        try:
            _collect(futures, record, broken)
        except BaseException:
            for future in futures:
                future.cancel()
            raise
    for spec in sorted(broken, key=lambda s: (s.point, s.trial)):
        with ProcessPoolExecutor(max_workers=1, mp_context=_mp_context()) as alone:
            lone = {alone.submit(_in_worker, trial_fn, spec): spec}
            again: list[TrialSpec] = []
            _collect(lone, record, again)
            for spec_again in again:
                record(error_result(spec_again, RuntimeError("the worker process running this trial died")))
    return results


def _in_worker(trial_fn: TrialFn, spec: TrialSpec) -> dict[str, Any]:
    """A trial in a pool process. Ctrl-C reaches the whole process group: the trial closes its log as the
    KeyboardInterrupt unwinds, then the process ends instead of starting the next queued trial."""
    try:
        return trial_fn(spec)
    except KeyboardInterrupt:
        os._exit(130)


def _collect(futures: dict[Future[dict[str, Any]], TrialSpec], record: OnResult, broken: list[TrialSpec]) -> None:
    """Record results as they come; the trials of a broken pool go to `broken`."""
    pending = set(futures)
    while pending:
        # a timeout, so that Ctrl-C reaches the main thread promptly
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
                record(future.result())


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
             trial_fn: TrialFn = run_trial, scheduler: str | None = None) -> list[dict[str, Any]]:
    """Run the trials on Dask: a LocalCluster of `workers` single-threaded worker processes, or the
    cluster of the scheduler at `scheduler` (its workers should run one thread each; trials in one
    process run one at a time). A trial whose worker keeps dying is recorded as an error."""
    distributed = import_distributed()
    import dask

    level = "info" if logging.getLogger().isEnabledFor(logging.INFO) else "warning"  # `cell -v` shows Dask's
    logging.getLogger("distributed").setLevel(level.upper())
    with dask.config.set({"logging.distributed": level}):
        return _run_dask(distributed, specs, workers, on_result, trial_fn, scheduler)


def _run_dask(distributed: Any, specs: Sequence[TrialSpec], workers: int, on_result: OnResult | None,
              trial_fn: TrialFn, scheduler: str | None) -> list[dict[str, Any]]:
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
    try:
        token = uuid.uuid4().hex[:8]
        futures = {client.submit(trial_fn, spec, key=f"trial-{token}-{spec.point}-{spec.trial}", pure=False): spec
                   for spec in specs}
        for future in distributed.as_completed(list(futures)):
            spec = futures[future]
            try:
                result = future.result()
            except Exception as error:  # noqa: BLE001 - a killed worker (KilledWorker) or a lost result
                result = error_result(spec, error)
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


def run_campaign(specs: Sequence[TrialSpec], *, engine: str = "local", workers: int | None = None,
                 on_result: OnResult | None = None, scheduler: str | None = None,
                 trial_fn: TrialFn = run_trial) -> CampaignRun:
    """Run planned trials on an engine. Ctrl-C stops it: the trials done so far are kept (interrupted)."""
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

    interrupted = False
    try:
        if engine == "dask":
            run_dask(specs, workers, record, trial_fn, scheduler)
        else:
            run_local(specs, workers, record, trial_fn)
    except KeyboardInterrupt:
        interrupted = True
    results.sort(key=lambda r: (r["point"], r["trial"]))
    return CampaignRun(results, list(specs), engine, workers, time.perf_counter() - start, interrupted)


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
    points = sweep_points(sweeps)
    per_point = []
    for k, overrides in enumerate(points):
        mine = [r for r in run.results if r["point"] == k]
        per_point.append({"point": k, "label": point_label(overrides), "overrides": overrides,
                          "log_dir": str(out / f"point-{k:02d}") if sweeps else str(out), **summarise(mine)})
    return {
        "seed": seed, "engine": run.engine, "profile": profile, "out": str(out),
        "trials_planned": len(run.specs), "interrupted": run.interrupted,
        "sweep": {key: list(values) for key, values in sweeps},
        "trial_seeds": [spec.seed for spec in run.specs if spec.point == 0],
        **summary,
        "points": per_point,
    }
