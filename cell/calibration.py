"""Calibration routines of the cell (paper section IV, preparation 1): what the tree later relies on.

Each routine moves the devices and measures through perception; none reads simulator truth.
- pixel equivalent of the top view: a known W1 move against the image shift of B's hole;
- LTMI-to-camera offset (dx, dy): the LTMI finds the edges of B's hole (no reading over the hole),
  the camera finds its centre;
- J1: small W5 rotations against the attitude change seen by C2/C3;
- J2: small W4 moves against the image shift of A's inner circle;
- C2/C3 rotations: eqs (8)-(19) on a calibration-ball scene, when the cell provides one.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from behaviors.context import Preparation
from behaviors.params import ProcessParams
from cell.procedures import autofocus, grab, move, read_height_mm
from devices.clock import Clock
from devices.protocols import CellDevices
from perception import circles, edges
from perception.calibration import CellCalibration

log = logging.getLogger(__name__)
Progress = Callable[[str], object]


@dataclass(frozen=True)
class CalibrationSteps:
    """Moves used by the routines (mm, deg) and the design value the LTMI search starts from."""

    pixel_move_mm: float = 0.4
    j1_move_deg: float = 0.4
    j2_move_mm: float = 0.05
    ltmi_design_offset_mm: tuple[float, float] = (-12.0, 3.0)
    ltmi_edge_resolution_mm: float = 0.0003


def _centre_px(image: np.ndarray, radius_mm: float, um_per_px: float) -> np.ndarray:
    r_px = radius_mm * 1000.0 / um_per_px
    return np.asarray(circles.measure_circle(image, (0.85 * r_px, 1.15 * r_px)).center_px)


def _image_centre(shape: tuple[int, int]) -> np.ndarray:
    return np.array([(shape[1] - 1) / 2.0, (shape[0] - 1) / 2.0])


def top_view_pixel_um(devices: CellDevices, clock: Clock, radius_mm: float, step_mm: float) -> float:
    """um per pixel of C1: W1 moved by `step_mm` in x and in y against the shift of a circle's centre."""
    start = devices.w1.position()
    guess = 3.5
    c0 = _centre_px(grab(devices.c1, clock), radius_mm, guess)
    shifts = []
    for axis in ("x", "y"):
        move(devices.w1, clock, {axis: start[axis] + step_mm})
        shifts.append(np.linalg.norm(_centre_px(grab(devices.c1, clock), radius_mm, guess) - c0))
        move(devices.w1, clock, {axis: start[axis]})
    return float(2 * step_mm * 1000.0 / (shifts[0] + shifts[1]))


def _edge_w1(devices: CellDevices, clock: Clock, centre_w1: np.ndarray, direction: np.ndarray,
             inner_mm: float, outer_mm: float, resolution_mm: float) -> np.ndarray:
    """W1 x, y at which the LTMI spot crosses from the hole (no reading) to the floor, by bisection."""
    lo, hi = inner_mm, outer_mm
    z = devices.w1.position()["z"]
    while hi - lo > resolution_mm:
        mid = (lo + hi) / 2.0
        xy = centre_w1 + mid * direction
        move(devices.w1, clock, {"x": float(xy[0]), "y": float(xy[1]), "z": z})
        if read_height_mm(devices.ltmi, clock) is None:
            lo = mid
        else:
            hi = mid
    return centre_w1 + (lo + hi) / 2.0 * direction


def ltmi_offset_mm(devices: CellDevices, clock: Clock, b_centre_mm: np.ndarray, hole_radius_mm: float,
                   steps: CalibrationSteps) -> tuple[float, float]:
    """(dx, dy) mm: laser spot minus C1's optic axis, from the LTMI's view of B's hole edges."""
    guess_w1 = b_centre_mm - np.asarray(steps.ltmi_design_offset_mm)
    inner, outer = 0.5 * hole_radius_mm, 1.5 * hole_radius_mm
    found = {}
    for name, direction in (("+x", (1.0, 0.0)), ("-x", (-1.0, 0.0)), ("+y", (0.0, 1.0)), ("-y", (0.0, -1.0))):
        found[name] = _edge_w1(devices, clock, guess_w1, np.asarray(direction), inner, outer,
                               steps.ltmi_edge_resolution_mm)
    centre_w1 = np.array([(found["+x"][0] + found["-x"][0]) / 2.0, (found["+y"][1] + found["-y"][1]) / 2.0])
    offset = b_centre_mm - centre_w1
    return float(offset[0]), float(offset[1])


def _view_attitudes(devices: CellDevices, clock: Clock) -> np.ndarray:
    front = edges.measure_edge_angle(grab(devices.c2, clock))
    side = edges.measure_edge_angle(grab(devices.c3, clock))
    return np.array([90.0 - front.angle_deg, 90.0 - side.angle_deg])


def jacobian_j1(devices: CellDevices, clock: Clock, step_deg: float) -> np.ndarray:
    """J1 (eq 20): d(phi_x, phi_y) / d(theta_x, theta_y) of W5, from +-`step_deg` moves."""
    start = devices.w5.position()
    columns = []
    for axis in ("theta_x", "theta_y"):
        move(devices.w5, clock, {axis: start[axis] + step_deg})
        plus = _view_attitudes(devices, clock)
        move(devices.w5, clock, {axis: start[axis] - step_deg})
        minus = _view_attitudes(devices, clock)
        move(devices.w5, clock, {axis: start[axis]})
        columns.append((plus - minus) / (2 * step_deg))
    return np.column_stack(columns)


def jacobian_j2(devices: CellDevices, clock: Clock, radius_mm: float, um_per_px: float, step_mm: float) -> np.ndarray:
    """J2 (eq 21): image motion of A's inner circle (um) per W4 x, y motion (um)."""
    start = devices.w4.position()
    columns = []
    for axis in ("x", "y"):
        move(devices.w4, clock, {axis: start[axis] + step_mm})
        plus = _centre_px(grab(devices.c1, clock), radius_mm, um_per_px)
        move(devices.w4, clock, {axis: start[axis] - step_mm})
        minus = _centre_px(grab(devices.c1, clock), radius_mm, um_per_px)
        move(devices.w4, clock, {axis: start[axis]})
        columns.append((plus - minus) * um_per_px / (2 * step_mm * 1000.0))
    return np.column_stack(columns)


def calibrate_cell(devices: CellDevices, clock: Clock, prep: Preparation, process: ProcessParams,
                   beta_c2_deg: tuple[float, float, float], beta_c3_deg: tuple[float, float, float],
                   *, steps: CalibrationSteps | None = None, source: str = "cell calibrate",
                   progress: Progress | None = None) -> CellCalibration:
    """Measure the cell's calibration with its own devices. `beta_*` come from the telecentric routine."""
    steps = steps or CalibrationSteps()
    say = progress or (lambda text: log.info(text))
    say("top view over B, focusing")
    move(devices.w1, clock, {"x": prep.b_center_xy_mm[0], "y": prep.b_center_xy_mm[1], "z": prep.b_floor_z_mm})
    autofocus(devices.w1, devices.c1, clock, prep.b_floor_z_mm)
    say("pixel equivalent of the top view")
    um_per_px = top_view_pixel_um(devices, clock, process.b_hole_radius_mm, steps.pixel_move_mm)
    w1 = devices.w1.position()
    image = grab(devices.c1, clock)
    b_px = _centre_px(image, process.b_hole_radius_mm, um_per_px)
    b_centre_mm = np.array([w1["x"], w1["y"]]) + (b_px - _image_centre(image.shape)) * um_per_px / 1000.0
    say("LTMI offset from B's hole edges")
    offset = ltmi_offset_mm(devices, clock, b_centre_mm, process.b_hole_radius_mm, steps)
    say("J1 from W5 rotations")
    j1 = jacobian_j1(devices, clock, steps.j1_move_deg)
    say("J2 from W4 moves, top view over A")
    move(devices.w1, clock, {"x": prep.a_center_xy_mm[0], "y": prep.a_center_xy_mm[1], "z": prep.a_top_z_mm})
    autofocus(devices.w1, devices.c1, clock, prep.a_top_z_mm)
    j2 = jacobian_j2(devices, clock, process.a_inner_radius_mm, um_per_px, steps.j2_move_mm)
    return CellCalibration(
        ltmi_offset_mm=offset, beta_c2_deg=beta_c2_deg, beta_c3_deg=beta_c3_deg,
        J1=(tuple(j1[0]), tuple(j1[1])), J2=(tuple(j2[0]), tuple(j2[1])),
        c1_um_per_px=um_per_px, c2_um_per_px=2.5, c3_um_per_px=2.5, source=source,
    )
