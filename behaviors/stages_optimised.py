"""The cycle-time optimised sequence (profile "optimised"): the paper's stages, with its future work done.

Same devices, same speeds, same controllers; what changes is the path and what runs at once:
- A's attitude is measured with the LTMI straight away, guided by the preparation's nominal centre
  (+-0.2 mm keeps P1..P3 on A's ring), so the top view never needs to visit A;
- the attitude servo runs in parallel with W1 travelling to B's LTMI points;
- B's floor height from the LTMI sets the top-view focus directly (no focus sweep), and B's centre is
  measured once, where W1 then stays for the fine centring;
- the servos step straight toward the target through the calibrated Jacobian while far from it
  (feed-forward), then hand over to the paper's PI/PID for the n_T settle periods;
- A is centred while hovering 0.25 mm above B (A's x-y is only known to +-0.2 mm), then lowered.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import py_trees
from py_trees.common import ParallelPolicy, Status
from py_trees.composites import Parallel, Selector, Sequence

from behaviors import stages
from behaviors.b_plane import B_PLANE_RADIUS_MM, measure_and_trim_b
from behaviors.context import Preparation
from behaviors.final_inspection import depth_after_cure, final_inspection
from behaviors.geometry import ltmi_w1_target_mm
from behaviors.glue import CheckCured, CureGlue, ReleaseVacuum
from behaviors.leaf import CellLeaf
from behaviors.measure import ComputeAttitudeTarget
from behaviors.motion import MoveStage, move_by
from behaviors.params import ControlParams, ProcessParams, ServoParams
from behaviors.planning import ComputeAPlane, ComputeBFloor, ComputeDepthTarget, RecordPosition
from behaviors.thickness import FocusSideViewsOnA, measure_a_thickness
from behaviors.timing import StageTimer
from perception.attitude import guide_points_mm
from perception.calibration import CellCalibration

Behaviour = py_trees.behaviour.Behaviour
HOVER_CLEARANCE_MM = 0.25  # A's lower surface above B's top while its x-y is still only nominal
CENTRE_FRAMES = 2  # frames averaged per centre period: vibration and noise are what make it re-settle
FEEDFORWARD_TIMES_TOLERANCE = 2.0  # feed-forward while the error exceeds this many tolerances
A_PLANE_RADIUS_MM = 1.25
"""d of eqs (1)-(2) for A's P1..P3 (the paper profile's is process.guide_distance_mm, 1 mm): A's ring spans 0.5
to 1.5 mm and its centre is known to +-0.2 mm here, so 1.25 mm keeps the spot on the ring with the widest
triangle (2.2 mm a side). A's normal is what B is trimmed to, and every 0.01 deg of its error tilts the glue
gap by 0.2 um across the 1.1-1.3 mm from A's centre to the depth point."""
A_PLANE_SAMPLES = 8
"""LTMI readings averaged per point of A's plane: ~0.67 um of noise per reading (and the vibration the LTMI
reads at its instant) gives A's normal to ~0.012 deg (1 sigma) over that triangle, for 1.4 s more per point."""
PLANE_SAMPLES = 4
"""LTMI readings averaged per point of B's plane (3.8 mm triangle): ~0.008 deg (1 sigma)."""


FLOOR_PROBE_STEP_MM = 0.15  # a probe that found B's hole (B is off its nominal place) tries further out
DEPTH_POINT_RADIUS_MM = 1.1
"""Distance (mm) of the depth point (B's floor, then P2' on A) from B's NOMINAL centre. A's upper face is
bowed (+-1 um at its centre, 0 at its rim): at radius r the LTMI reads bow * (1 - r^2 / 1.5^2) too high, 0.81
of the bow at the paper profile's 0.65 mm, 0.46 here; a residual tilt between A and B (after the LTMI trim,
~0.01 deg) moves the gap by 0.2 um over 1.1 mm. B's place is known to +-0.2 mm here, so the point lands 0.9 to
1.3 mm from A's centre: on A's ring (0.5 to 1.5 mm) with the 30 um spot clear of both rims."""


def floor_probe(process: ProcessParams) -> Any:
    """B's floor probed at DEPTH_POINT_RADIUS_MM from B's NOMINAL centre (known to +-0.2 mm): a probe that
    lands in the hole or off the floor moves outwards on the retry."""

    def point(leaf: CellLeaf, attempt: int) -> tuple[float, float]:
        c = leaf.get("b/center_mm")
        return float(c[0]), float(c[1] + DEPTH_POINT_RADIUS_MM + FLOOR_PROBE_STEP_MM * attempt)

    return point


class SeedBlackboard(CellLeaf):
    """Write a known value (e.g. the preparation's nominal centre) under `key` for the leaves after."""

    def __init__(self, name: str, key: str, value: Any) -> None:
        super().__init__(name, writes=(key,))
        self.key, self.value = key, value

    def update(self) -> Status:
        self.set(self.key, self.value)
        return Status.SUCCESS


def _feedforward(params: ServoParams, gain: float) -> ServoParams:
    return params.model_copy(update={"feedforward_above": FEEDFORWARD_TIMES_TOLERANCE * params.tolerance,
                                     "feedforward_gain": gain})


SIDE_VIEW_TOLERANCE_DEG = 0.05
"""The side-view attitude servo's tolerance: the side views' own error is ~0.1-0.2 deg (B's rim, the rotation
matrices' calibration), so settling them tighter buys nothing (their noise, ~0.0006 deg per period, is far
below it); the LTMI trim (behaviors.b_plane) then takes B to A within TRIM_TOLERANCE_DEG. 0.05 deg keeps the
trim's step small, where J1 is linear."""
# The settle rules, derived from each servo's measurement noise (a rule that tells noise from error), as
# `python benchmarks/servo_noise.py --trials 20` measures it on the paper world (differences of consecutive
# periods with the stage held still): a period counts as settled when its error is inside the noise's 99th
# percentile plus W4's landing error (what a step leaves behind), so that neither noise, nor vibration's bursts,
# nor a residual the stage cannot resolve keeps resetting the count; settled, the mean of the n_T = 5 periods
# (the stage held still) must be inside 1.5 sigma of that mean, 1.5 sigma / sqrt(5), or one step of it is
# taken: the accuracy comes from the mean, the period tolerance only decides when to look at it.
W4_LANDING_UM = 0.3
"""W4's repeatability (SPEC.md: 0.3 um), what a step lands off by."""
DEPTH_SIGMA_UM = 0.33
"""One depth period's reading (5 LTMI readings of ~0.67 um noise, and the vibration the LTMI reads at its
instant): 0.33 um measured (131 pairs of periods, 20 trials); 99th percentile 0.90 um."""
DEPTH_PERIOD_TOLERANCE_UM = round(0.90 + W4_LANDING_UM, 2)
DEPTH_MEAN_TOLERANCE_UM = round(1.5 * DEPTH_SIGMA_UM / 5**0.5, 2)
CENTRE_SIGMA_UM = 0.19
"""One centre period (CENTRE_FRAMES frames, relative vibration, the fit), per axis: 0.19 um measured (205 pairs
of periods, 20 trials); 99th percentile 0.52 um."""
CENTRE_PERIOD_TOLERANCE_UM = round(0.52 + W4_LANDING_UM, 2)
CENTRE_MEAN_TOLERANCE_UM = round(1.5 * CENTRE_SIGMA_UM / 5**0.5, 2)
CENTRE_HOVER_MAX_STEP_UM = 300.0  # A hovers 0.25 mm above B while centred: a long x-y step cannot touch it


def optimised_control(control: ControlParams) -> ControlParams:
    """The same controllers with the feed-forward step far from the target, and tolerances and settle rules
    derived from the sensors' noise (the constants above) in place of Table I's."""
    # Full steps where a step cannot touch anything (B's rotation, A hovering); the depth step keeps a
    # margin short of the target (and DepthStep's minimum-gap clamp still holds).
    centre = _feedforward(control.centre, 1.0).model_copy(
        update={"max_step": max(control.centre.max_step, CENTRE_HOVER_MAX_STEP_UM)})
    centre = centre.model_copy(update={"tolerance": CENTRE_PERIOD_TOLERANCE_UM,
                                       "settle_mean_tolerance": CENTRE_MEAN_TOLERANCE_UM})
    depth = _feedforward(control.depth, 0.95).model_copy(update={"tolerance": DEPTH_PERIOD_TOLERANCE_UM,
                                                                 "settle_mean_tolerance": DEPTH_MEAN_TOLERANCE_UM})
    attitude = _feedforward(control.attitude, 1.0).model_copy(update={"tolerance": SIDE_VIEW_TOLERANCE_DEG})
    return control.model_copy(update={"attitude": attitude, "centre": centre, "depth": depth})


def measure_a_attitude(prep: Preparation, process: ProcessParams, cal: CellCalibration) -> Behaviour:
    """LTMI on P1..P3 around A's nominal centre; no focus sweep, no top view of A. W1 and W4 meet
    half-way (the LTMI is 12 mm from the top view's axis): both stages travel at once, in half the time."""
    offset = np.asarray(cal.ltmi_offset_mm)
    a_move = offset / 2.0  # world x-y motion of A toward the laser spot; W1 takes the other half
    w4_step = np.linalg.inv(np.asarray(cal.J2)) @ a_move
    a_centre = (prep.a_center_xy_mm[0] + float(a_move[0]), prep.a_center_xy_mm[1] + float(a_move[1]))

    def w4_target(leaf: CellLeaf) -> dict[str, float]:
        current = leaf.ctx.devices.w4.target()
        return {"x": current["x"] + float(w4_step[0]), "y": current["y"] + float(w4_step[1])}

    first_point = ltmi_w1_target_mm((a_centre[0] - A_PLANE_RADIUS_MM, a_centre[1]), cal)
    children: list[Behaviour] = [
        Parallel("MeetHalfWay", policy=ParallelPolicy.SuccessOnAll(), children=[
            MoveStage("MoveATowardLtmi", "w4", w4_target),
            MoveStage("MoveLtmiTowardA", "w1", lambda leaf: {"x": first_point[0], "y": first_point[1]}),
        ]),
        SeedBlackboard("NominalACentre", "a/center_mm", a_centre),
    ]
    for i in (1, 2, 3):
        point = stages.guide_point("a/center_mm", i, A_PLANE_RADIUS_MM)
        children.append(stages.ltmi_point(f"MeasureP{i}", point, f"a/p{i}", ("a/center_mm",), process.ltmi_retries,
                                          A_PLANE_SAMPLES))
    children += [ComputeAttitudeTarget("AttitudeTarget"), ComputeAPlane("APlane")]
    return StageTimer("attitude_measure", Sequence("MeasureA", memory=True, children=children))


def attitude_while_travelling(prep: Preparation, process: ProcessParams, control: ControlParams,
                              cal: CellCalibration) -> Behaviour:
    """Controller I turns B (side views) while W1 carries the LTMI to B's first top-surface point."""
    first = guide_points_mm(prep.b_center_xy_mm, B_PLANE_RADIUS_MM)[0]
    w1_xy = ltmi_w1_target_mm((float(first[0]), float(first[1])), cal)
    to_b = MoveStage("ToBTopPoint", "w1", lambda leaf: {"x": w1_xy[0], "y": w1_xy[1], "z": prep.b_floor_z_mm})
    # The side views bring B near A; the LTMI trim after finishes it, so a side-view servo that cannot
    # finish (B's edge untrusted, nearly level in a view) hands a larger trim to the LTMI, not an abort.
    servo = Selector("SideViewsBestEffort", memory=True, children=[
        stages.attitude_servo(control, process, cal), py_trees.behaviours.Success("LeaveItToTheLtmi")])
    return Parallel("AttitudeWhileTravelling", policy=ParallelPolicy.SuccessOnAll(), children=[servo, to_b])


def _focus_on_floor(prep: Preparation) -> Any:
    def target(leaf: CellLeaf) -> dict[str, float]:
        # The focal plane is at W1's z: put it on B's floor, whose height the LTMI just gave.
        return {"x": prep.b_center_xy_mm[0], "y": prep.b_center_xy_mm[1], "z": float(leaf.get("b/floor_center_z_mm"))}

    return target


def measure_b(prep: Preparation, process: ProcessParams) -> Behaviour:
    """LTMI on B's floor and top-surface reference, then the top view over B focused from the LTMI's
    height: B's centre, measured where W1 stays for the fine centring."""
    samples = process.ltmi_samples_reference
    return StageTimer("b_measure", Sequence("MeasureB", memory=True, children=[
        stages.ltmi_point("MeasureBFloor", floor_probe(process),
                          "b/floor_point", ("b/center_mm",), process.ltmi_retries, samples),
        ComputeBFloor("BFloor"),
        stages.ltmi_point("MeasureBTopRef", stages.top_reference_point, "b/top_ref_point", ("b/center_mm",),
                          process.ltmi_retries, samples),
        MoveStage("ViewBInFocus", "w1", _focus_on_floor(prep), reads=("b/floor_center_z_mm",)),
        RecordPosition("RememberViewB", "w1", "w1/view_b"),
        stages.b_reference("GrabB", "FindBCentre", process),
    ]))


def _a_top_z(process: ProcessParams, clearance_mm: float) -> Any:
    def z_mm(leaf: CellLeaf) -> float:
        b_top = leaf.get("b/floor_center_z_mm") + process.b_counterbore_depth_mm
        return float(b_top + clearance_mm + process.a_thickness_mm)

    return z_mm


def coarse_to_hover(process: ProcessParams, cal: CellCalibration) -> Behaviour:
    """A over B in one x-y-z move (x-y through the calibrated J2) to hover 0.25 mm above B's top: the
    whole path stays above that height, so x-y and z may move together; the top view refocused on A at
    the same time by setting W1's z to where A's upper surface will be (no sweep)."""
    j2_inv = np.linalg.inv(np.asarray(cal.J2))
    hover_top_z = _a_top_z(process, HOVER_CLEARANCE_MM)

    def target(leaf: CellLeaf) -> dict[str, float]:
        a, b = np.asarray(leaf.get("a/center_mm")), np.asarray(leaf.get("b/center_mm"))
        step = j2_inv @ (b - a)  # world motion wanted -> W4 motion, through the calibrated Jacobian
        current = leaf.ctx.devices.w4.target()
        dz = hover_top_z(leaf) - leaf.get("a/top_center_z_mm")
        return {"x": current["x"] + float(step[0]), "y": current["y"] + float(step[1]), "z": current["z"] + dz}

    return StageTimer("coarse", Parallel("CoarseAndFocus", policy=ParallelPolicy.SuccessOnAll(), children=[
        MoveStage("CoarseXYZ", "w4", target, reads=("a/center_mm", "b/center_mm", "a/top_center_z_mm",
                                                  "b/floor_center_z_mm")),
        MoveStage("FocusOnA", "w1", lambda leaf: {"z": hover_top_z(leaf)}, reads=("b/floor_center_z_mm",)),
        # The side lenses travel to where A will hover meanwhile, for its thickness (behaviors.thickness).
        FocusSideViewsOnA("FocusSideViewsOnA", "b/center_mm"),
    ]))


APPROACH_EXTRA_GAP_UM = 5.0
"""The approach stops this far above the depth target; the depth servo does the rest. The drop comes from the
LTMI's reading of A at P2' (hovering) against the target computed at that same place, so its error is one
reading's (~0.3 um), W4's landing (~1 um) and the vibration at that instant (~1 um): 5 um keeps the first servo
step inside the stages' near-contact limit (10 um per command within 15 um of B's floor)."""


def approach(process: ProcessParams) -> Behaviour:
    """x-y aligned to a micrometre: lower A from the hover height straight into the counterbore, to
    APPROACH_EXTRA_GAP_UM above the depth target, by the height error the LTMI has just read at P2' (z only);
    the depth servo finishes it. (A height from the attitude stage would carry W1's straightness over the
    several millimetres between where A and B were measured: micrometres.)"""

    def z_target(leaf: CellLeaf) -> dict[str, float]:
        error_mm = float(leaf.get("depth/a_point")[2]) - float(leaf.get("depth/target_z_mm"))
        return {"z": leaf.ctx.devices.w4.target()["z"] - error_mm + APPROACH_EXTRA_GAP_UM / 1000.0}

    return StageTimer("approach", MoveStage("ApproachZ", "w4", z_target, reads=("depth/a_point", "depth/target_z_mm")))


def optimised_assembly(prep: Preparation, process: ProcessParams, control: ControlParams,
                       cal: CellCalibration) -> list[Behaviour]:
    """The stages of the optimised profile, in order."""
    fast = optimised_control(control)
    return [
        stages.preparation(),
        Sequence("StageI_Attitude", memory=True, children=[
            measure_a_attitude(prep, process, cal),
            SeedBlackboard("NominalBCentre", "b/center_mm", prep.b_center_xy_mm),
            attitude_while_travelling(prep, process, fast, cal),
            StageTimer("b_trim", measure_and_trim_b(process.ltmi_retries, PLANE_SAMPLES))]),
        Sequence("StageII_Alignment", memory=True, children=[
            measure_b(prep, process), coarse_to_hover(process, cal), measure_thickness(process),
            stages.fine_centre(fast, process, cal, average_frames=CENTRE_FRAMES),
            to_depth_point(process), approach(process), stages.fine_depth(fast, process)]),
        cure_and_release(process),
        StageTimer("verify", final_inspection(process, A_PLANE_RADIUS_MM, A_PLANE_SAMPLES)),
    ]


def measure_thickness(process: ProcessParams) -> Behaviour:
    """A's thickness (`a/thickness_mm`), measured in the side views while A hovers over B (behaviors.thickness;
    their lenses were refocused on A during the coarse move): the depth target and the final inspection use it
    in place of the nominal one."""
    return StageTimer("thickness", measure_a_thickness(process, focus=False))


def to_depth_point(process: ProcessParams) -> Behaviour:
    """W1 carries the LTMI to B's floor point again, A still hovering: the reference, P2' on A, and the depth
    target from A's measured thickness and the glue's shrinkage."""
    samples = process.ltmi_samples_reference
    return StageTimer("p2_measure", Sequence("MeasureP2Prime", memory=True, children=[
        stages.ltmi_point("MeasureBTopRefAgain", stages.same_place_as("b/top_ref_point"), "depth/top_ref_point",
                          ("b/top_ref_point",), process.ltmi_retries, samples),
        stages.ltmi_point("MeasureP2Prime", stages.p2_prime_point, "depth/a_point", ("b/floor_point", "b/center_mm"),
                          process.ltmi_retries, process.ltmi_samples_depth),
        ComputeDepthTarget("DepthTarget", measured_thickness=True, shrinkage_percent=process.glue_shrinkage_percent),
    ]))


def cure_and_release(process: ProcessParams) -> Behaviour:
    """Stage III with the depth measured again once cured, before the vacuum lets A go."""
    return StageTimer("cure_release", Sequence("CureRelease", memory=True, children=[
        CureGlue("CureGlue"), CheckCured("CheckCured"), depth_after_cure(process), ReleaseVacuum("ReleaseVacuum"),
        MoveStage("LiftSucker", "w4", move_by("w4", z=process.lift_clear_mm)),
    ]))
