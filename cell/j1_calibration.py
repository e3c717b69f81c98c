"""J1 (paper eq 20) measured robustly: B's attitude seen by C2/C3 against W5's tilts, a least-squares fit.

J1 = d(phi_x, phi_y) / d(theta_x, theta_y): phi from the edge angle of B's top edge in the front (C2, phi_x)
and side (C3, phi_y) views (phi = 90 - edge angle, deg), theta W5's tilt axes (deg). Real side views see
B's machined rim, not a straight line: its edge angle carries errors of ~0.2 deg (the paper, section V.B),
which grow as B tilts toward the camera (the silhouette of B's 8 mm rim curves, burrs come and go), and
change from frame to frame where two rim features compete. Two +-0.4 deg steps turn such errors into J1
errors of tens of per cent. So:

- the pattern is centred where each view sees B's top rim edge-on (B's normal square to both optic axes,
  from the views' calibrated rotations; level without them), reached from the start's phi through J1's
  design value. There the silhouette is straightest: a view's edge error grows both ways as B tilts toward
  or away from it (a V about that tilt, ~0.04 deg per deg measured on the paper world), so a cross symmetric
  about it cancels that error in the slope, where one about B's start pose turns it into a cross term of
  J1 (+0.02 to +0.05). It is also within ~1 deg of level, where the servo later works (B brought to A's
  attitude);
- several steps each way along each axis (a cross), up to a few degrees (the views' edges stay within the
  edge search's +-10 deg, W5 within its travel), every point approached from below (one direction, as a
  goniometer with play needs);
- several frames per point, their median per view (a frame whose edge fit locks on another feature drops out);
- per view, phi = c + J row . d + v . |d| (d = theta - centre; v, the V of the edge's error about edge-on,
  is modelled so that it is neither taken for an outlier nor left in the residuals) fitted by least squares
  over all the points of both arms, points beyond `reject_sigmas` robust sigmas of the residuals rejected
  and the fit repeated;
- the fit's RMS residual, rejected points and each element's standard error reported; a fit too poor, too
  uncertain, or a J1 beyond the design tolerance of the identity is refused with a named reason.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cell.design_values import J1_DESIGN, J1_DESIGN_TOLERANCE, W5_TILT_TRAVEL_DEG
from cell.errors import CalibrationStepError
from cell.procedures import grab, move
from devices.clock import Clock
from devices.protocols import CellDevices
from perception import edges
from perception.attitude import view_attitudes_deg
from perception.errors import PerceptionError

log = logging.getLogger(__name__)
AXES = ("theta_x", "theta_y")
LEVEL_DEG = 90.0
"""phi of a level B in both views (eqs 6-7)."""


class J1CalibrationError(CalibrationStepError):
    """J1 could not be measured to be trusted; `reason` is a short token."""


@dataclass(frozen=True)
class J1Steps:
    """How J1 is sampled and when its fit is refused (deg unless named otherwise).

    offsets_deg: the tilts of each arm of the cross about its centre, each way (+-); approach_deg: every
    point is approached from this far below. frames: frames per view per point (their median is used).
    travel_deg: W5's tilt travel (soft limits +-, design value); offsets that would leave it are dropped.
    reject_sigmas, reject_floor_deg: a point whose residual exceeds reject_sigmas times the robust sigma
    (1.4826 MAD, at least reject_floor_deg) is rejected. min_points: per view, after rejection, at least
    this many points on each arm. max_rms_deg: the largest RMS residual of the inliers (half the paper's
    0.2 deg accuracy of the views' attitude). max_standard_error: the largest standard error of a J1 element.
    """

    offsets_deg: tuple[float, ...] = (0.5, 1.0, 1.5, 2.0)
    approach_deg: float = 0.1
    frames: int = 3
    travel_deg: float = W5_TILT_TRAVEL_DEG
    reject_sigmas: float = 3.0
    reject_floor_deg: float = 0.01
    min_points: int = 4
    max_rms_deg: float = 0.1
    max_standard_error: float = 0.02
    design: tuple[tuple[float, float], tuple[float, float]] = J1_DESIGN
    design_tolerance: float = J1_DESIGN_TOLERANCE


@dataclass(frozen=True)
class J1Fit:
    """A measured J1 and how well the points support it.

    j1: 2x2, rows (phi_x, phi_y), columns (theta_x, theta_y). standard_error: 2x2, each element's standard
    error from the fit's residuals. rms_deg: (C2, C3) RMS residual of the inliers, deg. points: (C2, C3)
    inlier points; rejected: (C2, C3) points rejected as outliers. centre_deg: W5 (theta_x, theta_y) the
    pattern was centred on.
    """

    j1: np.ndarray
    standard_error: np.ndarray
    rms_deg: tuple[float, float]
    points: tuple[int, int]
    rejected: tuple[int, int]
    centre_deg: tuple[float, float]

    def summary(self) -> str:
        """One line for the operator."""
        j = self.j1
        return (f"J1 = (({j[0, 0]:.4f}, {j[0, 1]:.4f}), ({j[1, 0]:.4f}, {j[1, 1]:.4f})), standard error "
                f"<= {self.standard_error.max():.4f}, RMS residual C2 {self.rms_deg[0]:.3f} deg / C3 "
                f"{self.rms_deg[1]:.3f} deg, {self.points[0]}/{self.points[1]} points, "
                f"{self.rejected[0]}/{self.rejected[1]} rejected")


def view_phis_deg(devices: CellDevices, clock: Clock, frames: int) -> tuple[float | None, float | None]:
    """(phi_x, phi_y) deg: the median over `frames` frames of each view's 90 - edge angle (None: no edge)."""
    out: list[float | None] = []
    for camera in (devices.c2, devices.c3):
        phis = []
        for _ in range(frames):
            try:
                phis.append(90.0 - edges.measure_edge_angle(grab(camera, clock)).angle_deg)
            except PerceptionError as err:
                log.info("%s: no edge (%s), frame skipped", camera.name, err.reason)
        out.append(float(np.median(phis)) if phis else None)
    return out[0], out[1]


def pattern_deg(centre: tuple[float, float], steps: J1Steps) -> list[tuple[float, float]]:
    """The cross's W5 (theta_x, theta_y) points, each arm from its lowest tilt up (offsets beyond the
    travel dropped); the centre is on both arms."""
    offsets = sorted({0.0, *steps.offsets_deg, *(-o for o in steps.offsets_deg)})
    points = []
    for i in range(2):
        for o in offsets:
            p = [centre[0], centre[1]]
            p[i] += o
            if abs(p[i]) + steps.approach_deg <= steps.travel_deg:
                points.append((p[0], p[1]))
    return points


def fit_j1(theta_deg: np.ndarray, phi_deg: np.ndarray, centre: tuple[float, float], steps: J1Steps) -> J1Fit:
    """J1 from W5 tilts (m, 2) and measured phis (m, 2; NaN where a view found no edge), per view a robust
    least-squares fit (with the V term); refused (J1CalibrationError) when the points do not support it."""
    theta = np.asarray(theta_deg, dtype=float) - np.asarray(centre, dtype=float)
    rows, errors, rms, inliers, rejected = [], [], [], [], []
    for view, name in enumerate(("C2", "C3")):
        ok = np.isfinite(phi_deg[:, view])
        x, y = theta[ok], np.asarray(phi_deg, dtype=float)[ok, view]
        design = np.column_stack([np.ones(len(x)), x, np.abs(x)])
        keep = np.ones(len(x), bool)
        for _ in range(10):
            if keep.sum() < design.shape[1]:
                break
            coef, *_ = np.linalg.lstsq(design[keep], y[keep], rcond=None)
            residual = y - design @ coef
            sigma = max(1.4826 * float(np.median(np.abs(residual[keep] - np.median(residual[keep])))),
                        steps.reject_floor_deg)
            new_keep = np.abs(residual) <= steps.reject_sigmas * sigma
            if np.array_equal(new_keep, keep):
                break
            keep = new_keep
        on_arm = [int(np.sum(keep & (np.abs(x[:, i]) > 1e-9))) for i in range(2)]
        if min(on_arm) < steps.min_points:
            raise J1CalibrationError("too_few_points", f"{name}: {on_arm} inlier points off the centre on the "
                                                       f"theta_x/theta_y arms, need {steps.min_points} each")
        coef, *_ = np.linalg.lstsq(design[keep], y[keep], rcond=None)
        residual = y[keep] - design[keep] @ coef
        dof = max(int(keep.sum()) - design.shape[1], 1)
        variance = float(residual @ residual) / dof
        covariance = variance * np.linalg.inv(design[keep].T @ design[keep])
        rows.append(coef[1:3])
        errors.append(np.sqrt(np.diag(covariance))[1:3])
        rms.append(float(np.sqrt(np.mean(residual ** 2))))
        inliers.append(int(keep.sum()))
        rejected.append(int((~keep).sum()))
    fit = J1Fit(np.array(rows), np.array(errors), (rms[0], rms[1]), (inliers[0], inliers[1]),
                (rejected[0], rejected[1]), centre)
    _check(fit, steps)
    return fit


def _check(fit: J1Fit, steps: J1Steps) -> None:
    if max(fit.rms_deg) > steps.max_rms_deg:
        raise J1CalibrationError("poor_fit", f"RMS residual {max(fit.rms_deg):.3f} deg > {steps.max_rms_deg} "
                                             f"deg: {fit.summary()}")
    if fit.standard_error.max() > steps.max_standard_error:
        raise J1CalibrationError("uncertain", f"standard error {fit.standard_error.max():.4f} > "
                                              f"{steps.max_standard_error}: {fit.summary()}")
    off = float(np.abs(fit.j1 - np.asarray(steps.design)).max())
    if off > steps.design_tolerance:
        raise J1CalibrationError("far_from_design", f"J1 off its design value by {off:.3f} > "
                                                    f"{steps.design_tolerance}: {fit.summary()}")


def edge_on_phis_deg(r_c2_w1: np.ndarray, r_c3_w1: np.ndarray) -> tuple[float, float]:
    """(phi_x, phi_y) deg at which C2 and C3 both see B's top rim edge-on: B's normal square to both optic
    axes (C2 looks along its y axis, row 1 of C2_R_W1; C3 along its x axis, row 0 of C3_R_W1)."""
    normal = np.cross(np.asarray(r_c2_w1)[1], np.asarray(r_c3_w1)[0])
    normal = normal if normal[2] > 0.0 else -normal
    return view_attitudes_deg(normal, r_c2_w1, r_c3_w1)


def measure_j1(devices: CellDevices, clock: Clock, steps: J1Steps | None = None,
               centre_phi_deg: tuple[float, float] = (LEVEL_DEG, LEVEL_DEG),
               progress: Callable[[str], object] | None = None) -> J1Fit:
    """J1 of the cell from W5 tilts about the pose where B shows `centre_phi_deg` (`edge_on_phis_deg` of the
    views' rotations; level by default), fitted and checked (see the module doc); W5 ends where it started."""
    steps = steps or J1Steps()
    start = devices.w5.position()
    phi0 = view_phis_deg(devices, clock, steps.frames)
    centre = (start["theta_x"], start["theta_y"])
    if None not in phi0:
        # The tilt that brings B to centre_phi_deg by J1's design value: theta = start + J_design^-1 dphi.
        level = np.linalg.solve(np.asarray(steps.design), np.asarray(centre_phi_deg) - np.array(phi0, dtype=float))
        limit = steps.travel_deg - max(steps.offsets_deg) - steps.approach_deg
        centre = (float(np.clip(start["theta_x"] + level[0], -limit, limit)),
                  float(np.clip(start["theta_y"] + level[1], -limit, limit)))
    points = pattern_deg(centre, steps)
    theta, phi = [], []
    previous: tuple[float, float] | None = None
    for p in points:
        # Within an arm each point is one step up from the last; anywhere else, approach from below.
        if previous is None or not all(b >= a for a, b in zip(previous, p, strict=True)):
            move(devices.w5, clock, {"theta_x": p[0] - steps.approach_deg, "theta_y": p[1] - steps.approach_deg})
        reached = move(devices.w5, clock, {"theta_x": p[0], "theta_y": p[1]})
        previous = p
        phis = view_phis_deg(devices, clock, steps.frames)
        theta.append((reached["theta_x"], reached["theta_y"]))
        phi.append([np.nan if v is None else v for v in phis])
    move(devices.w5, clock, {"theta_x": start["theta_x"] - steps.approach_deg,
                             "theta_y": start["theta_y"] - steps.approach_deg})
    move(devices.w5, clock, {"theta_x": start["theta_x"], "theta_y": start["theta_y"]})
    fit = fit_j1(np.array(theta), np.array(phi), centre, steps)
    text = f"{fit.summary()} (cross of {len(points)} points about W5 ({centre[0]:.3f}, {centre[1]:.3f}) deg)"
    log.info(text)
    if progress:
        progress(text)
    return fit
