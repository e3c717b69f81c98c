"""`cell rerun`: re-simulate a logged run from its seed, config, faults and calibration, and compare.

With the run's own config the tick trace must come out identical (the simulator is deterministic for
seed, config and the sequence of commands); with a changed config, the first tick where it diverges
and the new outcome tell what the change did.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cell.config import CellConfig
from cell.reperceive import LogMetadataError, logged_calibration, logged_config, logged_field
from cell.runner import RunResult, run_assembly
from devices.sim.faults import parse_fault
from logs.reader import LogContents, read_log


def tick_trace(contents: LogContents) -> list[tuple[Any, ...]]:
    """Per tick: number, sim time, root status, tip, and every visited node's status, feedback, reason.
    Wall-clock fields are left out: they differ between any two runs."""
    trace = []
    for p in contents.payloads("/tree/tick"):
        nodes = tuple((n["name"], n["status"], n["feedback"], n["reason"]) for n in p["nodes"])
        trace.append((p["tick"], p["sim_time_ns"], p["root_status"], p["tip"], nodes))
    return trace


@dataclass(frozen=True)
class RerunReport:
    """What the re-simulation did against the log."""

    identical: bool
    first_difference_tick: int | None
    logged_ticks: int
    rerun_ticks: int
    logged: tuple[Any, ...] | None
    rerun: tuple[Any, ...] | None
    result: RunResult

    def to_json(self) -> dict[str, Any]:
        return {"identical": self.identical, "first_difference_tick": self.first_difference_tick,
                "logged_ticks": self.logged_ticks, "rerun_ticks": self.rerun_ticks,
                "logged_at_difference": _describe(self.logged), "rerun_at_difference": _describe(self.rerun),
                "outcome": self.result.outcome, "reason": self.result.reason,
                "failed_leaf": self.result.failed_leaf, "truth": self.result.truth}


def _describe(entry: tuple[Any, ...] | None) -> dict[str, Any] | None:
    if entry is None:
        return None
    tick, sim_ns, root, tip, nodes = entry
    return {"tick": tick, "sim_time_s": sim_ns / 1e9, "root": root, "tip": tip,
            "nodes": [{"name": n, "status": s, "feedback": f, "reason": r} for n, s, f, r in nodes]}


def logged_run(contents: LogContents) -> tuple[int, list[str]]:
    """The seed and fault specs of the logged run (its microcell metadata); LogMetadataError naming the log."""
    seed_text = logged_field(contents, "microcell", "seed")
    try:
        seed = int(seed_text)
    except ValueError:
        raise LogMetadataError(f"{contents.source}: the log's seed {seed_text[:40]!r} is not an integer") from None
    faults = [f for f in contents.metadata["microcell"].get("faults", "").split(",") if f]
    for spec in faults:
        try:
            parse_fault(spec)
        except ValueError as error:
            raise LogMetadataError(f"{contents.source}: the log's faults metadata: {error}") from None
    return seed, faults


def rerun(contents: LogContents, out: Path, config: CellConfig | None = None) -> RerunReport:
    """Re-simulate the logged run into `out` and compare the tick traces."""
    seed, faults = logged_run(contents)
    config = config or logged_config(contents)
    calibration = logged_calibration(contents)  # everything from the log is read before anything runs
    driver = config.devices.get("driver", "sim")
    if driver != "sim":  # re-simulating means the simulated cell: never drive a real one again from a log
        raise LogMetadataError(f"{contents.source}: the run's config drives the cell through {driver!r}; "
                               "`cell rerun` re-simulates on the simulated cell only (give a --config whose "
                               "[devices] driver is \"sim\")")
    result = run_assembly(config, seed, out, faults=faults, calibration=calibration)
    before, after = tick_trace(contents), tick_trace(read_log(out))
    first = next((i for i, (a, b) in enumerate(zip(before, after, strict=False)) if a != b), None)
    if first is None and len(before) != len(after):
        first = min(len(before), len(after))
    if first is None:
        return RerunReport(True, None, len(before), len(after), None, None, result)
    return RerunReport(False, first + 1, len(before), len(after), before[first] if first < len(before) else None,
                       after[first] if first < len(after) else None, result)
