"""B's attitude from the LTMI (the paper's own method for A, applied to B's top surface) and its trim.

The side views measure B's edge; in the paper world their error is ~0.1-0.2 deg (rim shape, calibration of
the rotation matrices), while three LTMI points 3.8 mm apart on B's flat top measure its normal to ~0.01
deg (their per-surface error is common to the three and cancels; see the derivation in TRIM_TOLERANCE_DEG).
So after the side-view servo has brought B near A's attitude, the LTMI measures B's plane and W5 turns B
by what is left, open loop through the calibrated J1 (eq 20 without the loop): the step is a few tenths of
a degree, where J1's calibration error of a few per cent leaves a few thousandths.
"""

from __future__ import annotations

import numpy as np
import py_trees
from py_trees.common import Status
from py_trees.composites import Selector, Sequence

from behaviors.leaf import CellLeaf
from behaviors.ltmi import PointFn
from behaviors.stages import ltmi_point
from perception import attitude

Behaviour = py_trees.behaviour.Behaviour

B_PLANE_RADIUS_MM = 2.2
"""Radius (mm) of B's three top-surface points around B's centre: outside the counterbore (1.525 mm) by more
than B's nominal-place uncertainty (0.2 mm) and the spot, inside B's 4 mm rim; the point at 90 deg is the
height reference the depth uses (behaviors.stages.TOP_REFERENCE_MM)."""

TRIM_TOLERANCE_DEG = 0.02
"""Largest view-attitude difference (deg) between A's and B's LTMI normals left untrimmed. Derived: each
normal comes from three points averaged over `ltmi_samples_attitude` readings of ~0.67 um noise: B's over a
3.8 mm triangle (~0.01 deg, 1 sigma, with one reading), A's over a 1.7 mm one (~0.025 deg); W5's smallest
useful step is its repeatability, ~0.005 deg. Below 0.02 deg a step would move B by less than the
measurement can tell."""


def b_top_point(index: int) -> PointFn:
    """P_index (1..3) of the guide pattern (eqs 1-2) at B_PLANE_RADIUS_MM around `b/center_mm`."""

    def point(leaf: CellLeaf, attempt: int) -> tuple[float, float]:
        points = attitude.guide_points_mm(leaf.get("b/center_mm"), B_PLANE_RADIUS_MM,
                                          rotation_deg=20.0 * attempt)
        return float(points[index - 1][0]), float(points[index - 1][1])

    return point


class ComputeBPlane(CellLeaf):
    """B's top-surface normal from the LTMI points `b/top_p1..3` (eqs 3-5 applied to B)."""

    def __init__(self, name: str) -> None:
        super().__init__(name, reads=("b/top_p1", "b/top_p2", "b/top_p3"), writes=("b/normal_ltmi",))

    def update(self) -> Status:
        points = [np.asarray(self.get(f"b/top_p{i}")) for i in (1, 2, 3)]
        normal = attitude.normal_from_points(*points)
        self.set("b/normal_ltmi", tuple(float(c) for c in normal))
        cal = self.ctx.calibration
        phi = attitude.view_attitudes_deg(normal, cal.R_c2_w1, cal.R_c3_w1)
        self.perception("b_plane", True, "", {"normal": [float(c) for c in normal], "phi_deg": list(phi)}, {})
        return Status.SUCCESS


class TrimBAttitude(CellLeaf):
    """Turn B (W5) by the view-attitude difference between B's and A's LTMI normals, once, through J1.

    Writes `attitude/trim_deg` (the view-attitude error trimmed, deg; zeros when within TRIM_TOLERANCE_DEG)
    and `attitude/error_deg` (the error B's LTMI normal showed before the trim). SUCCESS when W5 has stopped.
    """

    def __init__(self, name: str) -> None:
        super().__init__(name, reads=("b/normal_ltmi", "a/normal"), writes=("attitude/trim_deg", "attitude/error_deg"))

    def initialise(self) -> None:
        super().initialise()
        cal = self.ctx.calibration
        phi_b = np.asarray(attitude.view_attitudes_deg(self.get("b/normal_ltmi"), cal.R_c2_w1, cal.R_c3_w1))
        phi_a = np.asarray(attitude.view_attitudes_deg(self.get("a/normal"), cal.R_c2_w1, cal.R_c3_w1))
        error = phi_b - phi_a
        self.set("attitude/error_deg", (float(error[0]), float(error[1])))
        if float(np.max(np.abs(error))) <= TRIM_TOLERANCE_DEG:
            self.set("attitude/trim_deg", (0.0, 0.0))
            self.feedback_message = f"B parallel to A within {TRIM_TOLERANCE_DEG} deg: {np.round(error, 4)}"
            return
        # AttitudeStep's convention: a view error e is removed by turning W5 by -J1^-1 e.
        step = -np.linalg.solve(np.asarray(cal.J1), error)
        w5 = self.ctx.devices.w5
        target = w5.target()
        goal = {"theta_x": target["theta_x"] + float(step[0]), "theta_y": target["theta_y"] + float(step[1])}
        self.command("w5", "move_to", **goal)
        w5.move_to(goal)
        self.set("attitude/trim_deg", (float(error[0]), float(error[1])))
        self.feedback_message = f"trimming {np.round(error, 4)} deg (W5 {np.round(step, 4)} deg)"

    def update(self) -> Status:
        return Status.RUNNING if self.ctx.devices.w5.is_moving() else Status.SUCCESS


SECOND_TRIM_ABOVE_DEG = 0.1
"""A trim larger than this (deg) is measured and trimmed once more: J1's calibration error (~1 %) and W5's
landing leave a few thousandths of a degree per tenth trimmed. It happens when the side-view servo could not
finish (B's edge untrusted where B is nearly level in a view: its near and far rims then form the edge at
depths 8 mm apart, and one lens cannot focus both)."""


class TrimWasSmall(CellLeaf):
    """SUCCESS when the last trim was within SECOND_TRIM_ABOVE_DEG (or none); FAILURE `trim_large` otherwise."""

    def __init__(self, name: str) -> None:
        super().__init__(name, reads=("attitude/trim_deg",))

    def update(self) -> Status:
        trim = np.asarray(self.get("attitude/trim_deg"))
        if float(np.max(np.abs(trim))) <= SECOND_TRIM_ABOVE_DEG:
            return Status.SUCCESS
        return self.fail("trim_large", f"trimmed {np.round(trim, 3)} deg: measuring B again")


def _plane_and_trim(name: str, retries: int, samples: int) -> Behaviour:
    children: list[Behaviour] = [
        ltmi_point(f"{name}Top{i}", b_top_point(i), f"b/top_p{i}", ("b/center_mm",), retries, samples)
        for i in (1, 2, 3)
    ]
    children += [ComputeBPlane(f"{name}Plane"), TrimBAttitude(f"{name}Trim")]
    return Sequence(name, memory=True, children=children)


def measure_and_trim_b(retries: int, samples: int) -> Behaviour:
    """LTMI on B's top at three points (each retried on a dropout), B's normal, and the trim of B to A; once
    more if that trim was large."""
    return Sequence("MeasureAndTrimB", memory=True, children=[
        _plane_and_trim("MeasureB", retries, samples),
        Selector("TrimmedFinely", memory=True, children=[
            TrimWasSmall("TrimWasSmall"), _plane_and_trim("RemeasureB", retries, samples)]),
    ])
