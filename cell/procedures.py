"""Blocking device procedures for calibration routines (not for the tree): move, grab, read, focus.

Each waits by advancing the injected clock, so the same code paces real hardware (wall clock) and runs
the simulated cell as fast as the CPU allows.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from devices.clock import Clock
from devices.protocols import Camera, DeviceError, Ltmi, Stage
from perception import focus

POLL_S = 0.05


def wait_until_still(stage: Stage, clock: Clock, timeout_s: float = 120.0) -> None:
    """Advance the clock until `stage` has stopped; DeviceError after `timeout_s`."""
    waited = 0.0
    while stage.is_moving():
        if waited > timeout_s:
            stage.stop()
            raise DeviceError(stage.name, "stage_timeout", f"still moving after {timeout_s:.0f} s")
        clock.advance(POLL_S)
        waited += POLL_S


def move(stage: Stage, clock: Clock, targets: Mapping[str, float]) -> dict[str, float]:
    """Move and wait; returns the position reached."""
    stage.move_to(targets)
    wait_until_still(stage, clock)
    return stage.position()


def grab(camera: Camera, clock: Clock) -> np.ndarray:
    """One exposure, waited for; the image (rows, cols) uint8."""
    camera.trigger()
    while not camera.frame_ready():
        clock.advance(POLL_S)
    return camera.read_frame().image


def read_height_mm(ltmi: Ltmi, clock: Clock) -> float | None:
    """One LTMI reading: height above C1's focal plane (mm), or None (no surface)."""
    ltmi.trigger()
    while not ltmi.reading_ready():
        clock.advance(POLL_S)
    return ltmi.read().height_mm


def autofocus(stage: Stage, camera: Camera, clock: Clock, center_z_mm: float, half_range_mm: float = 0.08,
              step_mm: float = 0.01) -> float:
    """Coarse then fine z sweep of `stage` (carrying `camera`); leaves the stage at the peak (mm)."""
    z_mm = center_z_mm
    for half, step in ((half_range_mm, step_mm), (1.5 * step_mm, step_mm / 4.0)):
        zs, scores = [], []
        for z in np.arange(z_mm - half, z_mm + half + 1e-9, step):
            zs.append(move(stage, clock, {"z": float(z)})["z"])
            scores.append(focus.measure(grab(camera, clock), "tenengrad"))
        z_mm = float(focus.peak(np.asarray(zs), np.asarray(scores)).z_mm)
    move(stage, clock, {"z": z_mm})
    return z_mm
