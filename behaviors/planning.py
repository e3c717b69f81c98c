"""Targets computed from measurements (instant leaves and target functions): planes, depths, moves."""

from __future__ import annotations

import numpy as np
from py_trees.common import Status

from behaviors.geometry import coaxial_offset_um
from behaviors.leaf import CellLeaf
from behaviors.servo import Servo


def plane_z_mm(point: tuple[float, float, float], normal: tuple[float, float, float],
               xy_mm: tuple[float, float]) -> float:
    """z (mm) at `xy_mm` of the plane through `point` with unit `normal` (n_z > 0)."""
    n = np.asarray(normal, dtype=float)
    return float(point[2] - (n[0] * (xy_mm[0] - point[0]) + n[1] * (xy_mm[1] - point[1])) / n[2])


def centre_error_um(leaf: CellLeaf) -> np.ndarray:
    """Top-view error (x, y um) of A's inner circle against its coaxial place over B's hole."""
    process = leaf.ctx.process
    seen_um = (np.asarray(leaf.get("a/center_px")) - np.asarray(leaf.get("b/center_px"))) * \
        leaf.ctx.calibration.c1_um_per_px
    height_um = process.glue_gap_um + process.a_thickness_mm * 1000.0
    return seen_um - coaxial_offset_um(leaf.get("a/normal"), height_um)


class ComputeAPlane(CellLeaf):
    """A's upper-surface height (mm) at its inner-circle centre, from P1..P3 and its normal."""

    def __init__(self, name: str) -> None:
        super().__init__(name, reads=("a/p2", "a/normal", "a/center_mm"), writes=("a/top_center_z_mm",))

    def update(self) -> Status:
        z = plane_z_mm(self.get("a/p2"), self.get("a/normal"), self.get("a/center_mm"))
        self.set("a/top_center_z_mm", z)
        return Status.SUCCESS


class ComputeBFloor(CellLeaf):
    """B's counterbore floor height (mm) at B's centre; B is parallel to A after Stage I."""

    def __init__(self, name: str) -> None:
        super().__init__(name, reads=("b/floor_point", "a/normal", "b/center_mm"),
                         writes=("b/floor_center_z_mm",))

    def update(self) -> Status:
        z = plane_z_mm(self.get("b/floor_point"), self.get("a/normal"), self.get("b/center_mm"))
        self.set("b/floor_center_z_mm", z)
        return Status.SUCCESS


def a_thickness_mm(leaf: CellLeaf, measured: bool) -> float:
    """A's thickness (mm): as the cell measured it (`a/thickness_mm`) if `measured`, else the nominal one."""
    return float(leaf.get("a/thickness_mm")) if measured else leaf.ctx.process.a_thickness_mm


class ComputeDepthTarget(CellLeaf):
    """Target height (mm) of A's upper surface at the LTMI point: B's floor there + d_A + glue gap.

    W1's z has moved (refocus) since B's floor was measured, and each move lands with its repeatability
    error, which the LTMI's zero follows. B's top surface, measured then and now at the same place,
    carries that shift over to the floor height.

    The paper's target uses A's nominal thickness and the glue gap as such. `measured_thickness` uses A's
    thickness as the cell measured it (`a/thickness_mm`), `shrinkage_percent` widens the gap by the glue's
    shrinkage so that the cured film is the target.
    """

    def __init__(self, name: str, *, measured_thickness: bool = False, shrinkage_percent: float = 0.0) -> None:
        reads = ("depth/a_point", "b/floor_point", "a/normal", "b/top_ref_point", "depth/top_ref_point")
        super().__init__(name, reads=reads + (("a/thickness_mm",) if measured_thickness else ()),
                         writes=("depth/target_z_mm", "depth/cured_target_z_mm", "depth/point_xy"))
        self.measured_thickness = measured_thickness
        self.shrinkage_percent = shrinkage_percent

    def update(self) -> Status:
        a_point = self.get("depth/a_point")
        floor_z = plane_z_mm(self.get("b/floor_point"), self.get("a/normal"), (a_point[0], a_point[1]))
        now, then = self.get("depth/top_ref_point"), self.get("b/top_ref_point")
        shift_mm = now[2] - plane_z_mm(then, self.get("a/normal"), (now[0], now[1]))
        process = self.ctx.process
        gap_mm = process.glue_gap_um / 1000.0 / (1.0 - self.shrinkage_percent / 100.0)
        cured_mm = floor_z + shift_mm + a_thickness_mm(self, self.measured_thickness) + process.glue_gap_um / 1000.0
        target = cured_mm - process.glue_gap_um / 1000.0 + gap_mm
        self.set("depth/target_z_mm", target)
        self.set("depth/cured_target_z_mm", cured_mm)
        self.set("depth/point_xy", (a_point[0], a_point[1]))
        self.feedback_message = (f"target {target:.4f} mm, now {(a_point[2] - target) * 1000:+.1f} um "
                                 f"(reference shift {shift_mm * 1000:+.2f} um)")
        return Status.SUCCESS


class RecordPosition(CellLeaf):
    """Write a stage's current position {axis: value} to a blackboard key (to come back to it)."""

    def __init__(self, name: str, stage: str, key: str) -> None:
        super().__init__(name, writes=(key,))
        self.stage_name, self.key = stage, key

    def update(self) -> Status:
        self.set(self.key, dict(getattr(self.ctx.devices, self.stage_name).position()))
        return Status.SUCCESS


class ReacquireBudget(CellLeaf):
    """SUCCESS while the servo run has re-acquisitions left (each success spends one); `budget_spent`."""

    def __init__(self, name: str, servo: Servo) -> None:
        super().__init__(name)
        self.servo = servo

    def update(self) -> Status:
        budget = self.ctx.process.reacquire_budget
        if self.servo.reacquisitions >= budget:
            return self.fail("budget_spent", f"{self.servo.reacquisitions} of {budget} re-acquisitions spent")
        self.servo.reacquisitions += 1
        return Status.SUCCESS


class RecordMeasured(CellLeaf):
    """The controller's own final figures: centre (um), depth (um), attitude (deg) errors."""

    def __init__(self, name: str) -> None:
        super().__init__(name, reads=("a/center_px", "b/center_px", "a/normal", "depth/error_um",
                                      "attitude/error_deg"), writes=("measured",))

    def update(self) -> Status:
        centre = centre_error_um(self)
        attitude = self.get("attitude/error_deg")
        measured = {"center_um": float(np.hypot(*centre)), "depth_um": float(self.get("depth/error_um")),
                    "attitude_deg": float(np.hypot(*attitude))}
        self.set("measured", measured)
        self.feedback_message = ", ".join(f"{k} {v:.3f}" for k, v in measured.items())
        return Status.SUCCESS
