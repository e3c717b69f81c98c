"""The telecentric calibration of the front and side views (paper section III.B, eqs 8-19; section V.A).

A calibration ball on W1 is moved through a 3-D grid of W1 positions; at each, C2 and C3 find the ball's
centre (the centre of its silhouette, a circle, is the projection of the ball's centre in an orthographic
view). The reported W1 positions and the image centres are the m point pairs of eq (13), solved per camera
by `perception.calibration.calibrate_telecentric` (eq 11 with the rotation of eq 12). The ball's mount
offset on W1 is unknown: it is absorbed by the translation (p_x, p_y), which is not used.

Camera axes. Eq (11) reads u, v along the first two rows of R = Rz Ry Rx, but the side views see
the world edge-on: C2 (optic axis along +y) images u = uc + k R[0].(p - c), v = vc - k R[2].(p - c);
C3 (along +x) u = uc + k R[1].(p - c), v = vc - k R[2].(p - c). With a fixed axis permutation P (a proper
rotation by 90 deg), world points p'' = P p and image points (u, -v), the model becomes eq (11) for
N = P R P^T, a rotation near the identity (rows 0 and 1 of P R are R[0], R[2] for C2 and R[1], R[2] for
C3), which the solver fits from its usual start; then R = P^T N P and (beta_x, beta_y, beta_z) of
R = Rz(beta_z) Ry(beta_y) Rx(beta_x) follow. The principal point (uc, vc) goes into (p_x, p_y) as well.

Pixel size. Eq (13) needs the magnification k (px/mm) known. It is measured on the same scene first: an
orthographic view maps world points affinely, image = A p + t, and A's two rows are k times two orthonormal
rows of R, so k is their common length, from a linear least-squares fit of the known W1 positions (W1
carries the ball) against the ball's image positions. The views' design pixel size
(cell.design_values.SIDE_VIEW_DESIGN_UM_PER_PX) only sizes the search for the ball's silhouette.

Reading of the angles. The fit is of the whole rotation (three free angles cover every rotation), so the
scene decides the matrix C_R_W1 whatever convention the cameras were mounted or specified in: a view rotated
by Rz Ry Rx of some angles, or by its transpose, or by the paper's printed reading of them, is measured as
that matrix, and eqs (4)-(5) use it as measured. What the scene cannot decide is which three numbers label
it: the readings of perception.rotation give the same matrix and the same residual (docs/
rotation_convention.md). The routine writes its betas in `BallCalibrationSteps.rotation_reading` ("eq12",
the camera model's, unless asked otherwise) and says so in the result, which the calibration record
carries, so the record rebuilds the measured matrix exactly.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from cell.design_values import PIXEL_DESIGN_TOLERANCE, SIDE_VIEW_DESIGN_UM_PER_PX
from cell.errors import CalibrationStepError
from cell.procedures import grab, move
from devices.clock import Clock
from devices.sim import SimCell
from perception import circles
from perception.calibration import (
    TelecentricCalibration,
    angles_from_rotation_deg,
    calibrate_telecentric,
    project_telecentric,
)
from perception.errors import PerceptionError
from perception.rotation import RotationReading, angles_for_reading_deg, rotation_for_reading

log = logging.getLogger(__name__)
Beta = tuple[float, float, float]
View = Literal["c2", "c3"]
VIEWS: tuple[View, View] = ("c2", "c3")

# World-to-"eq 11" axis permutations: rows 0 and 1 of P R are the world directions of the image axes
# (u, -v) of the view (see the module docstring). Both are proper rotations (det +1).
VIEW_AXES: dict[View, np.ndarray] = {
    "c2": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
    "c3": np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),
}


class BallCalibrationError(CalibrationStepError):
    """The ball scene gave too few usable points or a fit too poor to trust; `reason` is a short token."""


@dataclass(frozen=True)
class BallCalibrationSteps:
    """How the ball scene is sampled.

    w1_centre_mm: the W1 position at which the ball is mounted to sit near the middle of the common field
    of C2 and C3 (W1's nominal start over A; devices.sim.config.BallSceneConfig documents the same).
    The grid is `levels` points per axis over +-`half_span_mm` about it (27 for 3: not coplanar); 0.7 mm
    keeps the ball (radius 0.15 mm, its mount known to ~0.15 mm) inside the views' 2.56 mm high field and
    within the side lenses' +-1 mm depth of field, and W1's 0.3 um repeatability weighs 1.4 times less on the
    angles than over +-0.5 mm.
    ball_radius_mm and design_um_per_px: the ball's nominal radius and the side views' design pixel size,
    which only size the search for the ball's silhouette (each view's pixel size is measured, see
    `view_pixel_um`). approach_mm: every point is approached from this far below on all three axes, so
    each axis lands afresh (independent repeatability errors, one approach direction) at every point.
    max_rms_px: a fit with a larger RMS image residual is refused. max_anisotropy: a view whose two image
    axes' scales differ (or whose axes are skewed) by more than this share is refused (not orthographic).
    reject_factor, reject_floor_px: a point whose image residual exceeds reject_factor times the median
    residual (4 medians of a 2-D normal residual are 3.4 sigma) and reject_floor_px is dropped and the view
    fitted again (a frame caught in a vibration burst, a point W1 did not land on).
    rotation_reading: the reading (perception.rotation) the measured rotations' betas are written in; it
    changes the three numbers, never the measured matrix.
    """

    w1_centre_mm: tuple[float, float, float] = (3.0, 2.0, 1.53)
    half_span_mm: float = 0.7
    levels: int = 3
    ball_radius_mm: float = 0.15
    design_um_per_px: float = SIDE_VIEW_DESIGN_UM_PER_PX
    approach_mm: float = 0.05
    max_rms_px: float = 0.5
    max_anisotropy: float = 0.01
    min_points: int = 12
    reject_factor: float = 4.0
    reject_floor_px: float = 0.05
    rotation_reading: RotationReading = "eq12"


@dataclass(frozen=True)
class SideViewCalibration:
    """What the ball scene measured: each view's rotation against W1 as (beta_x, beta_y, beta_z) deg under
    `rotation_reading` (perception.rotation), and pixel size (um/px)."""

    beta_c2_deg: Beta
    beta_c3_deg: Beta
    c2_um_per_px: float
    c3_um_per_px: float
    rotation_reading: RotationReading = "eq12"

    @property
    def R_c2_w1(self) -> np.ndarray:  # noqa: N802 (the paper's name)
        """C2_R_W1 (3x3) as measured: world to C2 components."""
        return rotation_for_reading(self.beta_c2_deg, self.rotation_reading)

    @property
    def R_c3_w1(self) -> np.ndarray:  # noqa: N802 (the paper's name)
        """C3_R_W1 (3x3) as measured: world to C3 components."""
        return rotation_for_reading(self.beta_c3_deg, self.rotation_reading)


def grid_targets(steps: BallCalibrationSteps) -> list[dict[str, float]]:
    """The W1 targets, in a serpentine order (each move is one grid step, mostly along one axis)."""
    offsets = np.linspace(-steps.half_span_mm, steps.half_span_mm, steps.levels)
    cx, cy, cz = steps.w1_centre_mm
    out = []
    for i, j, k in itertools.product(range(steps.levels), repeat=3):
        jj = j if i % 2 == 0 else steps.levels - 1 - j
        kk = k if (i * steps.levels + j) % 2 == 0 else steps.levels - 1 - k
        out.append({"x": cx + float(offsets[i]), "y": cy + float(offsets[jj]), "z": cz + float(offsets[kk])})
    return out


def solve_view(view: View, world_mm: np.ndarray, image_px: np.ndarray,
               k_px_per_mm: float) -> tuple[Beta, TelecentricCalibration]:
    """(beta_x, beta_y, beta_z) deg ("eq12" reading) of view `view` against W1 from world points (m, 3) mm
    and their image points (m, 2) px (u right, v down), and the solver's result (for N = P R P^T, see the
    module doc)."""
    P = VIEW_AXES[view]
    world = np.asarray(world_mm, dtype=float) @ P.T
    image = np.asarray(image_px, dtype=float) * np.array([1.0, -1.0])
    fit = calibrate_telecentric(world, image, k_px_per_mm)
    R = P.T @ fit.R @ P
    return angles_from_rotation_deg(R), fit


def view_pixel_um(world_mm: np.ndarray, image_px: np.ndarray) -> tuple[float, float]:
    """(um per px, anisotropy) of an orthographic view from world points (m, 3) mm and their image points
    (m, 2) px: the affine fit image = A p + t, k = the rms length of A's rows (px/mm). The anisotropy is the
    larger of the rows' relative length difference and their skew (|cos| of the angle between them): both 0
    for a telecentric view with square pixels."""
    world = np.asarray(world_mm, dtype=float)
    design = np.column_stack([world, np.ones(len(world))])
    coef, *_ = np.linalg.lstsq(design, np.asarray(image_px, dtype=float), rcond=None)
    rows = coef[:3].T  # (2, 3): px per mm of each image axis
    lengths = np.linalg.norm(rows, axis=1)
    k_px_per_mm = float(np.sqrt(np.mean(lengths ** 2)))
    anisotropy = max(abs(lengths[0] - lengths[1]) / k_px_per_mm,
                     abs(float(rows[0] @ rows[1])) / float(lengths[0] * lengths[1]))
    return 1000.0 / k_px_per_mm, float(anisotropy)


def measure_ball_px(image: np.ndarray, radius_px: float) -> tuple[float, float]:
    """(u, v) px of the ball's silhouette centre."""
    fit = circles.measure_circle(image, (0.85 * radius_px, 1.15 * radius_px), polarity="dark_inside")
    return fit.center_px


def calibrate_views(sim: SimCell, clock: Clock, progress: Callable[[str], object] | None = None,
                    steps: BallCalibrationSteps | None = None) -> SideViewCalibration:
    """C2's and C3's rotations and pixel sizes measured on the ball scene; W1 is back where it was, the scene
    off."""
    steps = steps or BallCalibrationSteps()

    def say(text: str) -> None:
        log.info(text)
        if progress:
            progress(text)

    devices = sim.devices
    targets = grid_targets(steps)
    radius_px = steps.ball_radius_mm * 1000.0 / steps.design_um_per_px
    say(f"front/side view rotations: calibration ball at {len(targets)} W1 positions "
        f"(+-{steps.half_span_mm:g} mm about {steps.w1_centre_mm})")
    start = devices.w1.position()
    world: dict[View, list[tuple[float, float, float]]] = {"c2": [], "c3": []}
    image: dict[View, list[tuple[float, float]]] = {"c2": [], "c3": []}
    sim.enable_ball_scene(True)
    try:
        for n, target in enumerate(targets, start=1):
            move(devices.w1, clock, {axis: value - steps.approach_mm for axis, value in target.items()})
            reached = move(devices.w1, clock, target)
            p = (reached["x"], reached["y"], reached["z"])
            for view in VIEWS:
                camera = devices.c2 if view == "c2" else devices.c3
                try:
                    uv = measure_ball_px(grab(camera, clock), radius_px)
                except PerceptionError as err:
                    say(f"  {view}: no ball at W1 position {n} ({err.reason}), point skipped")
                    continue
                world[view].append(p)
                image[view].append(uv)
        move(devices.w1, clock, start)
    finally:
        sim.enable_ball_scene(False)
    betas: dict[View, Beta] = {}
    pixels_um: dict[View, float] = {}
    for view in VIEWS:
        m = len(world[view])
        if m < steps.min_points:
            raise BallCalibrationError(
                "too_few_ball_points", f"{view} found the ball at {m} positions, need {steps.min_points}")
        pixel_um, beta_eq12, fit, kept = _robust_view_fit(view, np.array(world[view]), np.array(image[view]),
                                                          steps)
        if not (fit.rms_px <= steps.max_rms_px and all(math.isfinite(b) for b in beta_eq12)):
            raise BallCalibrationError(
                "poor_fit", f"{view}: RMS image residual {fit.rms_px:.3f} px > {steps.max_rms_px} px")
        # The measured matrix, relabelled in the reading asked for (the same matrix, other numbers).
        beta = angles_for_reading_deg(rotation_for_reading(beta_eq12, "eq12"), steps.rotation_reading)
        betas[view], pixels_um[view] = beta, pixel_um
        say(f"  {view}: {pixel_um:.4f} um/px, beta = ({beta[0]:.3f}, {beta[1]:.3f}, {beta[2]:.3f}) deg "
            f"({steps.rotation_reading} reading) from {kept} points ({m - kept} rejected), RMS residual "
            f"{fit.rms_px:.3f} px, {fit.iterations} LM steps")
    return SideViewCalibration(betas["c2"], betas["c3"], pixels_um["c2"], pixels_um["c3"], steps.rotation_reading)


def point_residuals_px(view: View, world_mm: np.ndarray, image_px: np.ndarray, k_px_per_mm: float,
                       fit: TelecentricCalibration) -> np.ndarray:
    """Each point's image residual (m,) px under `solve_view`'s fit `fit` (its N = P R P^T frame)."""
    P = VIEW_AXES[view]
    projected = project_telecentric(np.asarray(world_mm, dtype=float) @ P.T, fit.beta_deg, fit.p_mm, k_px_per_mm)
    return np.linalg.norm(projected - np.asarray(image_px, dtype=float) * np.array([1.0, -1.0]), axis=1)


def _robust_view_fit(view: View, world: np.ndarray, image: np.ndarray, steps: BallCalibrationSteps
                     ) -> tuple[float, Beta, TelecentricCalibration, int]:
    """(pixel um, beta, fit, points kept) of one view: fitted, points beyond the rejection threshold
    dropped, fitted again until no point changes side (at most 5 rounds)."""
    keep = np.ones(len(world), bool)
    for _ in range(5):
        pixel_um = _measured_pixel_um(view, world[keep], image[keep], steps)
        k_px_per_mm = 1000.0 / pixel_um
        beta, fit = solve_view(view, world[keep], image[keep], k_px_per_mm)
        residual = point_residuals_px(view, world, image, k_px_per_mm, fit)
        limit = max(steps.reject_factor * float(np.median(residual[keep])), steps.reject_floor_px)
        new_keep = residual <= limit
        if np.array_equal(new_keep, keep):
            break
        if new_keep.sum() < steps.min_points:
            raise BallCalibrationError("too_few_ball_points", f"{view}: {int(new_keep.sum())} points within "
                                                              f"{limit:.3f} px of the fit, need {steps.min_points}")
        keep = new_keep
    return pixel_um, beta, fit, int(keep.sum())


def _measured_pixel_um(view: View, world: np.ndarray, image: np.ndarray, steps: BallCalibrationSteps) -> float:
    """`view_pixel_um`, refused when the view is not orthographic or too far from its design value (the
    ball's search, sized from the design value, could not have found the ball reliably)."""
    pixel_um, anisotropy = view_pixel_um(world, image)
    if not anisotropy <= steps.max_anisotropy:
        raise BallCalibrationError(
            "not_orthographic", f"{view}: image axes differ by {anisotropy:.4f} > {steps.max_anisotropy}")
    if not abs(pixel_um / steps.design_um_per_px - 1.0) <= PIXEL_DESIGN_TOLERANCE:
        raise BallCalibrationError(
            "pixel_far_from_design", f"{view}: {pixel_um:.4f} um/px, design {steps.design_um_per_px} um/px")
    return pixel_um
