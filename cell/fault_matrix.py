"""The fault matrix: every fault the cell knows, at several moments, and what "ended safe" means.

Recoverable faults must still end in a success within the paper's accuracy; every other fault must end
safe: motion stopped, A clear of B (moved up only), the vacuum kept on unless the glue is cured (or the
fault itself was the vacuum), UV off, the supervisor in failed, aborted or estopped with a reason, and a
complete, readable log. `benchmarks/fault_matrix.py` runs it whole; the tests run it too.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cell.runner import RunResult

if TYPE_CHECKING:
    from cell.config import CellConfig

RECOVERABLE = ("stain", "light-change", "vibration", "ltmi-dropout", "camera-drop", "stage-timeout")
PAPER_BOUNDS = {"center_um": 3.0, "depth_um": 2.0, "attitude_deg": 0.3}
OPERATOR_ABORT = "operator-abort"  # not a device fault: the runner's abort request at that moment


@dataclass(frozen=True)
class FaultCase:
    """One cell of the matrix: a fault spec (or the operator's abort) and the seed it runs on."""

    spec: str
    seed: int

    @property
    def name(self) -> str:
        return self.spec.split("@")[0].split(":")[0]

    @property
    def recoverable(self) -> bool:
        return self.name in RECOVERABLE

    @property
    def at_s(self) -> float:
        return float(self.spec.split("@")[1].split(":")[0]) if "@" in self.spec else 0.0


def _timed(name: str, moments: tuple[float, ...], devices: tuple[str | None, ...] = (None,)) -> list[str]:
    return [f"{name}@{t:g}" + (f":{d}" if d else "") for t in moments for d in devices]


def matrix_specs() -> list[str]:
    """Every fault at moments spread over the process: a default (optimised) run measures A in 0-9 s,
    turns B in 9-15 s, measures B in 15-31 s, centres A in 31-42 s, goes to depth in 42-67 s, cures in
    67-78 s and inspects until ~95 s."""
    stage_moments = (3.0, 12.0, 33.0, 50.0, 62.0)
    specs = ["stain"]
    specs += _timed("light-change", (5.0, 20.0, 36.0, 60.0), ("c1", "c2"))
    specs += _timed("vibration", (15.0, 30.0, 38.0))
    specs += _timed("ltmi-dropout", (2.0, 18.0, 45.0, 55.0, 62.0))
    specs += _timed("camera-drop", (10.0, 28.0, 37.0), ("c1",)) + _timed("camera-drop", (10.0,), ("c2", "c3"))
    specs += _timed("stage-timeout", (2.0, 33.0, 58.0), ("w1", "w4")) + _timed("stage-timeout", (10.0,), ("w5",))
    specs += _timed("stage-stall", stage_moments, ("w1", "w4", "w5"))
    specs += _timed("ltmi-dead", (2.0, 20.0, 46.0, 60.0))
    specs += _timed("camera-dead", (5.0, 25.0, 36.0), ("c1",)) + _timed("camera-dead", (9.0,), ("c2", "c3"))
    specs += _timed("vacuum-loss", (5.0, 25.0, 45.0, 62.0))
    specs += _timed("uv-failure", (0.0, 40.0, 66.0))
    specs += _timed("estop", (3.0, 14.0, 35.0, 50.0, 65.0, 72.0))
    specs += _timed(OPERATOR_ABORT, (3.0, 14.0, 35.0, 50.0, 65.0, 72.0))
    return specs


def matrix(seeds: tuple[int, ...] = (1, 2)) -> list[FaultCase]:
    """The cases: each recoverable spec on every seed (it must succeed on each), each other spec once,
    alternating over the seeds."""
    cases = []
    for i, spec in enumerate(matrix_specs()):
        case = FaultCase(spec, seeds[i % len(seeds)])
        cases += [FaultCase(spec, seed) for seed in seeds] if case.recoverable else [case]
    return cases


def run_case(case: FaultCase, out: Path, config: CellConfig | None = None) -> RunResult:
    """Run one case on the simulated cell of `config` (default: CellConfig(), the paper world); the operator
    abort is requested at its moment."""
    from cell.config import CellConfig
    from cell.runner import Run

    config = config if config is not None else CellConfig()
    if case.name == OPERATOR_ABORT:
        holder: dict[str, Run] = {}

        def abort_at() -> str | None:
            run = holder["run"]
            return "operator_abort" if run.clock.now_ns() >= case.at_s * 1e9 else None

        run = Run(config, case.seed, out, should_abort=abort_at)
        holder["run"] = run
        return run.execute()
    return Run(config, case.seed, out, faults=[case.spec]).execute()


def violations(case: FaultCase, result: RunResult, log_problems: list[str]) -> list[str]:
    """What is wrong with how `case` ended (empty: it ended as it must)."""
    found = [f"log: {p}" for p in log_problems]
    truth = result.truth or {}
    if truth.get("collisions", 0):
        found.append(f"{truth['collisions']} collision(s)")
    if case.recoverable:
        if result.outcome != "success":
            found.append(f"recoverable fault ended {result.outcome}: {result.failed_leaf} {result.reason}")
        for key, bound in PAPER_BOUNDS.items():
            if result.outcome == "success" and abs(truth.get(key, 0.0)) > bound:
                found.append(f"{key} {truth[key]:.3f} beyond {bound}")
        return found
    state = result.final_state
    if result.outcome == "success":
        return found  # the fault came after the part was done, or it did not hit a used device
    if result.supervisor not in ("aborted", "estopped", "failed") or not result.reason:
        found.append(f"supervisor {result.supervisor!r}, reason {result.reason!r}")
    if truth.get("released_uncured") and not truth.get("lost_by_fault"):
        found.append("A released before the glue was cured")
    if state.get("uv_on"):
        found.append("UV still on")
    if not state.get("vacuum_on") and not truth.get("cured") and not truth.get("lost_by_fault"):
        found.append("vacuum off with the glue uncured")
    moving = [s for s in state.get("stages_moving", []) if not s.startswith("unknown")]
    if moving:
        found.append(f"still moving: {moving}")
    if state.get("safe") is False and result.outcome != "failed":
        found.append(f"unsafe but reported {result.outcome}: {state.get('unsafe')}")
    if truth.get("gap_um", 1e9) < 0.0:
        found.append(f"A below B's floor: gap {truth['gap_um']:.1f} um")
    return found


def summarise_row(case: FaultCase, result: RunResult, problems: list[str]) -> dict[str, Any]:
    truth = result.truth or {}
    return {"fault": case.spec, "seed": case.seed, "kind": "recoverable" if case.recoverable else "stop safely",
            "outcome": result.outcome, "supervisor": result.supervisor, "reason": result.reason,
            "failed_leaf": result.failed_leaf, "collisions": truth.get("collisions"),
            "released_uncured": truth.get("released_uncured"), "lost_by_fault": truth.get("lost_by_fault"),
            "gap_um": truth.get("gap_um"),
            "center_um": truth.get("center_um"), "safe": result.final_state.get("safe"),
            "unsafe": result.final_state.get("unsafe"), "ok": not problems, "problems": problems}
