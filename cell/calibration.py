"""Calibration routines of the cell (paper section IV, preparation 1): what the tree later relies on.

Each routine moves the devices and measures through perception; none reads simulator truth. Searches start
from the cell's design values (cell.design_values), never from an as-built one.
- pixel equivalent of the top view: a known W1 move against the image shift of B's hole;
- LTMI-to-camera offset (dx, dy): the LTMI finds the edges of B's hole (no reading over the hole),
  the camera finds its centre; the search starts from the mount's drawing and covers its tolerance;
- J1: W5 tilts of up to +-2 deg about the pose where C2/C3 see B's rim edge-on, against the attitude seen
  by C2/C3, a robust least-squares fit (cell.j1_calibration);
- J2: small W4 moves against the image shift of A's inner circle;
- C2/C3 rotations and pixel sizes: eqs (8)-(19) on a calibration-ball scene (cell.telecentric_routine),
  passed in as a SideViewCalibration.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from behaviors.context import Preparation
from behaviors.params import ProcessParams
from cell.design_values import C1_DESIGN_UM_PER_PX, LTMI_DESIGN_OFFSET_MM, LTMI_MOUNT_TOLERANCE_MM
from cell.errors import CalibrationStepError
from cell.j1_calibration import J1Steps, edge_on_phis_deg, measure_j1
from cell.procedures import autofocus, grab, move, read_height_mm
from devices.clock import Clock
from devices.protocols import CellDevices
from perception import circles
from perception.calibration import CellCalibration

if TYPE_CHECKING:
    from cell.telecentric_routine import SideViewCalibration

log = logging.getLogger(__name__)
Progress = Callable[[str], object]


class LtmiOffsetError(CalibrationStepError):
    """The LTMI's view of B's hole did not bracket its edges; `reason` is a short token."""


@dataclass(frozen=True)
class CalibrationSteps:
    """Moves used by the routines (mm, deg) and the design values the searches start from.

    j1: how J1 is sampled and checked (cell.j1_calibration.J1Steps).
    c1_design_um_per_px: C1's design pixel size, um/px (sizes the circle searches before C1 is measured).
    ltmi_design_offset_mm: the LTMI mount's drawing, (dx, dy) mm; ltmi_tolerance_mm: how far the as-built
    offset may be from it (radius, mm), what the edge search covers; ltmi_edge_margin_mm: how far past the
    farthest edge the search reaches out (the spot's size, B's tilt), staying on the floor (B's counterbore
    is 1.525 mm, the reach at most hole radius + 2 tolerances + margin = 1.4 mm). ltmi_passes: edge searches, each from
    the hole centre the previous one found (the second crosses the edges square on, whatever the first
    start's error). ltmi_edge_resolution_mm: bisection stops at this bracket width.
    """

    pixel_move_mm: float = 0.4
    j1: J1Steps = field(default_factory=J1Steps)
    j2_move_mm: float = 0.05
    c1_design_um_per_px: float = C1_DESIGN_UM_PER_PX
    ltmi_design_offset_mm: tuple[float, float] = LTMI_DESIGN_OFFSET_MM
    ltmi_tolerance_mm: float = LTMI_MOUNT_TOLERANCE_MM
    ltmi_edge_margin_mm: float = 0.1
    ltmi_passes: int = 2
    ltmi_edge_resolution_mm: float = 0.0003


def _centre_px(image: np.ndarray, radius_mm: float, um_per_px: float) -> np.ndarray:
    r_px = radius_mm * 1000.0 / um_per_px
    return np.asarray(circles.measure_circle(image, (0.85 * r_px, 1.15 * r_px)).center_px)


def _image_centre(shape: tuple[int, int]) -> np.ndarray:
    return np.array([(shape[1] - 1) / 2.0, (shape[0] - 1) / 2.0])


def top_view_pixel_um(devices: CellDevices, clock: Clock, radius_mm: float, step_mm: float,
                      design_um_per_px: float = C1_DESIGN_UM_PER_PX) -> float:
    """um per pixel of C1: W1 moved by `step_mm` in x and in y against the shift of a circle's centre (the
    design pixel size only sizes the circle search)."""
    start = devices.w1.position()
    guess = design_um_per_px
    c0 = _centre_px(grab(devices.c1, clock), radius_mm, guess)
    shifts = []
    for axis in ("x", "y"):
        move(devices.w1, clock, {axis: start[axis] + step_mm})
        shifts.append(np.linalg.norm(_centre_px(grab(devices.c1, clock), radius_mm, guess) - c0))
        move(devices.w1, clock, {axis: start[axis]})
    return float(2 * step_mm * 1000.0 / (shifts[0] + shifts[1]))


def _reads(devices: CellDevices, clock: Clock, xy: np.ndarray, z: float) -> bool:
    """True if the LTMI gives a reading with W1 at (x, y, z)."""
    move(devices.w1, clock, {"x": float(xy[0]), "y": float(xy[1]), "z": z})
    return read_height_mm(devices.ltmi, clock) is not None


def _edge_w1(devices: CellDevices, clock: Clock, centre_w1: np.ndarray, direction: np.ndarray,
             outer_mm: float, resolution_mm: float) -> np.ndarray:
    """W1 x, y at which the LTMI spot, going out from `centre_w1` (over the hole: no reading) along
    `direction`, crosses onto the floor, by bisection between 0 and `outer_mm` (checked on the floor)."""
    z = devices.w1.position()["z"]
    if not _reads(devices, clock, centre_w1 + outer_mm * direction, z):
        raise LtmiOffsetError("edge_not_bracketed", f"no reading {outer_mm:.3f} mm out along {tuple(direction)} "
                                                    "from the hole: the floor is not where the search expects it")
    lo, hi = 0.0, outer_mm
    while hi - lo > resolution_mm:
        mid = (lo + hi) / 2.0
        if _reads(devices, clock, centre_w1 + mid * direction, z):
            hi = mid
        else:
            lo = mid
    return centre_w1 + (lo + hi) / 2.0 * direction


def _hole_centre_w1(devices: CellDevices, clock: Clock, start_w1: np.ndarray, outer_mm: float,
                    resolution_mm: float) -> np.ndarray:
    """W1 x, y that puts the spot on the hole's centre, from the four edges along x and y through
    `start_w1`. A chord's midpoint is the foot of the centre on it, so each pair gives one coordinate
    exactly even when the start is off the centre."""
    found = {name: _edge_w1(devices, clock, start_w1, np.asarray(direction), outer_mm, resolution_mm)
             for name, direction in (("+x", (1.0, 0.0)), ("-x", (-1.0, 0.0)), ("+y", (0.0, 1.0)),
                                     ("-y", (0.0, -1.0)))}
    return np.array([(found["+x"][0] + found["-x"][0]) / 2.0, (found["+y"][1] + found["-y"][1]) / 2.0])


def ltmi_offset_mm(devices: CellDevices, clock: Clock, b_centre_mm: np.ndarray, hole_radius_mm: float,
                   steps: CalibrationSteps) -> tuple[float, float]:
    """(dx, dy) mm: laser spot minus C1's optic axis, from the LTMI's view of B's hole edges.

    The search starts where the drawing's offset puts the spot on the hole's centre (B's centre as C1 saw
    it). Within the mount's tolerance that start lies inside the hole (checked: no reading), and every edge
    lies within hole radius + tolerance (+ a margin) of it; each later pass starts from the centre the previous found.
    """
    design = np.asarray(steps.ltmi_design_offset_mm, dtype=float)
    centre_w1 = b_centre_mm - design
    z = devices.w1.position()["z"]
    if _reads(devices, clock, centre_w1, z):
        raise LtmiOffsetError("start_not_in_hole", f"the drawing's offset {tuple(design)} mm puts the spot on a "
                                                   "surface, not in B's hole: the mount is off by more than "
                                                   f"the hole's radius {hole_radius_mm} mm")
    outer = hole_radius_mm + steps.ltmi_tolerance_mm + steps.ltmi_edge_margin_mm
    for _ in range(steps.ltmi_passes):
        centre_w1 = _hole_centre_w1(devices, clock, centre_w1, outer, steps.ltmi_edge_resolution_mm)
    offset = b_centre_mm - centre_w1
    off_drawing = float(np.linalg.norm(offset - design))
    if off_drawing > steps.ltmi_tolerance_mm:
        log.warning("LTMI offset %.3f mm from the drawing's, beyond the mount's tolerance %.3f mm",
                    off_drawing, steps.ltmi_tolerance_mm)
    return float(offset[0]), float(offset[1])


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
                   views: SideViewCalibration, *, steps: CalibrationSteps | None = None,
                   source: str = "cell calibrate", progress: Progress | None = None) -> CellCalibration:
    """Measure the cell's calibration with its own devices. `views` (C2's and C3's rotations and pixel
    sizes) comes from the telecentric routine."""
    steps = steps or CalibrationSteps()
    say = progress or (lambda text: log.info(text))
    say("top view over B, focusing")
    move(devices.w1, clock, {"x": prep.b_center_xy_mm[0], "y": prep.b_center_xy_mm[1], "z": prep.b_floor_z_mm})
    autofocus(devices.w1, devices.c1, clock, prep.b_floor_z_mm)
    say("pixel equivalent of the top view")
    um_per_px = top_view_pixel_um(devices, clock, process.b_hole_radius_mm, steps.pixel_move_mm,
                                  steps.c1_design_um_per_px)
    w1 = devices.w1.position()
    image = grab(devices.c1, clock)
    b_px = _centre_px(image, process.b_hole_radius_mm, um_per_px)
    b_centre_mm = np.array([w1["x"], w1["y"]]) + (b_px - _image_centre(image.shape)) * um_per_px / 1000.0
    say("LTMI offset from B's hole edges")
    offset = ltmi_offset_mm(devices, clock, b_centre_mm, process.b_hole_radius_mm, steps)
    say("J1 from W5 tilts about B's rim edge-on in C2/C3")
    edge_on = edge_on_phis_deg(views.R_c2_w1, views.R_c3_w1)
    j1 = measure_j1(devices, clock, steps.j1, centre_phi_deg=edge_on, progress=say).j1
    say("J2 from W4 moves, top view over A")
    move(devices.w1, clock, {"x": prep.a_center_xy_mm[0], "y": prep.a_center_xy_mm[1], "z": prep.a_top_z_mm})
    autofocus(devices.w1, devices.c1, clock, prep.a_top_z_mm)
    j2 = jacobian_j2(devices, clock, process.a_inner_radius_mm, um_per_px, steps.j2_move_mm)
    return CellCalibration(
        ltmi_offset_mm=offset, beta_c2_deg=views.beta_c2_deg, beta_c3_deg=views.beta_c3_deg,
        J1=(tuple(j1[0]), tuple(j1[1])), J2=(tuple(j2[0]), tuple(j2[1])),
        c1_um_per_px=um_per_px, c2_um_per_px=views.c2_um_per_px, c3_um_per_px=views.c3_um_per_px, source=source,
        rotation_reading=views.rotation_reading,
    )
