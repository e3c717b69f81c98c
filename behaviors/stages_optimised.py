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
from py_trees.composites import Parallel, Sequence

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
from behaviors.timing import StageTimer
from perception.attitude import guide_points_mm
from perception.calibration import CellCalibration

Behaviour = py_trees.behaviour.Behaviour
HOVER_CLEARANCE_MM = 0.25  # A's lower surface above B's top while its x-y is still only nominal
CENTRE_FRAMES = 2  # frames averaged per centre period: vibration and noise are what make it re-settle
FEEDFORWARD_TIMES_TOLERANCE = 2.0  # feed-forward while the error exceeds this many tolerances
PLANE_SAMPLES = 4
"""LTMI readings averaged per point of A's and B's planes (P1..P3): 0.67 um of noise per reading gives A's
normal (1.7 mm triangle) to ~0.014 deg and B's (3.8 mm) to ~0.006 deg, 1 sigma, for 0.6 s more per point."""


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


# The settle rules, derived from each sensor's noise (a rule that tells noise from error): a period counts as
# settled when its error is inside 2.5 sigma of one period's measurement (noise alone then resets the count in
# ~1 % of periods, so n_T periods in a row come quickly once the error is gone); settled, the mean of the n_T
# periods (the stage held still) must be inside 1.5 sigma of that mean, or one step of it is taken.
DEPTH_PERIOD_TOLERANCE_UM = 0.75
"""One depth period's reading averages `ltmi_samples_depth` (5) LTMI readings of ~0.67 um noise: 0.30 um."""
DEPTH_MEAN_TOLERANCE_UM = 0.2
"""The mean of n_T = 5 such readings: 0.13 um. Below 0.2 um a step would also be under W4's landing error."""
CENTRE_PERIOD_TOLERANCE_UM = 1.0
"""One centre period, from CENTRE_FRAMES frames under the paper world's relative vibration (~0.3 um steady,
bursts to ~1 um) and the fit's ~0.2 um: ~0.4 um."""
CENTRE_MEAN_TOLERANCE_UM = 0.3
"""The mean of the n_T = 5 settled periods: ~0.18 um."""
CENTRE_HOVER_MAX_STEP_UM = 300.0  # A hovers 0.25 mm above B while centred: a long x-y step cannot touch it


def optimised_control(control: ControlParams) -> ControlParams:
    """The same controllers with the feed-forward step far from the target."""
    # Full steps where a step cannot touch anything (B's rotation, A hovering); the depth step keeps a
    # margin short of the target (and DepthStep's minimum-gap clamp still holds).
    centre = _feedforward(control.centre, 1.0).model_copy(
        update={"max_step": max(control.centre.max_step, CENTRE_HOVER_MAX_STEP_UM)})
    centre = centre.model_copy(update={"tolerance": CENTRE_PERIOD_TOLERANCE_UM,
                                       "settle_mean_tolerance": CENTRE_MEAN_TOLERANCE_UM})
    depth = _feedforward(control.depth, 0.95).model_copy(update={"tolerance": DEPTH_PERIOD_TOLERANCE_UM,
                                                                 "settle_mean_tolerance": DEPTH_MEAN_TOLERANCE_UM})
    return control.model_copy(update={"attitude": _feedforward(control.attitude, 1.0), "centre": centre,
                                      "depth": depth})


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

    first_point = ltmi_w1_target_mm((a_centre[0] - process.guide_distance_mm, a_centre[1]), cal)
    children: list[Behaviour] = [
        Parallel("MeetHalfWay", policy=ParallelPolicy.SuccessOnAll(), children=[
            MoveStage("MoveATowardLtmi", "w4", w4_target),
            MoveStage("MoveLtmiTowardA", "w1", lambda leaf: {"x": first_point[0], "y": first_point[1]}),
        ]),
        SeedBlackboard("NominalACentre", "a/center_mm", a_centre),
    ]
    for i in (1, 2, 3):
        point = stages.guide_point("a/center_mm", i, process.guide_distance_mm)
        children.append(stages.ltmi_point(f"MeasureP{i}", point, f"a/p{i}", ("a/center_mm",), process.ltmi_retries,
                                          PLANE_SAMPLES))
    children += [ComputeAttitudeTarget("AttitudeTarget"), ComputeAPlane("APlane")]
    return StageTimer("attitude_measure", Sequence("MeasureA", memory=True, children=children))


def attitude_while_travelling(prep: Preparation, process: ProcessParams, control: ControlParams,
                              cal: CellCalibration) -> Behaviour:
    """Controller I turns B (side views) while W1 carries the LTMI to B's first top-surface point."""
    first = guide_points_mm(prep.b_center_xy_mm, B_PLANE_RADIUS_MM)[0]
    w1_xy = ltmi_w1_target_mm((float(first[0]), float(first[1])), cal)
    to_b = MoveStage("ToBTopPoint", "w1", lambda leaf: {"x": w1_xy[0], "y": w1_xy[1], "z": prep.b_floor_z_mm})
    return Parallel("AttitudeWhileTravelling", policy=ParallelPolicy.SuccessOnAll(), children=[
        stages.attitude_servo(control, process, cal), to_b])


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
    ]))


APPROACH_EXTRA_GAP_UM = 10.0
"""The open-loop approach stops this far above the glue gap; the depth servo does the rest. Its error: B's
counterbore depth (+-2 um, the hover height counts from B's nominal top), B's floor from the LTMI (~1 um), W4's
landing (~1 um): 10 um keeps A's lower surface above the stages' 15 um near-contact zone, where one command
may lower A by at most 10 um."""


def approach(process: ProcessParams) -> Behaviour:
    """x-y aligned to a micrometre: lower A from the hover height straight into the counterbore, to the
    glue gap plus a margin for the open-loop error (z only), A's measured thickness taken into account (the
    hover height was set from its nominal one); the depth servo finishes it."""
    hover_gap_mm = process.b_counterbore_depth_mm + HOVER_CLEARANCE_MM
    drop_mm = hover_gap_mm - (process.glue_gap_um + APPROACH_EXTRA_GAP_UM) / 1000.0

    def z_target(leaf: CellLeaf) -> dict[str, float]:
        thicker_mm = float(leaf.get("a/thickness_mm")) - process.a_thickness_mm
        return {"z": leaf.ctx.devices.w4.target()["z"] - drop_mm + thicker_mm}

    return StageTimer("approach", MoveStage("ApproachZ", "w4", z_target, reads=("a/thickness_mm",)))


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
            approach(process), to_depth_point(process), stages.fine_depth(fast, process)]),
        cure_and_release(process),
        StageTimer("verify", final_inspection(process)),
    ]


def measure_thickness(process: ProcessParams) -> Behaviour:
    """A's thickness, as the cell measures it (`a/thickness_mm`)."""
    return SeedBlackboard("NominalThickness", "a/thickness_mm", process.a_thickness_mm)


def to_depth_point(process: ProcessParams) -> Behaviour:
    """W1 carries the LTMI to B's floor point again; the reference and P2' on A, and the depth target from
    A's measured thickness and the glue's shrinkage."""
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
