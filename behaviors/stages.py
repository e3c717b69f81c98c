"""Subtree factories, one per stage of the paper's process (section IV, Fig. 4).

Each returns a plain `Behaviour`; `cell.tree` composes them into the assembly tree.
"""

from __future__ import annotations

import numpy as np
import py_trees
from py_trees.composites import Parallel, Selector, Sequence
from py_trees.decorators import Retry

from behaviors.context import Preparation
from behaviors.focus import Autofocus, CenterFn
from behaviors.glue import CheckCured, CureGlue, EnsureVacuumOn, ReleaseVacuum
from behaviors.imaging import GrabFrame
from behaviors.leaf import CellLeaf
from behaviors.ltmi import MeasureLtmiPoint, PointFn
from behaviors.ltmi_guide import GuideView, guided_ltmi_point
from behaviors.measure import (
    ComputeAttitudeTarget,
    FitACentre,
    MatchACentre,
    MeasureBAttitude,
    MeasureCircle,
    MeasureCircleSteady,
)
from behaviors.motion import MoveStage, from_blackboard, move_by
from behaviors.params import ControlParams, ProcessParams
from behaviors.planning import (
    ComputeAPlane,
    ComputeBFloor,
    ComputeDepthTarget,
    ReacquireBudget,
    RecordMeasured,
    RecordPosition,
)
from behaviors.servo import ServoLoop, WaitPeriod, pi_servo, pid_servo
from behaviors.steps import AttitudeStep, CentreStep, DepthStep
from behaviors.timing import StageTimer
from perception.attitude import guide_points_mm
from perception.calibration import CellCalibration

Behaviour = py_trees.behaviour.Behaviour
PROBE_ROTATION_DEG = 20.0  # a retried LTMI point is probed this much further round the same circle


def guide_point(center_key: str, index: int, d_mm: float) -> PointFn:
    """Point P_index (1..3) of eqs (1)-(2) around the centre at `center_key`, turned on each retry."""

    def point(leaf: CellLeaf, attempt: int) -> tuple[float, float]:
        points = guide_points_mm(leaf.get(center_key), d_mm, rotation_deg=PROBE_ROTATION_DEG * attempt)
        return float(points[index - 1][0]), float(points[index - 1][1])

    return point


def ltmi_point(name: str, point: PointFn, out_key: str, reads: tuple[str, ...], retries: int,
          samples: int = 1) -> Behaviour:
    return Retry(f"Retry[{name}]", MeasureLtmiPoint(name, point, out_key, reads=reads, samples=samples), retries)


TOP_REFERENCE_MM = 2.2  # from B's centre: on B's top surface, outside the counterbore and A's shadow


def top_reference_point(leaf: CellLeaf, attempt: int) -> tuple[float, float]:
    """A point on B's top surface that A never covers: the LTMI's height reference across W1 z moves."""
    c = leaf.get("b/center_mm")
    angle = np.deg2rad(90.0 + PROBE_ROTATION_DEG * attempt)
    return float(c[0] + TOP_REFERENCE_MM * np.cos(angle)), float(c[1] + TOP_REFERENCE_MM * np.sin(angle))


def same_place_as(key: str) -> PointFn:
    """The x-y of an earlier LTMI point, on every attempt (a reference must be re-read where it was)."""

    def point(leaf: CellLeaf, attempt: int) -> tuple[float, float]:
        xyz = leaf.get(key)
        return float(xyz[0]), float(xyz[1])

    return point


def _w1_z(leaf: CellLeaf) -> float:
    return float(leaf.ctx.devices.w1.position()["z"])


def measure_a_attitude(prep: Preparation, process: ProcessParams) -> Behaviour:
    """Stage I, first half: focus on A, find its centre, LTMI at P1..P3, target attitude (eqs 1-7)."""
    r_in = process.a_inner_radius_mm
    children: list[Behaviour] = [
        Autofocus("FocusA", lambda leaf: prep.a_top_z_mm, "a/focus_z_mm",
                  half_range_mm=process.a_focus_half_range_mm, step_mm=process.focus_step_mm),
        GrabFrame("GrabA", "c1", "top/frame"),
        RecordPosition("RememberViewA", "w1", "w1/view_a"),
        MeasureCircle("FindACentre", "top/frame", (0.85 * r_in, 1.15 * r_in), "a/center_px_stage1", "a/center_mm"),
    ]
    # The LTMI guided by the top view to each point (behaviors.ltmi_guide), against A's rim in this frame.
    view = GuideView("a/center_mm", "top/frame", "w1/view_a", (r_in, process.a_outer_radius_mm))
    for i in (1, 2, 3):
        children.append(guided_ltmi_point(f"MeasureP{i}", guide_point("a/center_mm", i, process.guide_distance_mm),
                                          f"a/p{i}", ("a/center_mm",), process.ltmi_retries,
                                          process.ltmi_samples_attitude, view))
    children += [ComputeAttitudeTarget("AttitudeTarget"), ComputeAPlane("APlane")]
    return StageTimer("attitude_measure", Sequence("MeasureA", memory=True, children=children))


def attitude_servo(control: ControlParams, process: ProcessParams, cal: CellCalibration) -> Behaviour:
    """Stage I, second half: controller I (eq 20) turns B (W5) to A's attitude until settled n_T periods."""
    servo = pi_servo("attitude", control.attitude, np.asarray(cal.J1), "deg")
    period = Sequence("AttitudePeriod", memory=True, children=[
        WaitPeriod("AttitudeTick", servo),
        Parallel("GrabFrontSide", policy=py_trees.common.ParallelPolicy.SuccessOnAll(), children=[
            GrabFrame("GrabFront", "c2", "front/frame"), GrabFrame("GrabSide", "c3", "side/frame")]),
        MeasureBAttitude("MeasureBAttitude"),
        AttitudeStep("AttitudeStep", servo),
    ])
    loop = ServoLoop("AttitudeServo", period, servo)
    return StageTimer("attitude_servo", Retry("Retry[AttitudeServo]", loop, process.servo_retries))


def measure_b(prep: Preparation, process: ProcessParams) -> Behaviour:
    """Stage II, first step: top view over B, focus, B's centre; LTMI on B's counterbore floor (P2').

    B's centre is measured twice: once to guide the LTMI, and again after W1 has come back, because
    every W1 move lands with its repeatability error and the fine-centre servo compares A, later, with
    B's centre in this very view. W1 then stays put in x-y until the fine centring is done.
    """
    r_hole = process.b_hole_radius_mm
    radius = (0.85 * r_hole, 1.15 * r_hole)
    view_b = {"x": prep.b_center_xy_mm[0], "y": prep.b_center_xy_mm[1], "z": prep.b_floor_z_mm}
    children: list[Behaviour] = [
        MoveStage("ViewB", "w1", lambda leaf: dict(view_b)),
        Autofocus("FocusB", lambda leaf: prep.b_floor_z_mm, "b/focus_z_mm",
                  half_range_mm=process.b_focus_half_range_mm, step_mm=process.focus_step_mm / 2),
        RecordPosition("RememberViewB", "w1", "w1/view_b"),
        GrabFrame("GrabB", "c1", "top/frame"),
        MeasureCircle("FindBCentre", "top/frame", radius, "b/center_px", "b/center_mm"),
        # Guided by the top view against B's hole rim in this frame (behaviors.ltmi_guide), as the paper does.
        guided_ltmi_point("MeasureBFloor", guide_point("b/center_mm", 2, process.depth_guide_distance_mm),
                          "b/floor_point", ("b/center_mm",), process.ltmi_retries, process.ltmi_samples_depth,
                          GuideView("b/center_mm", "top/frame", "w1/view_b",
                                    (r_hole, process.b_counterbore_radius_mm))),
        ComputeBFloor("BFloor"),
        ltmi_point("MeasureBTopRef", top_reference_point, "b/top_ref_point", ("b/center_mm",), process.ltmi_retries,
              process.ltmi_samples_depth),
        MoveStage("BackOverB", "w1", from_blackboard("w1/view_b"), reads=("w1/view_b",)),
        b_reference("RegrabB", "FindBCentreAgain", process),
    ]
    return StageTimer("b_measure", Sequence("MeasureB", memory=True, children=children))


STEADY_FRAMES = 5  # frames of B's reference view: a shaken one must not become the reference
STEADY_RETRIES = 12  # each failed look waits 2 s: long enough for a passing vibration


def b_reference(grab_name: str, measure_name: str, process: ProcessParams) -> Behaviour:
    """B's centre in the view the fine centring will use: from frames checked to agree (steady camera)."""
    r_hole = process.b_hole_radius_mm
    look = Sequence(f"Look[{measure_name}]", memory=True, children=[
        GrabFrame(grab_name, "c1", "top/frames", keep_frames=STEADY_FRAMES),
        MeasureCircleSteady(measure_name, "top/frames", (0.85 * r_hole, 1.15 * r_hole), "b/center_px", "b/center_mm"),
    ])
    return Retry(f"Retry[{measure_name}]", look, STEADY_RETRIES)


def coarse_alignment(process: ProcessParams) -> Behaviour:
    """Stage II, coarse: open-loop W4 move in x, y first, then z to the approach height (never z first)."""

    def xy_target(leaf: CellLeaf) -> dict[str, float]:
        a, b = leaf.get("a/center_mm"), leaf.get("b/center_mm")
        current = leaf.ctx.devices.w4.target()
        return {"x": current["x"] + b[0] - a[0], "y": current["y"] + b[1] - a[1]}

    def z_target(leaf: CellLeaf) -> dict[str, float]:
        a_lower_z = leaf.get("a/top_center_z_mm") - process.a_thickness_mm
        b_top_z = leaf.get("b/floor_center_z_mm") + process.b_counterbore_depth_mm
        approach_z = b_top_z + process.approach_clearance_um / 1000.0
        return {"z": leaf.ctx.devices.w4.target()["z"] + approach_z - a_lower_z}

    reads = ("a/center_mm", "b/center_mm")
    return StageTimer("coarse", Sequence("Coarse", memory=True, children=[
        MoveStage("CoarseXY", "w4", xy_target, reads=reads),
        MoveStage("CoarseZ", "w4", z_target, reads=("a/top_center_z_mm", "b/floor_center_z_mm")),
    ]))


def _approach_focus_z(process: ProcessParams) -> CenterFn:
    def center(leaf: CellLeaf) -> float:
        b_top = leaf.get("b/floor_center_z_mm") + process.b_counterbore_depth_mm
        return float(b_top + process.approach_clearance_um / 1000.0 + process.a_thickness_mm)

    return center


def refocus(process: ProcessParams) -> Behaviour:
    """Stage II: the top view (still over B) refocused on A, now just above B; z only."""
    return StageTimer("refocus", Sequence("Refocus", memory=True, children=[
        Autofocus("FocusAB", _approach_focus_z(process), "ab/focus_z_mm", half_range_mm=0.08,
                  step_mm=process.focus_step_mm / 2, reads=("b/floor_center_z_mm",)),
    ]))


def fine_centre(control: ControlParams, process: ProcessParams, cal: CellCalibration,
                average_frames: int = 1) -> Behaviour:
    """Stage II, fine centre: controller II (eq 21) on the top-view error of A's inner circle against B's.

    A's centre: template match; if untrusted, re-acquire (refocus, retake, rematch) within a budget; then
    the robust circle fit. If all fail the period fails and the assembly aborts safely.
    """
    servo = pi_servo("centre", control.centre, np.asarray(cal.J2), "um")
    reacquire = Sequence("Reacquire", memory=True, children=[
        ReacquireBudget("ReacquireBudget", servo),
        # Near focus already: a short sweep whose curve is flat-topped (depth of field), so a low bar.
        Autofocus("RefocusAB", _w1_z, "ab/focus_z_mm", half_range_mm=0.04, step_mm=0.02, min_contrast=1.05),
        GrabFrame("RetakeTop", "c1", "top/frame"),
        MatchACentre("RematchA"),
    ])
    measure = Selector("MeasureACentre", memory=True, children=[MatchACentre("MatchA"), reacquire,
                                                                 FitACentre("FitACentre")])
    period = Sequence("CentrePeriod", memory=True, children=[
        WaitPeriod("CentreTick", servo), GrabFrame("GrabAB", "c1", "top/frame", average_frames=average_frames), measure,
        CentreStep("CentreStep", servo)])
    loop = ServoLoop("CentreServo", period, servo)
    return StageTimer("fine_centre", Retry("Retry[CentreServo]", loop, process.servo_retries))


def p2_prime_point(leaf: CellLeaf, attempt: int) -> tuple[float, float]:
    """P2' on A: at B's floor point, turned round B's centre on each retry."""
    b = leaf.get("b/floor_point")
    angle = np.deg2rad(PROBE_ROTATION_DEG * attempt)
    c = leaf.get("b/center_mm")
    dx, dy = b[0] - c[0], b[1] - c[1]
    return (float(c[0] + dx * np.cos(angle) - dy * np.sin(angle)),
            float(c[1] + dx * np.sin(angle) + dy * np.cos(angle)))


def measure_p2_prime(process: ProcessParams) -> Behaviour:
    """Stage II: LTMI on A's upper surface at P2' (next to B's floor point) and the depth target.

    The top view, still over A in B, takes a frame first; the LTMI is then guided by it to P2' against A's
    hole rim (behaviors.ltmi_guide), as the paper does before the depth alignment.
    """
    view = GuideView("b/center_mm", "top/p2_frame", "w1/view_p2",
                     (process.a_inner_radius_mm, process.a_outer_radius_mm))
    return StageTimer("p2_measure", Sequence("MeasureP2Prime", memory=True, children=[
        GrabFrame("GrabP2View", "c1", "top/p2_frame"),
        RecordPosition("RememberP2View", "w1", "w1/view_p2"),
        ltmi_point("MeasureBTopRefAgain", same_place_as("b/top_ref_point"), "depth/top_ref_point",
              ("b/top_ref_point",), process.ltmi_retries, process.ltmi_samples_depth),
        guided_ltmi_point("MeasureP2Prime", p2_prime_point, "depth/a_point", ("b/floor_point", "b/center_mm"),
                          process.ltmi_retries, process.ltmi_samples_depth, view),
        ComputeDepthTarget("DepthTarget"),
    ]))


PAPER_DEPTH_SAMPLES = 1
"""LTMI readings per period of the paper profile's depth servo: one 0.2 s reading fits Table I's 1.1 s period
with W4's step (five, as the optimised profile averages, overran it to ~1.2 s)."""


def fine_depth(control: ControlParams, process: ProcessParams, samples: int | None = None) -> Behaviour:
    """Stage II, fine depth: controller III (eq 22) on the LTMI height of A, no overshoot into contact;
    `samples` LTMI readings averaged per period (default `process.ltmi_samples_depth`)."""
    servo = pid_servo("depth", control.depth, "um")

    period = Sequence("DepthPeriod", memory=True, children=[
        WaitPeriod("DepthTick", servo),
        ltmi_point("ReadDepth", same_place_as("depth/point_xy"), "depth/a_point", ("depth/point_xy",),
                   process.ltmi_retries, process.ltmi_samples_depth if samples is None else samples),
        DepthStep("DepthStep", servo)])
    loop = ServoLoop("DepthServo", period, servo)
    return StageTimer("fine_depth", Retry("Retry[DepthServo]", loop, process.servo_retries))


def cure_and_release(process: ProcessParams) -> Behaviour:
    """Stage III: UV cure, vacuum off only once cured, lift the sucker straight up."""
    return StageTimer("cure_release", Sequence("CureRelease", memory=True, children=[
        CureGlue("CureGlue"), CheckCured("CheckCured"), ReleaseVacuum("ReleaseVacuum"),
        MoveStage("LiftSucker", "w4", move_by("w4", z=process.lift_clear_mm)),
    ]))


def verify(process: ProcessParams) -> Behaviour:
    """After release: look again with the top view and record the controller's own final errors."""
    return StageTimer("verify", Sequence("Verify", memory=True, children=[
        MoveStage("ViewResult", "w1", from_blackboard("w1/view_b"), reads=("w1/view_b",)),
        Autofocus("FocusResult", _w1_z, "final/focus_z_mm", half_range_mm=0.08, step_mm=0.02, min_contrast=1.1),
        GrabFrame("GrabResult", "c1", "top/frame"),
        Selector("MeasureResult", memory=True, children=[MatchACentre("MatchResult"),
                                                         FitACentre("FitResult")]),
        RecordMeasured("RecordMeasured"),
    ]))


def preparation() -> Behaviour:
    """Step 0: A held by the vacuum (calibration and preparation are loaded by the runner)."""
    return StageTimer("preparation", Sequence("Preparation", memory=True, children=[EnsureVacuumOn("HoldA")]))
