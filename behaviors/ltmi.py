"""LTMI leaf: guide the laser spot to a point with W1 (eqs 1-2), take one reading, give its 3-D point."""

from __future__ import annotations

import math
from collections.abc import Callable

from py_trees.common import Status

from behaviors.geometry import ltmi_w1_target_mm
from behaviors.leaf import CellLeaf
from devices.protocols import DeviceError, LtmiReading

PointFn = Callable[[CellLeaf, int], tuple[float, float]]


def poll_ltmi(leaf: CellLeaf, triggered: bool) -> tuple[bool, LtmiReading | None]:
    """One tick of taking a reading once W1 has stopped: (triggered now, the reading or None while waiting).
    Triggers the LTMI on the first tick W1 is still, and returns the reading once it is ready."""
    ltmi = leaf.ctx.devices.ltmi
    if leaf.ctx.devices.w1.is_moving():
        return triggered, None
    if not triggered:
        ltmi.trigger()
        return True, None
    if not ltmi.reading_ready():
        return True, None
    return True, ltmi.read()


class MeasureLtmiPoint(CellLeaf):
    """Measure the surface point under world x, y = `point(leaf, attempt)` (mm); write (x, y, z) mm.

    `attempt` counts the tries since the last success, so a Retry probes a nearby point (a stain or a
    dropout at the first place does not stop the measurement). The height is the mean of `samples`
    readings (noise falls with their square root; each costs one reading time). FAILURE `ltmi_no_reading`.
    """

    def __init__(self, name: str, point: PointFn, out_key: str, *, reads: tuple[str, ...] = (),
                 samples: int = 1) -> None:
        super().__init__(name, reads=reads, writes=(out_key,))
        if samples < 1:
            raise ValueError(f"{name}: expected at least one LTMI sample, got {samples}")
        self.point = point
        self.out_key = out_key
        self.samples = samples
        self.attempt = 0

    def initialise(self) -> None:
        super().initialise()
        self._target = self.point(self, self.attempt)
        x, y = ltmi_w1_target_mm(self._target, self.ctx.calibration)
        self.command("w1", "move_to", x=x, y=y)
        self.ctx.devices.w1.move_to({"x": x, "y": y})
        self._triggered = False
        self._heights: list[float] = []

    def update(self) -> Status:
        ltmi = self.ctx.devices.ltmi
        self._triggered, reading = poll_ltmi(self, self._triggered)
        if reading is None:
            return Status.RUNNING
        w1 = self.ctx.devices.w1.position()
        dx, dy = self.ctx.calibration.ltmi_offset_mm
        self.ctx.emit("/device", {"device": "ltmi", "command": "reading",
                                  "args": {"height_mm": reading.height_mm, "reason": reading.reason,
                                           "w1": w1}})
        if reading.height_mm is None:
            self.attempt += 1
            return self.fail("ltmi_no_reading", f"no reading at {self._target} ({reading.reason})")
        if not isinstance(reading.height_mm, (int, float)) or not math.isfinite(reading.height_mm):
            # A driver's NaN or inf is no measurement: a device fault, not a number fed to the controllers.
            raise DeviceError("ltmi", "bad_reading",
                              f"expected a finite height in mm or None, got {reading.height_mm!r}")
        self._heights.append(reading.height_mm)
        if len(self._heights) < self.samples:
            ltmi.trigger()
            return Status.RUNNING
        self.attempt = 0
        point = (w1["x"] + dx, w1["y"] + dy, w1["z"] + sum(self._heights) / len(self._heights))
        self.set(self.out_key, point)
        self.feedback_message = f"z = {point[2]:.4f} mm"
        return Status.SUCCESS
