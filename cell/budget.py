"""`cell budget`: the error budget, as a precision engineer draws one.

The same trials (trial seeds from numpy's `SeedSequence(seed)`, as a campaign's) run in several worlds, one
row each: "ideal" (the reference: no error source), each error source of the paper world alone (world
"paper", `error_sources = [name]`, the others ideal), and "all" (every source). Per row: the trials, the
successes (outcome "success"), and the p95 of the TRUE errors of the successful trials (the run's `truth`:
center_um, |depth_um|, attitude_deg; a trial that did not assemble has no error to speak of). The sensors'
rows (`cell.budget_sensors`) measure each sensor directly against truth on the paper world with every
source on. Everything runs on the campaign's engine (`cell.campaign.run_campaign`): `--workers` processes,
a trial that raises recorded as an error, a stop signal ending it safely.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cell.campaign import run_campaign
from cell.campaign_plan import TrialSpec, plan_campaign, trial_seeds
from cell.campaign_stop import StopRequest
from cell.campaign_trial import OnResult, run_trial
from cell.config import CellConfig, config_from_dict, with_overrides
from devices.sim.error_budget import ERROR_SOURCES

IDEAL, ALL, SENSORS = "ideal", "all", "sensors"
ROWS: tuple[str, ...] = (IDEAL, *ERROR_SOURCES, ALL)
"""The budget's rows in the order printed: the reference, each source alone, every source together."""

ROW_KEY = "budget_row"  # in a TrialSpec's `overrides`: which row (or the sensors) a trial belongs to
ERROR_KEYS = ("center_um", "depth_um", "attitude_deg")


def row_config(config: CellConfig, row: str) -> CellConfig:
    """`config` as the world of one row: ideal, one source alone on the paper world, or all sources."""
    if row == IDEAL:
        return with_overrides(config, {"sim.world": "ideal"})
    sources = list(ERROR_SOURCES) if row in (ALL, SENSORS) else [row]
    if row not in (ALL, SENSORS) and row not in ERROR_SOURCES:
        raise ValueError(f"unknown budget row {row!r} (rows: {', '.join(ROWS)})")
    return with_overrides(config, {"sim.world": "paper", "sim.error_sources": sources})


def plan_budget(config: CellConfig, seed: int, trials: int, out: Path) -> list[TrialSpec]:
    """Every row's trials (the same seeds in each: `out/<row>/trial-<i>-seed<s>.mcap`), then one sensors
    trial per seed. A spec's `point` is its row's index in ROWS (len(ROWS) for the sensors)."""
    specs: list[TrialSpec] = []
    for k, row in enumerate((*ROWS, SENSORS)):
        for spec in plan_campaign(row_config(config, row), seed, trials, out / row):
            specs.append(dataclasses.replace(spec, point=k, overrides={ROW_KEY: row}))
    return specs


def budget_trial(spec: TrialSpec) -> dict[str, Any]:
    """One trial of the budget (picklable, for a worker): an assembly, or the sensors' measurement."""
    if spec.overrides.get(ROW_KEY) != SENSORS:
        return run_trial(spec)
    from cell.budget_sensors import measure_sensors

    config = config_from_dict(spec.config, f"trial {spec.trial} config")
    return {"point": spec.point, "trial": spec.trial, "seed": spec.seed, "overrides": spec.overrides,
            "outcome": "measured", "reason": None, "sensors": measure_sensors(config, spec.seed)}


def _p95(values: Sequence[float]) -> float | None:
    finite = [abs(float(v)) for v in values if v is not None and math.isfinite(float(v))]
    return float(np.percentile(finite, 95)) if finite else None


def row_summary(results: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """trials, successes and the p95 of the true errors (um, um, deg) over the successful trials."""
    ok = [r for r in results if r.get("outcome") == "success" and r.get("truth")]
    row: dict[str, Any] = {"trials": len(results), "successes": sum(r.get("outcome") == "success" for r in results)}
    for key in ERROR_KEYS:
        row[f"{key}_p95"] = _p95([float(r["truth"][key]) for r in ok if key in r["truth"]])
    reasons: dict[str, int] = {}
    for r in results:
        if r.get("outcome") != "success":
            reason = str(r.get("reason") or r.get("outcome"))
            reasons[reason] = reasons.get(reason, 0) + 1
    row["failures_by_reason"] = reasons
    return row


def sensors_summary(results: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The p95 of each sensor's errors against truth over every trial seed (`<key>_p95`), the counts."""
    from cell.budget_sensors import SENSOR_KEYS

    summary: dict[str, Any] = {}
    for key in SENSOR_KEYS:
        values = [v for r in results if r.get("sensors") for v in r["sensors"][key]]
        summary[f"{key}_p95"] = _p95(values)
        summary[f"{key}_n"] = len(values)
        summary[f"{key}_rejected"] = sum(int(r["sensors"]["rejected"][key]) for r in results if r.get("sensors"))
    errors = [r for r in results if not r.get("sensors")]
    if errors:
        summary["errors"] = [str(r.get("error")) for r in errors]
    return summary


def budget_summary(results: Sequence[dict[str, Any]], *, seed: int, trials: int, severity: float,
                   wall_time_s: float, interrupted: bool = False) -> dict[str, Any]:
    """`cell budget --json`: {"ideal", "sources": {name: row}, "all", "sensors", ...}."""
    by_row: dict[str, list[dict[str, Any]]] = {row: [] for row in (*ROWS, SENSORS)}
    for result in results:
        by_row[str(result["overrides"][ROW_KEY])].append(result)
    return {
        "seed": seed, "trials": trials, "severity": severity, "interrupted": interrupted,
        "wall_time_s": round(wall_time_s, 1),
        "trial_seeds": trial_seeds(seed, trials),
        "ideal": row_summary(by_row[IDEAL]),
        "sources": {name: row_summary(by_row[name]) for name in ERROR_SOURCES},
        "all": row_summary(by_row[ALL]),
        "sensors": sensors_summary(by_row[SENSORS]),
    }


def run_budget(specs: Sequence[TrialSpec], *, workers: int | None, on_result: OnResult | None = None,
               stop: StopRequest | None = None) -> tuple[list[dict[str, Any]], float, bool]:
    """Run the planned budget on the local engine: (results, wall time s, interrupted)."""
    run = run_campaign(specs, workers=workers, on_result=on_result, trial_fn=budget_trial, stop=stop)
    return run.results, run.wall_time_s, run.interrupted
