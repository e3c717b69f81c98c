"""What every leaf of the assembly tree is given at `setup()`: devices, clock, calibration, parameters.

Leaves get nothing else: no simulator truth, no OS clock. The runner builds one `CellContext` per run.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from behaviors.params import ControlParams, ProcessParams
from devices.clock import Clock
from devices.protocols import CellDevices
from perception.calibration import CellCalibration

Emit = Callable[[str, dict[str, Any]], None]
Roi = tuple[int, int, int, int]


class EmitFrame(Protocol):
    """Log a camera frame: a preview, or (`full`) lossless, cropped to `roi` = (u0, v0, u1, v1) if given."""

    def __call__(self, camera: str, image: np.ndarray, *, full: bool = False, reason: str = "",
                 roi: Roi | None = None) -> None: ...


@dataclass(frozen=True)
class Preparation:
    """The operator's preparation (paper section IV, step 0): rough places, not measurements.

    World (W1) frame, mm. A is held and in the top view; B is in the common field of C2 and C3.
    """

    a_center_xy_mm: tuple[float, float]
    a_top_z_mm: float
    b_center_xy_mm: tuple[float, float]
    b_floor_z_mm: float


@dataclass(frozen=True)
class FailureRecord:
    """A leaf's structured failure: machine-readable `reason` and a message for people."""

    leaf: str
    leaf_id: str
    reason: str
    message: str
    t_ns: int


def _discard(topic: str, payload: dict[str, Any]) -> None:
    """Default sink: drop events (unit tests that do not look at the log)."""


def _discard_frame(camera: str, image: np.ndarray, *, full: bool = False, reason: str = "",
                   roi: Roi | None = None) -> None:
    """Default frame sink: drop frames."""


@dataclass
class CellContext:
    """Handles shared by all leaves of one run."""

    devices: CellDevices
    clock: Clock
    calibration: CellCalibration
    preparation: Preparation
    process: ProcessParams = field(default_factory=ProcessParams)
    control: ControlParams = field(default_factory=ControlParams)
    emit: Emit = _discard
    emit_frame: EmitFrame = _discard_frame
    failures: list[FailureRecord] = field(default_factory=list)
    blackboard_writes: list[tuple[str, Any, Any, str]] = field(default_factory=list)
    part_released: bool = False  # set by the release leaf: from then on the vacuum may be off
    release_w4_z_mm: float | None = None  # W4's z when the vacuum let go of A (the safe stop lifts from it)

    def now_s(self) -> float:
        """Run time in seconds."""
        return self.clock.now_ns() / 1e9
