"""The statistics of a campaign: `summarise` turns trial results into a summary (success rate, failures by
reason, errors against the paper's bounds, cycle and stage times), `campaign_summary` the whole campaign's
(`cell campaign --json`), pooled and per sweep point.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cell.campaign_plan import point_label, sweep_points

if TYPE_CHECKING:
    from cell.campaign import CampaignRun

ERRORS = ("center_um", "depth_um", "attitude_deg")
PAPER_BOUNDS = {"center_um": 3.0, "depth_um": 2.0, "attitude_deg": 0.3}  # the paper's results, the bar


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
