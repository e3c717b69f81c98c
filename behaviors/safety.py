"""The safe stop, shared by the tree's abort branch and the runner's fault path.

Safe means: motion stopped; A lifted clear of B by moving up only; the vacuum kept on unless the glue is
cured; UV off.
"""

from __future__ import annotations

from py_trees.common import Status

from behaviors.leaf import CellLeaf
from devices.protocols import CellDevices, DeviceError


def stop_all(devices: CellDevices) -> list[str]:
    """Stop every stage and switch the UV off; returns the problems met (never raises: one device failing,
    whatever the exception, never keeps the others from being stopped)."""
    problems = []
    for name in ("w1", "w4", "w5"):
        try:
            getattr(devices, name).stop()
        except Exception as error:  # noqa: BLE001 - the last line of defence goes on
            problems.append(f"{name}.stop: {type(error).__name__}: {error}"[:300])
    try:
        devices.uv.uv_off()
    except Exception as error:  # noqa: BLE001
        problems.append(f"uv.uv_off: {type(error).__name__}: {error}"[:300])
    return problems


def start_lift(devices: CellDevices, lift_mm: float) -> list[str]:
    """Start W4 moving straight up by `lift_mm` from where it is (z only: never x-y near B)."""
    try:
        z = devices.w4.position()["z"]
        devices.w4.move_to({"z": z + lift_mm})
    except DeviceError as error:
        return [str(error)]
    return []


class SafeStop(CellLeaf):
    """Abort branch: stop all motion, UV off, then lift A clear (up only); vacuum untouched."""

    def initialise(self) -> None:
        super().initialise()
        devices = self.ctx.devices
        self.problems = stop_all(devices)
        self.problems += start_lift(devices, self.ctx.process.lift_clear_mm)
        self.command("cell", "safe_stop", problems=self.problems)

    def update(self) -> Status:
        if self.ctx.devices.w4.is_moving():
            self.feedback_message = "lifting A clear"
            return Status.RUNNING
        self.feedback_message = "safe: stopped, A lifted, UV off" + (f"; {self.problems}" if self.problems else "")
        return Status.SUCCESS
