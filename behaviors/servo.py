"""Closed-loop servos as trees: one control period is a Sequence, `ServoLoop` repeats it until settled.

A servo's state (controller memory, settle counter, period clock) lives in a `Servo` object shared by the
leaves of one subtree; `ServoLoop.initialise()` resets it, so a `Retry` around the loop starts afresh.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import py_trees
from py_trees.common import Status

from behaviors.context import CellContext, FailureRecord
from behaviors.controllers import IncrementalPI, IncrementalPID, SettleCounter
from behaviors.leaf import CellLeaf
from behaviors.params import ServoParams


@dataclass
class Servo:
    """State of one servo: controller I, II (PI, vector) or III (PID, scalar), settle rule, period count."""

    name: str
    params: ServoParams
    unit: str
    controller: IncrementalPI | IncrementalPID
    settle: SettleCounter = field(init=False)
    periods: int = 0
    next_boundary_s: float | None = None
    last_error: list[float] = field(default_factory=list)
    reacquisitions: int = 0
    still_errors: list[list[float]] = field(default_factory=list)  # errors of the periods held still, in a row
    mean_stepped: bool = False  # the settle rule on the mean has stepped once this run

    def __post_init__(self) -> None:
        self.settle = SettleCounter(self.params.tolerance, self.params.n_settle)

    def reset(self) -> None:
        self.controller.reset()
        self.settle.reset()
        self.periods = 0
        self.next_boundary_s = None
        self.last_error = []
        self.reacquisitions = 0
        self.still_errors = []
        self.mean_stepped = False


def pi_servo(name: str, params: ServoParams, jacobian: np.ndarray, unit: str) -> Servo:
    """Servo with the incremental PI controller of eq (20) or (21)."""
    return Servo(name, params, unit, IncrementalPI(params.kp, params.ki, np.asarray(jacobian, dtype=float)))


def pid_servo(name: str, params: ServoParams, unit: str) -> Servo:
    """Servo with the incremental PID controller of eq (22)."""
    return Servo(name, params, unit, IncrementalPID(params.kp, params.ki, params.kd))


class ServoLoop(py_trees.decorators.Decorator):
    """Repeat one control period (the child) until the servo has settled for n_T periods.

    SUCCESS when settled; FAILURE when the child fails (reason passed on) or after `max_periods`
    periods without settling (reason `not_converged`).
    """

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, servo: Servo) -> None:
        super().__init__(name=name, child=child)
        self.servo = servo
        self.reason = ""
        self._ctx: CellContext | None = None

    def setup(self, **kwargs: Any) -> None:
        context = kwargs.get("context")
        self._ctx = context if isinstance(context, CellContext) else None

    def _fail(self, reason: str, message: str) -> Status:
        self.reason = reason
        self.feedback_message = f"{reason}: {message}"
        if self._ctx is not None:
            self._ctx.failures.append(FailureRecord(self.name, str(self.id), reason, message,
                                                    self._ctx.clock.now_ns()))
        return Status.FAILURE

    def initialise(self) -> None:
        self.servo.reset()
        self.reason = ""

    def update(self) -> Status:
        child = self.decorated.status
        if child == Status.FAILURE:
            self.reason = "period_failed"
            self.feedback_message = f"period {self.servo.periods} failed"
            return Status.FAILURE
        if child != Status.SUCCESS:
            return Status.RUNNING
        if self.servo.settle.settled:
            self.feedback_message = f"settled after {self.servo.periods} periods"
            return Status.SUCCESS
        if self.servo.periods >= self.servo.params.max_periods:
            return self._fail("not_converged", f"error {np.round(self.servo.last_error, 4).tolist()} "
                              f"{self.servo.unit} after {self.servo.periods} periods")
        self.feedback_message = f"period {self.servo.periods}: error {np.round(self.servo.last_error, 4)}"
        return Status.RUNNING


class WaitPeriod(CellLeaf):
    """Start of a control period: wait for the servo's next period boundary (period_s apart)."""

    def __init__(self, name: str, servo: Servo) -> None:
        super().__init__(name)
        self.servo = servo

    def initialise(self) -> None:
        super().initialise()
        now = self.ctx.now_s()
        if self.servo.next_boundary_s is None or self.servo.next_boundary_s < now:
            # First period, or the previous one overran: start now rather than bunching periods.
            self.servo.next_boundary_s = now
        self._start_s = self.servo.next_boundary_s
        self.servo.next_boundary_s = self._start_s + self.servo.params.period_s

    def update(self) -> Status:
        return Status.SUCCESS if self.ctx.now_s() >= self._start_s - 1e-9 else Status.RUNNING


def mean_offset_step(servo: Servo) -> np.ndarray | None:
    """The model step (delta u, as the controller's) that removes the mean error of the n_T periods the servo
    has just settled over, when that mean exceeds `settle_mean_tolerance`; None when it does not (or no
    such rule is set). The mean of n_T readings of a still stage has 1/sqrt(n_T) of one reading's noise."""
    tolerance = servo.params.settle_mean_tolerance
    if tolerance is None or servo.mean_stepped or len(servo.still_errors) < servo.params.n_settle:
        return None
    mean = np.mean(np.asarray(servo.still_errors[-servo.params.n_settle:], dtype=float), axis=0)
    if float(np.max(np.abs(mean))) <= tolerance:
        return None
    controller = servo.controller
    if isinstance(controller, IncrementalPI):
        return np.asarray(controller.inverse_jacobian @ mean)
    return np.atleast_1d(mean)


class ServoStep(CellLeaf):
    """End of a control period: error in, settle rule, controller step out to a stage, wait for it.

    Subclasses implement `error()` (vector in the servo's unit) and `apply(delta_u)` (command the
    joints and return the commanded step, for the log).
    """

    def __init__(self, name: str, servo: Servo, *, reads: tuple[str, ...] = (),
                 writes: tuple[str, ...] = ()) -> None:
        super().__init__(name, reads=reads, writes=writes)
        self.servo = servo

    def error(self) -> np.ndarray:
        raise NotImplementedError

    def apply(self, delta_u: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def stage_moving(self) -> bool:
        return False

    def initialise(self) -> None:
        super().initialise()
        servo = self.servo
        error = np.atleast_1d(self.error())
        servo.periods += 1
        servo.last_error = [float(e) for e in error]
        in_tolerance = float(np.max(np.abs(error))) <= servo.params.tolerance
        servo.settle.update(float(np.max(np.abs(error))))
        if in_tolerance:
            servo.still_errors.append(servo.last_error)
        else:
            servo.still_errors = []
        step = self._controller_step(error)
        output: np.ndarray = np.zeros_like(error)
        mean_step = False
        # Inside tolerance the joints hold still: a step that small is below the stage's repeatability,
        # and every move would add its landing error to the error being settled.
        if not in_tolerance:
            output = np.atleast_1d(self.apply(step))
        elif servo.settle.settled and (offset := mean_offset_step(servo)) is not None:
            # One such step per run; one more period inside tolerance then confirms it (the step is the
            # model's, of a tenth of a micrometre: it cannot throw the servo far).
            output = np.atleast_1d(self.apply(offset))
            servo.settle.count = servo.params.n_settle - 1
            servo.still_errors = []
            servo.controller.reset()
            servo.mean_stepped = mean_step = True
        payload: dict[str, Any] = {
            "controller": servo.name, "period": servo.periods, "error": servo.last_error,
            "output": [float(o) for o in output], "unit": servo.unit, "in_tolerance": in_tolerance,
            "settled_count": servo.settle.count, "mean_step": mean_step,
        }
        self.ctx.emit("/controller", payload)

    def _controller_step(self, error: np.ndarray) -> np.ndarray:
        """Delta u of the paper's controller; or, far from the target, a feed-forward step of the
        calibrated model (coarse-to-fine within the servo), after which the controller starts afresh."""
        servo, params = self.servo, self.servo.params
        if params.feedforward_above is not None and float(np.max(np.abs(error))) > params.feedforward_above:
            controller = servo.controller
            controller.reset()
            if isinstance(controller, IncrementalPI):
                return np.asarray(params.feedforward_gain * (controller.inverse_jacobian @ error))
            return np.atleast_1d(params.feedforward_gain * error)
        return np.atleast_1d(servo.controller.step(error))

    def update(self) -> Status:
        return Status.RUNNING if self.stage_moving() else Status.SUCCESS
