"""Protocols of the cell's devices. The tree talks to hardware only through these.

Conventions (the whole project relies on them):
- World frame = the frame of stage W1 (camera stage), mm, z up.
- Linear axes in mm, rotary axes in deg. Commands are absolute targets unless named `*_by`.
- A command returns at once; motion, exposure and readings take run time (the injected clock).
  Poll `is_moving()` / `frame_ready()` / `reading_ready()`.
- Device faults raise `DeviceError` (a fault, aborts the run safely); refused unsafe commands raise
  `InterlockError`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np


class DeviceError(RuntimeError):
    """A device did not do what it was told (stall, dead sensor, timeout). `code` is machine-readable."""

    def __init__(self, device: str, code: str, message: str) -> None:
        super().__init__(f"{device}: {code}: {message}")
        self.device = device
        self.code = code


class InterlockError(DeviceError):
    """A command refused because it would be unsafe (release before cure, z before x-y, soft limits)."""


@runtime_checkable
class Stage(Protocol):
    """A multi-axis stage. Axis names: 'x', 'y', 'z' (mm), 'theta_x', 'theta_y', 'theta_z' (deg)."""

    name: str
    axes: tuple[str, ...]

    def position(self) -> dict[str, float]:
        """Current measured position of every axis (mm or deg)."""
        ...

    def target(self) -> dict[str, float]:
        """The last commanded position of every axis."""
        ...

    def move_to(self, targets: Mapping[str, float]) -> None:
        """Start an absolute move of the named axes; others keep their targets."""
        ...

    def is_moving(self) -> bool:
        """True while any axis is still travelling."""
        ...

    def stop(self) -> None:
        """Stop at once where the stage is (idempotent)."""
        ...


@dataclass(frozen=True)
class Frame:
    """One camera image. `image` is (rows, cols) uint8; pixel (u, v) = (column, row)."""

    camera: str
    image: np.ndarray
    t_ns: int
    seq: int
    um_per_px: float


@runtime_checkable
class Camera(Protocol):
    name: str
    shape: tuple[int, int]  # (rows, cols)

    def trigger(self) -> None:
        """Start one exposure."""
        ...

    def frame_ready(self) -> bool:
        """True once the triggered exposure can be read."""
        ...

    def read_frame(self) -> Frame:
        """The triggered frame; raises DeviceError if none is ready or the camera is dead."""
        ...


@dataclass(frozen=True)
class LtmiReading:
    """One LTMI reading: height of the surface at the laser spot above C1's focal plane, in mm.

    The focal plane of the top-view camera C1 is at world z = W1.z, so the surface is at world
    z = W1.z + height_mm. `height_mm` is None when there was no reading (hole, off the part, stain,
    out of range).
    """

    height_mm: float | None
    t_ns: int
    reason: str = ""


@runtime_checkable
class Ltmi(Protocol):
    name: str

    def trigger(self) -> None:
        """Start one reading."""
        ...

    def reading_ready(self) -> bool: ...

    def read(self) -> LtmiReading: ...


@runtime_checkable
class Vacuum(Protocol):
    name: str

    def vacuum_on(self) -> None: ...

    def vacuum_off(self) -> None:
        """Release the part. Refused (InterlockError) while the glue is not cured."""
        ...

    def is_on(self) -> bool: ...


@runtime_checkable
class UvLamp(Protocol):
    name: str

    def uv_on(self) -> None: ...

    def uv_off(self) -> None: ...

    def is_on(self) -> bool: ...

    def dose_s(self) -> float:
        """Seconds of exposure at nominal intensity delivered since the run started."""
        ...


@dataclass
class CellDevices:
    """Every device of the cell, as the tree sees them."""

    w1: Stage  # camera stage: x, y, z (C1 + LTMI)
    w4: Stage  # part A (sucker): x, y, z
    w5: Stage  # part B (gripper): theta_x, theta_y, theta_z, z
    c1: Camera  # top view
    c2: Camera  # front view (optic axis along y)
    c3: Camera  # side view (optic axis along x)
    ltmi: Ltmi
    vacuum: Vacuum
    uv: UvLamp
    extras: dict[str, object] = field(default_factory=dict)
