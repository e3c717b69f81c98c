"""The error budget's sensor rows: each sensor measured directly, as the cell measures, against the truth.

The referee of `cell budget` (truth is allowed here, never in behaviors/). Per trial seed, on a fresh
`SimCell` of the given config at its start pose:

- B's attitude from the side views: one C2 and one C3 frame, each judged by the leaf that measures B's
  attitude (`MeasureBAttitude.judge`: `perception.edges.measure_edge_angle`, phi = 90 - edge angle); B's
  normal reconstructed from the two phis through the CALIBRATED camera rotations (the inverse of eqs 4-7,
  `normal_from_view_attitudes`), so the calibration's residuals count as in the paper; the error is its
  angle from B's true normal: `b_attitude_error_deg`, one value per trial (deg). A fit the leaf would refuse
  is still measured (the count of refusals is kept).
- A's and B's centres from the top view: C1 placed over each by truth, focused by truth (W1 z on A's true
  upper surface, on B's true counterbore floor), the frame judged by the leaves' circle fit
  (`MeasureCircle.judge`, the radius windows of FindACentre / FindBCentre) and converted with the calibrated
  pixel size and W1's reported position (`behaviors.geometry.top_px_to_world_mm`), against the true x-y of
  the circle the camera sees (A's inner rim on its upper surface, B's hole on its floor): `a_center_error_um`,
  `b_center_error_um` (um, the x-y distance). A fit the leaf would not trust is counted, not measured.
- The LTMI: single readings at A's guide points P1..P3 and at B's floor and top reference points (where
  the cell reads them, placed with the calibrated laser offset), each reading's error against the true
  height of the surface under the spot's centre above C1's focal plane: `ltmi_error_um` (um, absolute).
  The simulated LTMI's own record (`SimLtmi.true_errors`) gives each reading's error.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from behaviors.geometry import ltmi_w1_target_mm, top_px_to_world_mm
from behaviors.measure import MeasureBAttitude, MeasureCircle
from behaviors.params import ProcessParams
from behaviors.stages import TOP_REFERENCE_MM
from cell.calibration_store import load_calibration
from cell.config import CellConfig
from devices.clock import SimClock
from devices.sim import SimCell
from devices.sim.stages import SimStage
from perception.attitude import guide_points_mm, tilt_between_deg
from perception.calibration import CellCalibration

SENSOR_KEYS = ("ltmi_error_um", "b_attitude_error_deg", "a_center_error_um", "b_center_error_um")
"""The sensors' error lists of one trial; `cell budget` reports each one's p95 as `<key>_p95`."""

MOVE_POLL_S = 0.05  # sim time between checks that a W1 move has ended (as the leaves' tick period)


def _wait_until_still(stage: SimStage, clock: SimClock, limit_s: float = 60.0) -> None:
    waited = 0.0
    while stage.is_moving() and waited < limit_s:
        clock.advance(MOVE_POLL_S)
        waited += MOVE_POLL_S


def _move_w1(sim: SimCell, clock: SimClock, target: dict[str, float]) -> None:
    sim.w1.move_to(target)
    _wait_until_still(sim.w1, clock)


def _grab(sim: SimCell, clock: SimClock, camera: str) -> np.ndarray:
    cam = sim.camera(camera)
    cam.trigger()
    clock.advance(getattr(sim.config, camera).frame_time_s)
    return cam.read_frame().image


def normal_from_view_attitudes(phi_deg: tuple[float, float], R_c2_w1: np.ndarray, R_c3_w1: np.ndarray) -> np.ndarray:
    """The unit normal (n_z > 0, W1 frame) that shows attitudes (phi_x, phi_y) in C2 and C3: the inverse of
    eqs (4)-(7), `perception.attitude.view_attitudes_deg`. Each view fixes one plane the normal lies in."""
    t2 = math.tan(math.radians(90.0 - phi_deg[0]))  # n_xC2 / n_zC2
    t3 = math.tan(math.radians(90.0 - phi_deg[1]))  # n_yC3 / n_zC3
    n = np.cross(R_c2_w1[0] - t2 * R_c2_w1[2], R_c3_w1[1] - t3 * R_c3_w1[2])
    n = n / np.linalg.norm(n)
    return n if n[2] > 0 else -n


def _side_view_errors(sim: SimCell, clock: SimClock, cal: CellCalibration, process: ProcessParams) -> tuple[
        list[float], int]:
    """B's attitude error (deg): the angle between B's normal as the cell reconstructs it from one C2 and one
    C3 frame (its edge fits and its CALIBRATED camera rotations, so calibration residuals count) and B's true
    normal, B at its start pose; and how many of the two fits the leaf would refuse (a refused fit is still
    measured: the error says how wrong it would have been)."""
    leaf = MeasureBAttitude("BudgetMeasureBAttitude")
    images = {name: _grab(sim, clock, name) for name in ("c2", "c3")}
    sim.world.sync()
    normal = sim.world.b_pose().normal
    judgements = [leaf.judge(images[name], cal, process) for name in ("c2", "c3")]
    refused = sum(not j.ok for j in judgements)
    if any("phi_deg" not in j.result for j in judgements):
        return [], refused
    phis = (float(judgements[0].result["phi_deg"]), float(judgements[1].result["phi_deg"]))
    measured = normal_from_view_attitudes(phis, cal.R_c2_w1, cal.R_c3_w1)
    return [tilt_between_deg(measured, normal)], refused


def _a_upper_centre_mm(sim: SimCell) -> np.ndarray:
    """A's inner rim on its upper surface (what the top view sees), world mm."""
    a = sim.world.a_pose()
    centre: np.ndarray = a.origin_mm + sim.world.as_made.parts.a_thickness_mm * a.normal
    return centre


def _centre_error_um(sim: SimCell, clock: SimClock, cal: CellCalibration, process: ProcessParams,
                     truth_mm: np.ndarray, radius_mm: tuple[float, float]) -> float | None:
    """C1 over `truth_mm` by truth, in focus on it; the leaves' circle fit; the x-y error (um) or None."""
    _move_w1(sim, clock, {"x": float(truth_mm[0]), "y": float(truth_mm[1]), "z": float(truth_mm[2])})
    image = _grab(sim, clock, "c1")
    leaf = MeasureCircle("BudgetMeasureCircle", "budget/frame", radius_mm, "budget/px", "budget/mm")
    judgement = leaf.judge(image, cal, process)
    if not judgement.ok:
        return None
    centre = tuple(judgement.result["center_px"])
    x_mm, y_mm = top_px_to_world_mm((centre[0], centre[1]), sim.w1.position(), image.shape, cal)
    sim.world.sync()
    return math.hypot(x_mm - float(truth_mm[0]), y_mm - float(truth_mm[1])) * 1000.0


def _ltmi_errors(sim: SimCell, clock: SimClock, cal: CellCalibration, process: ProcessParams,
                 a_centre_mm: np.ndarray, b_centre_mm: np.ndarray) -> list[float]:
    """Single readings where the cell reads: A's P1..P3, B's floor point and B's top reference (um)."""
    a_points = guide_points_mm((float(a_centre_mm[0]), float(a_centre_mm[1])), process.guide_distance_mm)
    b_floor = guide_points_mm((float(b_centre_mm[0]), float(b_centre_mm[1])), process.depth_guide_distance_mm)[1]
    angle = math.radians(90.0)
    b_top = (float(b_centre_mm[0] + TOP_REFERENCE_MM * math.cos(angle)),
             float(b_centre_mm[1] + TOP_REFERENCE_MM * math.sin(angle)))
    spots = [(float(p[0]), float(p[1]), float(a_centre_mm[2])) for p in a_points]
    spots += [(float(b_floor[0]), float(b_floor[1]), float(b_centre_mm[2])),
              (b_top[0], b_top[1], float(b_centre_mm[2]))]
    kept_before = len(sim.ltmi.true_errors())
    for x_mm, y_mm, z_mm in spots:
        w1_x, w1_y = ltmi_w1_target_mm((x_mm, y_mm), cal)
        _move_w1(sim, clock, {"x": w1_x, "y": w1_y, "z": z_mm})  # the surface near the middle of the range
        sim.ltmi.trigger()
        clock.advance(sim.config.ltmi.reading_time_s)
        sim.ltmi.read()
    # The simulated LTMI's own record of each returned reading's error against the truth under its spot.
    return [abs(float(e)) for e in sim.ltmi.true_errors()[kept_before:]]


def measure_sensors(config: CellConfig, seed: int) -> dict[str, Any]:
    """One trial seed's sensor errors against truth: `{<SENSOR_KEYS>: [values], "rejected": {...}}`.

    A sensor whose measurement the cell would not trust (a fit refused, no reading) adds no value; the
    counts of those are in "rejected"."""
    clock = SimClock()
    sim = SimCell(config.sim, seed, clock)
    process = config.process
    cal = load_calibration(config.run.calibration_file)
    attitude, attitude_refused = _side_view_errors(sim, clock, cal, process)
    a_truth = _a_upper_centre_mm(sim)
    r_in, r_hole = process.a_inner_radius_mm, process.b_hole_radius_mm
    a_err = _centre_error_um(sim, clock, cal, process, a_truth, (0.85 * r_in, 1.15 * r_in))
    b_truth = np.asarray(sim.world.b_pose().origin_mm, dtype=float)
    b_err = _centre_error_um(sim, clock, cal, process, b_truth, (0.85 * r_hole, 1.15 * r_hole))
    ltmi = _ltmi_errors(sim, clock, cal, process, a_truth, b_truth)
    return {
        "ltmi_error_um": ltmi,
        "b_attitude_error_deg": attitude,
        "a_center_error_um": [a_err] if a_err is not None else [],
        "b_center_error_um": [b_err] if b_err is not None else [],
        "rejected": {"ltmi_error_um": 5 - len(ltmi), "b_attitude_error_deg": attitude_refused,
                     "a_center_error_um": int(a_err is None), "b_center_error_um": int(b_err is None)},
    }
