"""The runner's safe stop: the last line of defence, and the check of what it achieved.

Safe means (SPEC.md section 2): every stage stopped, the UV lamp off, A lifted straight up until it is at
least `process.lift_clear_mm` above B's top surface (once A is released: the sucker at least that far above
where it let go of A), the vacuum kept on unless the glue is cured (a vacuum lost to a fault is reported as
not achieved: nothing holds A). Both the stop and the check depend on
nothing that can fail before them: not the log, not the tree, not arithmetic on config values. Every
device call is guarded (any exception is a problem to report, never a reason to skip the rest), and the
result says precisely what could not be achieved, from what the devices and the cell's own knowledge say
(the operator's preparation, the stages' positions): never from simulator truth, which real hardware lacks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from behaviors.context import Preparation
from behaviors.params import ProcessParams
from behaviors.safety import stop_all
from devices.clock import NS_PER_S, Clock
from devices.protocols import CellDevices

STAGES = ("w1", "w4", "w5")
# A lift within this of its target counts as done: the stages' repeatability is 0.3 um.
CLEARANCE_SLACK_MM = 0.001


@dataclass(frozen=True)
class CellKnowledge:
    """What the cell knows, at the start of a run, to tell where A is against B without any truth.

    A's upper surface is at `preparation.a_top_z_mm` while W4's z reads `w4_z0_mm`, and A moves with W4's
    z; B's top surface is its floor plus the counterbore depth, moving with W5's z (read `w5_z0_mm` then).
    """

    preparation: Preparation
    process: ProcessParams
    w4_z0_mm: float
    w5_z0_mm: float

    def a_lower_z_mm(self, w4_z_mm: float) -> float:
        """A's lower surface (world mm) with W4's z at `w4_z_mm` (A held by the sucker)."""
        return self.preparation.a_top_z_mm - self.process.a_thickness_mm + (w4_z_mm - self.w4_z0_mm)

    def b_top_z_mm(self, w5_z_mm: float) -> float:
        """B's top surface (world mm) with W5's z at `w5_z_mm`."""
        return self.preparation.b_floor_z_mm + self.process.b_counterbore_depth_mm + (w5_z_mm - self.w5_z0_mm)


@dataclass
class SafeStopReport:
    """What the safe stop did and what the devices say afterwards. `unsafe` names every part of the safe
    state not achieved (empty: safe)."""

    problems: list[str] = field(default_factory=list)  # device calls that failed on the way
    unsafe: list[str] = field(default_factory=list)
    uv_on: bool | None = None
    vacuum_on: bool | None = None
    stages_moving: list[str] = field(default_factory=list)
    a_clear_of_b_mm: float | None = None  # held: A's lower surface above B's top; released: sucker lift
    lifted_to_z_mm: float | None = None

    @property
    def safe(self) -> bool:
        return not self.unsafe

    def to_json(self) -> dict[str, Any]:
        return {"safe": self.safe, "unsafe": list(self.unsafe), "problems": list(self.problems),
                "uv_on": self.uv_on, "vacuum_on": self.vacuum_on, "stages_moving": list(self.stages_moving),
                "a_clear_of_b_mm": None if self.a_clear_of_b_mm is None else round(self.a_clear_of_b_mm, 4)}


def _describe(error: BaseException) -> str:
    return f"{type(error).__name__}: {error}"[:300]


def _call(problems: list[str], what: str, fn: Any, *args: Any) -> Any:
    """`fn(*args)`, or None with the error noted in `problems`: one failing call never stops the rest."""
    try:
        return fn(*args)
    except Exception as error:  # noqa: BLE001 - the safe stop must go on whatever one device does
        problems.append(f"{what}: {_describe(error)}")
        return None


def _z_of(problems: list[str], devices: CellDevices, stage: str) -> float | None:
    position = _call(problems, f"{stage}.position", lambda: getattr(devices, stage).position())
    try:
        z = float(position["z"])
    except Exception:  # noqa: BLE001 - a driver's odd answer is a problem, not a crash
        return None
    return z if math.isfinite(z) else None


@dataclass
class SafeStop:
    """Stop everything and lift A clear; then check the safe state from the devices.

    `release_w4_z_mm` is W4's z when the vacuum let go of A (None while A is held). `timeout_s` bounds the
    wait for the lift (run time); a stage still moving then is stopped where it is and reported.
    """

    devices: CellDevices
    clock: Clock
    knowledge: CellKnowledge | None
    lift_clear_mm: float
    tick_s: float
    timeout_s: float
    cure_time_s: float = math.inf  # the UV dose (s) after which the glue holds A without the vacuum

    def required_w4_z_mm(self, problems: list[str], release_w4_z_mm: float | None) -> float | None:
        """W4's lowest z that leaves A (or, once released, the sucker) clear; None if unknown."""
        if release_w4_z_mm is not None:
            return release_w4_z_mm + self.lift_clear_mm
        if self.knowledge is None:
            return None
        w5_z = _z_of(problems, self.devices, "w5")
        if w5_z is None:
            return None
        k = self.knowledge
        try:
            needed = k.w4_z0_mm + (k.b_top_z_mm(w5_z) + self.lift_clear_mm) - (k.a_lower_z_mm(k.w4_z0_mm))
        except (ArithmeticError, ValueError) as error:
            problems.append(f"clearance: {_describe(error)}")
            return None
        return needed if math.isfinite(needed) else None

    def clearance_mm(self, problems: list[str], release_w4_z_mm: float | None) -> float | None:
        """How far A (or the released sucker) is above what it must clear, less the required lift: >= 0 is
        clear. None if the cell cannot tell."""
        w4_z = _z_of(problems, self.devices, "w4")
        if w4_z is None:
            return None
        if release_w4_z_mm is not None:
            return w4_z - release_w4_z_mm
        if self.knowledge is None:
            return None
        w5_z = _z_of(problems, self.devices, "w5")
        if w5_z is None:
            return None
        value = self.knowledge.a_lower_z_mm(w4_z) - self.knowledge.b_top_z_mm(w5_z)
        return value if math.isfinite(value) else None

    def stop(self, release_w4_z_mm: float | None) -> SafeStopReport:
        """Stop all motion and the UV, lift W4 straight up (z only), wait for it, then check."""
        report = SafeStopReport()
        report.problems.extend(stop_all(self.devices))
        self._lift(report, release_w4_z_mm)
        self._wait(report)
        self.check(report, release_w4_z_mm)
        return report

    def _lift(self, report: SafeStopReport, release_w4_z_mm: float | None) -> None:
        """Command W4 up by `lift_clear_mm` from where it is, or higher if that leaves A short of clear;
        if a soft limit refuses it, the lowest z that is clear."""
        problems = report.problems
        z = _z_of(problems, self.devices, "w4")
        if z is None:
            problems.append("w4: no position to lift from")
            return
        needed = self.required_w4_z_mm(problems, release_w4_z_mm)
        candidates = [z + self.lift_clear_mm]
        if needed is not None and needed > candidates[0]:
            candidates = [needed]
        elif needed is not None and needed > z:
            candidates.append(needed)
        for target in candidates:
            if not math.isfinite(target):
                continue
            refused: list[str] = []
            _call(refused, "w4.move_to", lambda t=target: self.devices.w4.move_to({"z": t}))
            if not refused:
                report.lifted_to_z_mm = target
                return
            problems.extend(refused)

    def _wait(self, report: SafeStopReport) -> None:
        """Let run time pass until no stage moves, at most `timeout_s`; then stop what still moves."""
        deadline_ns = self.clock.now_ns() + int(self.timeout_s * NS_PER_S)
        while self._moving(report.problems) and self.clock.now_ns() < deadline_ns:
            try:
                self.clock.advance(self.tick_s)
            except Exception as error:  # noqa: BLE001 - a clock that cannot advance ends the wait
                report.problems.append(f"clock: {_describe(error)}")
                break
        still = self._moving(report.problems)
        if still:
            report.problems.append(f"{', '.join(still)} still moving after {self.timeout_s:g} s: stopped where it is")
            for name in still:
                _call(report.problems, f"{name}.stop", lambda n=name: getattr(self.devices, n).stop())

    def _moving(self, problems: list[str]) -> list[str]:
        moving = []
        for name in STAGES:
            answer = _call(problems, f"{name}.is_moving", lambda n=name: getattr(self.devices, n).is_moving())
            if answer is None or answer:
                moving.append(name)
        return moving

    def check(self, report: SafeStopReport, release_w4_z_mm: float | None) -> SafeStopReport:
        """Fill `report` with what the devices say now and name every part of the safe state not achieved."""
        problems, devices = report.problems, self.devices
        report.stages_moving = []
        for name in STAGES:
            answer = _call(problems, f"{name}.is_moving", lambda n=name: getattr(devices, n).is_moving())
            if answer is None:
                report.stages_moving.append(f"unknown: {name}")
                report.unsafe.append(f"{name}: cannot tell whether it moves")
            elif answer:
                report.stages_moving.append(name)
                report.unsafe.append(f"{name} still moving")
        uv = _call(problems, "uv.is_on", lambda: devices.uv.is_on())
        report.uv_on = None if uv is None else bool(uv)
        if report.uv_on is None:
            report.unsafe.append("uv: cannot tell whether the lamp is off")
        elif report.uv_on:
            report.unsafe.append("UV lamp still on")
        vacuum = _call(problems, "vacuum.is_on", lambda: devices.vacuum.is_on())
        report.vacuum_on = None if vacuum is None else bool(vacuum)
        if not report.vacuum_on and release_w4_z_mm is None:  # not released by the cell: lost, or unknown
            dose = _call(problems, "uv.dose_s", lambda: devices.uv.dose_s())
            cured = isinstance(dose, float | int) and float(dose) + 1e-9 >= self.cure_time_s
            if not cured:
                state = "off" if report.vacuum_on is False else "unknown"
                report.unsafe.append(f"vacuum {state} with the glue not cured: A is not held")
        clearance = self.clearance_mm(problems, release_w4_z_mm)
        report.a_clear_of_b_mm = clearance
        what = "the sucker" if release_w4_z_mm is not None else "A"
        if clearance is None:
            report.unsafe.append(f"{what}: the cell cannot tell whether it is clear of B")
        elif clearance + CLEARANCE_SLACK_MM < self.lift_clear_mm:
            above = "lifted" if release_w4_z_mm is not None else "above B's top surface"
            report.unsafe.append(f"{what} only {clearance:.3f} mm {above}, not the {self.lift_clear_mm:g} mm "
                                 "of process.lift_clear_mm")
        return report
