"""The runner: owns the clock, the supervisor, the tree and the log of one assembly."""

from __future__ import annotations

import collections
import logging
import math
import subprocess
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import py_trees
from py_trees.common import Status

from behaviors.context import CellContext, FailureRecord, Preparation
from behaviors.leaf import CellLeaf
from cell.calibration_store import load_calibration
from cell.config import CellConfig, ConfigError
from cell.inspection import inspect_part
from cell.preparation import preparation_of
from cell.run_log import RunLog
from cell.safe_stop import CellKnowledge, SafeStop, SafeStopReport
from cell.stop_signals import stop_signals
from cell.supervisor import Supervisor, Transition
from cell.ticklog import VisitRecorder, handlers_of, reason_of, structure
from cell.tree import ASSEMBLY, SAFE_ABORT, assembly_tree
from devices.clock import NS_PER_S, SimClock, WallClock
from devices.drivers.compose import build_devices, close_devices, parse_devices_config
from devices.drivers.registry import DriverError
from devices.drivers.sim import SIM_EXTRA
from devices.protocols import DeviceError
from devices.sim import SimCell
from perception.calibration import CellCalibration

log = logging.getLogger(__name__)

VERSION = "0.1.0"
FLIGHT_RECORDER_FRAMES = 3  # full-size frames kept per camera for the moments before a failure
TRUTH_EVERY_N_TICKS = 10


@dataclass
class RunResult:
    """What one run produced; `to_json()` is the `cell run --json` object."""

    outcome: str
    reason: str
    failed_leaf: str | None
    ticks: int
    sim_time_s: float
    wall_time_s: float
    log: str
    seed: int
    stages: dict[str, float] = field(default_factory=dict)
    measured: dict[str, float] = field(default_factory=dict)
    truth: dict[str, Any] | None = None
    supervisor: str = ""
    failures: list[dict[str, Any]] = field(default_factory=list)
    final_state: dict[str, Any] = field(default_factory=dict)
    cycle_time_s: float | None = None  # sim time when A was released and the sucker lifted (no inspection)
    log_error: str | None = None  # why the log could not be written whole (then `log` is the fallback, if any)

    def to_json(self) -> dict[str, Any]:
        return {
            "outcome": self.outcome, "reason": self.reason, "failed_leaf": self.failed_leaf,
            "ticks": self.ticks, "sim_time_s": round(self.sim_time_s, 3),
            "wall_time_s": round(self.wall_time_s, 3), "log": self.log, "seed": self.seed,
            "stages": {k: round(v, 3) for k, v in self.stages.items()}, "measured": self.measured,
            "truth": self.truth, "supervisor": self.supervisor, "failures": self.failures,
            "final_state": self.final_state,
            "cycle_time_s": None if self.cycle_time_s is None else round(self.cycle_time_s, 3),
            "log_error": self.log_error,
        }


def _git_revision() -> str:
    try:
        done = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                              cwd=Path(__file__).resolve().parent, check=False)
    except (OSError, subprocess.SubprocessError):
        return ""
    return done.stdout.strip() if done.returncode == 0 else ""


def _jsonable(value: Any) -> Any:
    """Blackboard values for the log: frames summarised, arrays as lists, the rest as is."""
    if hasattr(value, "image") and hasattr(value, "camera"):
        return {"frame": value.camera, "seq": value.seq, "t_ns": value.t_ns}
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple | list):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, float | int | str | bool) or value is None:
        return value
    return repr(value)


@dataclass(frozen=True)
class _Stop:
    """How the tick loop ended: the outcome so far, its reason and leaf, and whether the runner's own safe
    stop must run (not after a success, nor after the tree's safe stop completed)."""

    outcome: str
    reason: str
    failed_leaf: str | None = None
    safe_stop: bool = True


def _faulting_leaf(error: BaseException) -> str | None:
    """The innermost leaf on the traceback of a device fault."""
    name = None
    tb = error.__traceback__
    while tb is not None:
        candidate = tb.tb_frame.f_locals.get("self")
        if isinstance(candidate, CellLeaf):
            name = candidate.name
        tb = tb.tb_next
    return name


class Run:
    """One assembly: build everything, tick until the tree finishes, stop safely on any fault."""

    def __init__(self, config: CellConfig, seed: int, out: Path, *, faults: Sequence[str] = (),
                 realtime: bool = False, calibration: CellCalibration | None = None,
                 config_text: str = "", should_abort: Callable[[], str | None] | None = None,
                 pauses: Sequence[tuple[float, float]] = ()) -> None:
        self.config, self.seed, self.out = config, seed, Path(out)
        self.faults = [*config.run.faults, *faults]
        self.calibration = calibration or load_calibration(config.run.calibration_file)
        self.config_text = config_text
        self.should_abort = should_abort
        # (request at sim s, hold for s), in time order; plus requests from another thread or a signal
        self._pauses = sorted((float(at), float(hold)) for at, hold in pauses)
        self._pause_requested = False
        self._resume_requested = False
        self._abort_requested: str | None = None
        self._paused_ns = 0  # run time spent paused (not counted toward run.max_sim_time_s)
        self._check_pauses(config)
        self.clock = WallClock() if realtime else SimClock()
        try:
            self.devices = build_devices(parse_devices_config(config.devices), self.clock,
                                         run_options={"seed": seed, "faults": list(self.faults),
                                                      "sim_config": config.sim})
        except DriverError as error:
            raise ConfigError(str(error)) from None
        sim = self.devices.extras.get(SIM_EXTRA)
        # Without the simulator (real hardware): no truth, no injected faults, the preparation from the config.
        self.sim: SimCell | None = sim if isinstance(sim, SimCell) else None
        if self.sim is None and config.run.preparation is None:
            close_devices(self.devices)
            raise ConfigError(f"run.preparation: the cell of driver {config.devices.get('driver', 'sim')!r} has no "
                              "simulator to say where A and B are; give [run.preparation] (a_center_xy_mm, "
                              "a_top_z_mm, b_center_xy_mm, b_floor_z_mm)")
        if self.sim is None and self.faults:
            close_devices(self.devices)
            raise ConfigError(f"faults {', '.join(self.faults)}: only the simulated cell injects faults")
        self.preparation = (Preparation(**config.run.preparation.model_dump()) if config.run.preparation
                            else preparation_of(self.sim) if self.sim else None)
        self.tick = 0
        self.stage_start_ns: dict[str, int] = {}
        self.stages: dict[str, float] = {}
        self._ring: dict[str, collections.deque[tuple[int, np.ndarray]]] = collections.defaultdict(
            lambda: collections.deque(maxlen=FLIGHT_RECORDER_FRAMES))
        self._failures_logged = 0
        # Frames already kept full size, by id; the array is held so that its id cannot be reused.
        self._written_full: collections.OrderedDict[int, np.ndarray] = collections.OrderedDict()
        self._epoch_ns = time.time_ns()
        self.cycle_time_s: float | None = None

    # --- the log --------------------------------------------------------------------------

    def _log_time(self) -> int:
        return self._epoch_ns + self.clock.now_ns()

    def _emit(self, topic: str, payload: dict[str, Any]) -> None:
        payload = {"tick": self.tick, **payload}
        if topic == "/stage":
            self._note_stage(payload)
        self.rec.write(topic, payload, self._log_time())

    def _note_stage(self, payload: dict[str, Any]) -> None:
        now = self.clock.now_ns()
        payload["sim_time_ns"] = now
        name = payload["stage"]
        if payload["event"] == "start":
            self.stage_start_ns[name] = now
        elif name in self.stage_start_ns:
            self.stages[name] = self.stages.get(name, 0.0) + (now - self.stage_start_ns.pop(name)) / NS_PER_S
            if name == "cure_release" and payload.get("status") == "SUCCESS":
                self.cycle_time_s = now / NS_PER_S

    def _emit_frame(self, camera: str, image: np.ndarray, *, full: bool = False, reason: str = "",
                    roi: tuple[int, int, int, int] | None = None) -> None:
        if not full:
            self._ring[camera].append((self._log_time(), image))
            self.rec.frame(camera, image, self._log_time())
            return
        if roi is None and id(image) in self._written_full:
            return  # a frame several leaves refused is kept whole once
        if roi is None:
            self._remember_full(image)
        self.rec.frame(camera, image, self._log_time(), full=True, reason=reason, preview=False, roi_px=roi)

    def _remember_full(self, image: np.ndarray) -> None:
        self._written_full[id(image)] = image
        while len(self._written_full) > 64:
            self._written_full.popitem(last=False)

    def _dump_flight_recorder(self, why: str) -> None:
        """The last frames of every camera before the run failed, full size and lossless."""
        for camera, frames in self._ring.items():
            for t_ns, image in frames:
                if id(image) not in self._written_full:
                    self._remember_full(image)
                    self.rec.frame(camera, image, t_ns, full=True, reason=f"before_failure:{why}", preview=False)
            frames.clear()

    def _on_transition(self, change: Transition) -> None:
        self._emit("/cell/state", {"source": change.source, "target": change.target,
                                   "event": change.event, "reason": change.reason})

    def _write_metadata(self) -> None:
        rec = self.rec
        rec.metadata("microcell", {"version": VERSION, "seed": str(self.seed), "git_revision": _git_revision(),
                                   "faults": ",".join(self.faults), "clock": type(self.clock).__name__})
        rec.metadata("config", {"json": self.config.model_dump_json()})
        rec.metadata("calibration", {"json": self.calibration.to_json()})
        rec.attachment("config.toml", "application/toml", self.config_text.encode("utf-8"))

    # --- per tick -------------------------------------------------------------------------

    def _after_tick(self, root: py_trees.behaviour.Behaviour, visits: VisitRecorder, wall_ns: int) -> None:
        tip = root.tip()
        self._emit("/tree/tick", {"sim_time_ns": self.clock.now_ns(), "wall_time_ns": time.time_ns(),
                                  "wall_duration_ns": wall_ns, "root_status": root.status.name,
                                  "tip": tip.name if tip else None, "tip_id": str(tip.id) if tip else None,
                                  "nodes": visits.nodes()})
        writes = self.ctx.blackboard_writes
        if writes:
            self._emit("/blackboard", {"changes": [{"key": k, "old": _jsonable(o), "new": _jsonable(n),
                                                    "writer": w} for k, o, n, w in writes]})
            writes.clear()
        by_id = {str(node.id): node for node in visits.visited}
        for failure in self.ctx.failures[self._failures_logged:]:
            node = by_id.get(failure.leaf_id)
            handled = handlers_of(node) if node is not None else []
            self._emit("/failure", {"leaf": failure.leaf, "leaf_id": failure.leaf_id, "reason": failure.reason,
                                    "message": failure.message, "handled_by": handled})
        self._failures_logged = len(self.ctx.failures)
        if self.tick % TRUTH_EVERY_N_TICKS == 0:
            self._emit_truth()

    def _emit_truth(self) -> dict[str, Any] | None:
        """Log the simulator's truth (errors, poses, A relative to B in um for the path plot); None without
        a simulator."""
        if self.sim is None:
            return None
        truth, state = self.sim.truth(), self.sim.truth_state()
        a = np.array([state["a_center_x_mm"], state["a_center_y_mm"], state["a_center_z_mm"]])
        b = np.array([state["b_center_x_mm"], state["b_center_y_mm"], state["b_center_z_mm"]])
        self._emit("/sim/truth", {**truth, **state, "a_rel_b_um": ((a - b) * 1000.0).tolist()})
        return dict(truth)

    # --- the run --------------------------------------------------------------------------

    def execute(self) -> RunResult:
        """Run the assembly; every way out of the tick loop (any exception, a signal, a log failure) ends in
        the safe stop, whose effect is checked from the devices. LogInUseError if another run holds `out`."""
        py_trees.blackboard.Blackboard.clear()
        wall_start = time.perf_counter()
        self.rec = RunLog(self.out)
        try:
            self.rec.open()
        except BaseException:
            self._close_devices()
            raise
        try:
            with stop_signals(self.request_abort):
                result = self._execute(wall_start)
                self.rec.finish(result.to_json(), self._log_time())
                result.log = str(self.rec.written) if self.rec.written else ""
                result.log_error = self.rec.error
        finally:
            self._close_devices()
        return result

    def _close_devices(self) -> None:
        try:
            problems = close_devices(self.devices)
        except Exception as error:  # noqa: BLE001 - closing must not hide the run's result
            problems = [repr(error)]
        for problem in problems:
            log.warning("closing devices: %s", problem)

    def _execute(self, wall_start: float) -> RunResult:
        self._write_metadata()
        supervisor = Supervisor(on_change=self._on_transition)
        self.knowledge = self._knowledge()
        try:
            stop = self._assemble(supervisor)
        except BaseException as error:  # noqa: BLE001 - whatever escapes the tree ends in the safe stop
            stop = self._software_fault(error)
        # the runner's safe stop once after a fault; after the tree's own, only if that fell short
        report = self._safe_stop(stop.reason) if stop.safe_stop else self._check_safe_state()
        outcome, reason = stop.outcome, stop.reason
        if outcome == "success":
            outcome, reason = inspect_part(py_trees.blackboard.Blackboard.storage.get("/measured"),
                                           self.config.process)
        elif not report.safe:
            outcome, reason = "failed", f"{reason}; unsafe: {'; '.join(report.unsafe)}"
        self._end_supervision(supervisor, outcome, reason, stop.failed_leaf)
        if outcome != "success":
            self._guarded(lambda: self._dump_flight_recorder(stop.failed_leaf or reason))
        truth = self._guarded(self._emit_truth)
        measured = py_trees.blackboard.Blackboard.storage.get("/measured", {})
        ctx = getattr(self, "ctx", None)
        failures = ctx.failures if ctx is not None else []
        result = RunResult(outcome, reason, stop.failed_leaf, self.tick, self.clock.now_ns() / NS_PER_S,
                           time.perf_counter() - wall_start, str(self.out), self.seed, dict(self.stages),
                           dict(measured) if isinstance(measured, dict) else {}, truth, supervisor.state,
                           [{"leaf": f.leaf, "reason": f.reason, "t_s": f.t_ns / NS_PER_S} for f in failures])
        result.final_state = {"part_released": self._released(), **report.to_json()}
        result.cycle_time_s = self.cycle_time_s
        return result

    def _assemble(self, supervisor: Supervisor) -> _Stop:
        """Build the tree and tick it until it ends or something stops it."""
        prep = self.preparation
        assert prep is not None  # checked in __init__
        self.ctx = CellContext(self.devices, self.clock, self.calibration, prep, self.config.process,
                               self.config.control, emit=self._emit, emit_frame=self._emit_frame)
        root = assembly_tree(prep, self.config.process, self.config.control, self.calibration,
                             profile=self.config.run.profile)
        tree = py_trees.trees.BehaviourTree(root)
        visits = VisitRecorder()
        tree.setup(context=self.ctx)
        self._emit("/tree/structure", structure(root))
        supervisor.send("load", reason="calibration and preparation loaded")
        supervisor.send("start", reason=f"seed {self.seed}")
        assembly = next(node for node in root.iterate() if node.name == ASSEMBLY)
        max_ns = self.config.run.max_sim_time_s * NS_PER_S
        while True:
            self.tick += 1
            t0 = time.perf_counter_ns()
            try:
                # The root ticked directly: BehaviourTree.tick() also walks the whole tree for "full"
                # visitors every tick, which this runner has none of.
                visits.initialise()
                for node in root.tick():
                    visits.run(node)
            except Exception as error:  # noqa: BLE001 - every fault must end in the safe stop
                stop = self._software_fault(error)
                self._after_tick(root, visits, time.perf_counter_ns() - t0)
                tree.interrupt()
                return stop
            self._after_tick(root, visits, time.perf_counter_ns() - t0)
            if self.rec.failed:
                tree.interrupt()
                return _Stop("aborted", self._log_fault())
            if root.status != Status.RUNNING:
                return self._conclude(root, assembly)
            external = self._external_stop()
            if external is None and self._pause_due() and self._at_safe_point():
                external = self._hold(supervisor)
            if external is not None:
                tree.interrupt()
                return _Stop("aborted", external)
            if self.clock.now_ns() - self._paused_ns > max_ns:
                tree.interrupt()
                return _Stop("aborted", f"timeout: no result after {self.config.run.max_sim_time_s:g} s")
            self.clock.advance(self.config.run.tick_s)

    def _log_fault(self) -> str:
        """The stop reason for a failed log: `fault:log:<errno name or exception type>`."""
        return f"fault:log:{(self.rec.error or 'error').split(':', 1)[0]}"

    def _software_fault(self, error: BaseException) -> _Stop:
        """A device fault (DeviceError) or anything else raised in the tick path: its reason and leaf."""
        failed_leaf = _faulting_leaf(error)
        if isinstance(error, DeviceError):
            reason = f"fault:{error.device}:{error.code}"
        elif isinstance(error, KeyboardInterrupt):
            reason = "operator_abort"
        else:
            reason = f"fault:software:{type(error).__name__}"
            # One line for the operator (the traceback with -v); the whole traceback goes into the log.
            log.error("software fault in %s: %s: %s", failed_leaf, type(error).__name__, str(error)[:300])
            log.debug("software fault in %s", failed_leaf, exc_info=error)
            trace = "".join(traceback.format_exception(error))
            self.rec.log("ERROR", f"{reason} in {failed_leaf}: {error!r}\n{trace}"[-8000:], self._log_time(),
                         name="cell.runner")
        ctx = getattr(self, "ctx", None)
        if ctx is not None:
            ctx.failures.append(FailureRecord(failed_leaf or "?", "", reason, str(error)[:2000], self.clock.now_ns()))
        return _Stop("aborted", reason, failed_leaf)

    def _guarded(self, fn: Callable[[], Any]) -> Any:
        """`fn()`, or None if it raises: for what comes after the safe stop (truth, notes), never before it."""
        try:
            return fn()
        except Exception as error:  # noqa: BLE001
            log.warning("after the safe stop: %r", error)
            return None

    def _released(self) -> bool:
        ctx = getattr(self, "ctx", None)
        return bool(ctx is not None and ctx.part_released)

    def _knowledge(self) -> CellKnowledge | None:
        """Where A and B are at the start by the cell's own knowledge (the preparation, W4's and W5's z)."""
        try:
            w4_z = float(self.devices.w4.position()["z"])
            w5_z = float(self.devices.w5.position()["z"])
        except Exception as error:  # noqa: BLE001 - then the safe stop can only lift by lift_clear_mm
            log.warning("no start positions for the safe stop's clearance: %r", error)
            return None
        assert self.preparation is not None
        return CellKnowledge(self.preparation, self.config.process, w4_z, w5_z)

    def _stopper(self) -> SafeStop:
        process = self.config.process
        return SafeStop(self.devices, self.clock, self.knowledge, process.lift_clear_mm, self.config.run.tick_s,
                        process.safe_stop_timeout_s, process.cure_time_s)

    def _release_z(self) -> float | None:
        ctx = getattr(self, "ctx", None)
        return ctx.release_w4_z_mm if ctx is not None and ctx.part_released else None

    def _safe_stop(self, reason: str) -> SafeStopReport:
        """The runner's own safe stop (the tree cannot run it after a fault): stop, UV off, lift A clear; what
        the devices say afterwards."""
        report = self._stopper().stop(self._release_z())
        self._emit_safe("/device", {"device": "cell", "command": "fault_stop",
                                    "args": {"reason": reason, "problems": report.problems}})
        return report

    def _check_safe_state(self) -> SafeStopReport:
        """The safe state checked from the devices; if the tree's own safe stop left it short, the runner's
        safe stop runs once more (it lifts from where A is) and the check is repeated."""
        stopper = self._stopper()
        report = stopper.check(SafeStopReport(), self._release_z())
        if report.safe or self._finished_assembly():
            return report
        return self._safe_stop("safe state not reached: " + "; ".join(report.unsafe))

    def _finished_assembly(self) -> bool:
        """The tree released A and lifted the sucker: nothing more to make safe than it did."""
        return self.cycle_time_s is not None

    def _emit_safe(self, topic: str, payload: dict[str, Any]) -> None:
        self._guarded(lambda: self._emit(topic, payload))

    def _end_supervision(self, supervisor: Supervisor, outcome: str, reason: str, leaf: str | None) -> None:
        """The supervisor's last transition, from wherever it is (never raising: the run is already over)."""
        if outcome == "success":
            event, why = "complete", "assembled"
        elif outcome == "aborted":
            event = "estop" if reason.startswith("estop") else "abort"
            why = f"{leaf}: {reason}" if leaf else reason
        else:
            event, why = "fail", f"{leaf}: {reason}" if leaf else reason
        try:
            if supervisor.state == "idle":
                supervisor.send("load", reason="stopping before the start")
            if supervisor.state == "paused" and event == "fail":
                event = "abort"
            supervisor.send(event, reason=why)
        except Exception as error:  # noqa: BLE001 - e.g. the log failed while the transition was written
            log.warning("supervisor: %r", error)

    # --- supervision: pause, resume, abort -----------------------------------------------------

    def _check_pauses(self, config: CellConfig) -> None:
        """Scripted pauses must fit the run: each asked for and held within run.max_sim_time_s."""
        limit_s = config.run.max_sim_time_s
        for at_s, hold_s in self._pauses:
            inside = all(math.isfinite(v) and 0.0 <= v <= limit_s for v in (at_s, hold_s))
            if not inside:
                raise ConfigError(f"--pause-at {at_s:g}:{hold_s:g}: the time and the hold must each lie within "
                                  f"[0, run.max_sim_time_s = {limit_s:g}] s")

    def request_pause(self) -> None:
        """Pause at the next safe point (thread- and signal-safe: it only sets a flag)."""
        self._pause_requested = True

    def request_resume(self) -> None:
        self._resume_requested = True

    def request_abort(self, reason: str = "operator_abort") -> None:
        """Abort safely at the end of the current tick (e.g. Ctrl-C)."""
        self._abort_requested = reason

    def _pause_due(self) -> bool:
        return self._pause_requested or bool(self._pauses and self._pauses[0][0] * NS_PER_S <= self.clock.now_ns())

    def _at_safe_point(self) -> bool:
        """Between ticks with nothing in flight: no stage moving and the UV lamp off (a pause asked for
        during the cure waits for its end). Servo periods then restart at the next boundary."""
        devices = self.devices
        return not any(stage.is_moving() for stage in (devices.w1, devices.w4, devices.w5)) and not devices.uv.is_on()

    def _hold(self, supervisor: Supervisor) -> str | None:
        """Paused: run time passes, the tree is not ticked, the devices hold. Returns a stop reason if an
        e-stop or an abort comes meanwhile, None once resumed."""
        hold_s = self._pauses.pop(0)[1] if self._pauses and not self._pause_requested else None
        self._pause_requested = self._resume_requested = False
        supervisor.send("pause", reason=f"operator pause at a safe point, tick {self.tick}")
        paused_at_ns = self.clock.now_ns()
        resume_ns = None if hold_s is None else paused_at_ns + round(hold_s * NS_PER_S)
        try:
            while True:
                stop = self._external_stop()
                if stop is not None:
                    return stop
                if self._resume_requested or (resume_ns is not None and self.clock.now_ns() >= resume_ns):
                    break
                if self.rec.failed:
                    return self._log_fault()
                self.clock.advance(self.config.run.tick_s)
        finally:
            self._paused_ns += self.clock.now_ns() - paused_at_ns  # a pause does not count toward max_sim_time_s
        self._resume_requested = False
        supervisor.send("resume", reason=f"resumed after {'operator request' if hold_s is None else f'{hold_s:.1f} s'}")
        return None

    def _external_stop(self) -> str | None:
        """Supervision between ticks: e-stop, the vacuum watchdog (from the first tick: the preparation left
        A held), an operator's abort or a signal."""
        if self.sim is not None and self.sim.estop_requested(self.clock.now_ns()):
            return "estop"
        if not self.ctx.part_released and not self.devices.vacuum.is_on():
            return "fault:vacuum:vacuum_loss"
        if self._abort_requested is not None:
            return self._abort_requested
        if self.should_abort is not None:
            return self.should_abort()
        return None

    def _conclude(self, root: py_trees.behaviour.Behaviour, assembly: py_trees.behaviour.Behaviour) -> _Stop:
        """How the tree ended: assembled, or a leaf's failure answered by the tree's own safe stop (the
        runner's runs too if that did not complete)."""
        if assembly.status == Status.SUCCESS:
            return _Stop("success", "", None, safe_stop=False)
        failure = next((f for f in reversed(self.ctx.failures) if f.leaf != "SafeStop"), None)
        reason = failure.reason if failure else reason_of(assembly)
        leaf = failure.leaf if failure else None
        safe = next(node for node in root.iterate() if node.name == SAFE_ABORT)
        if safe.status == Status.SUCCESS:
            return _Stop("aborted", reason, leaf, safe_stop=False)
        return _Stop("failed", f"{reason}; the tree's safe stop did not complete", leaf)


def run_assembly(config: CellConfig, seed: int, out: Path, **kwargs: Any) -> RunResult:
    """Run one assembly (on the simulated cell unless the config names another driver), logged to `out` (MCAP)."""
    return Run(config, seed, out, **kwargs).execute()
