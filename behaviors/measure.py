"""Measurement leaves (`Check*`-style: they answer in the tick they start): circles, matching, attitude.

The work is done by `perception`; these leaves choose the inputs, judge the quality figures, write the
result to the blackboard and log both.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from py_trees.common import Status

from behaviors.geometry import roi_around, top_px_to_world_mm
from behaviors.leaf import CellLeaf
from devices.protocols import Frame
from perception import attitude, circles, edges, matching
from perception.errors import PerceptionError

RoiFn = Callable[[CellLeaf, Frame], tuple[int, int, int, int] | None]
EDGE_BAND_PX = 48  # rows kept either side of an edge the attitude was measured on (+-3 deg over 1280 px)


class MeasureCircle(CellLeaf):
    """Fit the circle of radius in `radius_mm` (min, max) in the top-view frame at `frame_key`.

    Writes its centre in pixels to `px_key` and in world mm (from W1's position) to `mm_key`.
    FAILURE `circle_not_found` or `circle_untrusted` (inlier share or rms outside bounds).
    """

    def __init__(self, name: str, frame_key: str, radius_mm: tuple[float, float], px_key: str,
                 mm_key: str, *, min_inlier_share: float = 0.6, max_rms_px: float = 1.5,
                 roi: RoiFn | None = None, reads: tuple[str, ...] = ()) -> None:
        super().__init__(name, reads=(frame_key, *reads), writes=(px_key, mm_key))
        self.frame_key, self.radius_mm, self.px_key, self.mm_key = frame_key, radius_mm, px_key, mm_key
        self.min_inlier_share, self.max_rms_px, self.roi = min_inlier_share, max_rms_px, roi

    def update(self) -> Status:
        frame: Frame = self.get(self.frame_key)
        px_per_mm = 1000.0 / self.ctx.calibration.c1_um_per_px
        radius_px = (self.radius_mm[0] * px_per_mm, self.radius_mm[1] * px_per_mm)
        roi = self.roi(self, frame) if self.roi else None
        try:
            fit = circles.measure_circle(frame.image, radius_px, roi=roi)
        except PerceptionError as error:
            self.perception("circle", False, "circle_not_found", {}, {})
            self.keep_frame(frame, "circle_not_found")
            return self.fail("circle_not_found", str(error))
        ok = fit.inlier_share >= self.min_inlier_share and fit.rms_px <= self.max_rms_px
        center_mm = top_px_to_world_mm(fit.center_px, self.ctx.devices.w1.position(), frame.image.shape,
                                       self.ctx.calibration)
        self.perception("circle", ok, "" if ok else "circle_untrusted",
                        {"center_px": list(fit.center_px), "radius_px": fit.radius_px,
                         "center_mm": list(center_mm)},
                        {"rms_px": fit.rms_px, "inlier_share": fit.inlier_share, "n_points": fit.n_points})
        if not ok:
            self.keep_frame(frame, "circle_untrusted")
            return self.fail("circle_untrusted",
                             f"inlier share {fit.inlier_share:.2f}, rms {fit.rms_px:.2f} px")
        self.set(self.px_key, tuple(fit.center_px))
        self.set(self.mm_key, center_mm)
        self.keep_frame(frame, "used_by", roi_around(fit.center_px, fit.radius_px + 24, frame.image.shape))
        return Status.SUCCESS


class MatchACentre(CellLeaf):
    """Find A's inner circle in the top view by matching the model template near B's centre.

    Writes `a/center_px`. FAILURE `match_untrusted` when the match's confidence figures refuse it.
    """

    def __init__(self, name: str, frame_key: str = "top/frame", search_half_px: float = 60.0) -> None:
        super().__init__(name, reads=(frame_key, "b/center_px"), writes=("a/center_px",))
        self.frame_key = frame_key
        self.search_half_px = search_half_px
        self._template: np.ndarray | None = None

    def template(self) -> np.ndarray:
        if self._template is None:
            process, px_per_mm = self.ctx.process, 1000.0 / self.ctx.calibration.c1_um_per_px
            r_in = process.a_inner_radius_mm * px_per_mm
            size = int(2 * (r_in + 45)) | 1
            self._template = matching.ring_template(r_in, r_in + 60, size)
        return self._template

    def update(self) -> Status:
        frame: Frame = self.get(self.frame_key)
        template = self.template()
        half = (template.shape[0] - 1) / 2 + self.search_half_px
        roi = roi_around(self.get("b/center_px"), half, frame.image.shape)
        found = matching.match(frame.image, template, roi=roi)
        self.perception("match", found.ok, found.reason, {"center_px": list(found.center_px)},
                        {"score": found.score, "psr": found.psr, "second_peak_ratio": found.second_peak_ratio})
        if not found.ok:
            self.keep_frame(frame, "match_untrusted", roi)
            return self.fail("match_untrusted",
                             f"{found.reason} (score {found.score:.3f}, psr {found.psr:.1f}, "
                             f"second peak {found.second_peak_ratio:.2f})")
        self.set("a/center_px", tuple(found.center_px))
        self.keep_frame(frame, "used_by", roi)
        return Status.SUCCESS


class FitACentre(CellLeaf):
    """Fallback: A's inner-circle centre by a robust circle fit (stains rejected as outliers)."""

    def __init__(self, name: str, frame_key: str = "top/frame") -> None:
        super().__init__(name, reads=(frame_key, "b/center_px"), writes=("a/center_px",))
        self.frame_key = frame_key

    def update(self) -> Status:
        frame: Frame = self.get(self.frame_key)
        px_per_mm = 1000.0 / self.ctx.calibration.c1_um_per_px
        r_in = self.ctx.process.a_inner_radius_mm * px_per_mm
        roi = roi_around(self.get("b/center_px"), r_in + 120, frame.image.shape)
        try:
            fit = circles.measure_circle(frame.image, (0.9 * r_in, 1.1 * r_in), roi=roi)
        except PerceptionError as error:
            return self.fail("fit_failed", str(error))
        ok = fit.inlier_share >= self.ctx.process.fallback_min_inlier_share
        self.perception("circle", ok, "" if ok else "fit_untrusted",
                        {"center_px": list(fit.center_px), "radius_px": fit.radius_px},
                        {"rms_px": fit.rms_px, "inlier_share": fit.inlier_share, "n_points": fit.n_points})
        if not ok:
            self.keep_frame(frame, "fit_untrusted", roi)
            return self.fail("fit_untrusted", f"inlier share {fit.inlier_share:.2f} below "
                             f"{self.ctx.process.fallback_min_inlier_share:.2f}")
        self.set("a/center_px", tuple(fit.center_px))
        self.keep_frame(frame, "used_by", roi)
        return Status.SUCCESS


class ComputeAttitudeTarget(CellLeaf):
    """Eqs (3)-(7): A's normal from P1..P3 and the target attitudes phi*_x, phi*_y (deg) of B."""

    def __init__(self, name: str) -> None:
        super().__init__(name, reads=("a/p1", "a/p2", "a/p3"), writes=("a/normal", "attitude/target_deg"))

    def update(self) -> Status:
        points = [np.asarray(self.get(f"a/p{i}")) for i in (1, 2, 3)]
        normal = attitude.normal_from_points(*points)
        cal = self.ctx.calibration
        target = attitude.view_attitudes_deg(normal, cal.R_c2_w1, cal.R_c3_w1)
        self.set("a/normal", tuple(float(c) for c in normal))
        self.set("attitude/target_deg", (float(target[0]), float(target[1])))
        self.perception("attitude", True, "", {"normal": [float(c) for c in normal],
                                               "phi_target_deg": list(target)}, {})
        return Status.SUCCESS


class MeasureBAttitude(CellLeaf):
    """B's attitude (phi_x, phi_y) in deg from its edge contour in the front and side views."""

    def __init__(self, name: str, max_rms_px: float = 1.0) -> None:
        super().__init__(name, reads=("front/frame", "side/frame"), writes=("b/attitude_deg",))
        self.max_rms_px = max_rms_px

    def update(self) -> Status:
        fits = []
        for key in ("front/frame", "side/frame"):
            frame: Frame = self.get(key)
            try:
                fit = edges.measure_edge_angle(frame.image)
            except PerceptionError as error:
                self.keep_frame(frame, "edge_not_found")
                return self.fail("edge_not_found", f"{frame.camera}: {error}")
            if fit.rms_px > self.max_rms_px:
                self.keep_frame(frame, "edge_untrusted")
                return self.fail("edge_untrusted", f"{frame.camera}: rms {fit.rms_px:.2f} px")
            fits.append(fit)
            rows, cols = frame.image.shape
            band = (0, max(0, int(fit.offset_px) - EDGE_BAND_PX), cols, min(rows, int(fit.offset_px) + EDGE_BAND_PX))
            self.keep_frame(frame, "used_by", band)
        phi = (90.0 - fits[0].angle_deg, 90.0 - fits[1].angle_deg)
        self.set("b/attitude_deg", phi)
        self.perception("edge", True, "", {"phi_deg": list(phi)},
                        {"rms_px": [f.rms_px for f in fits], "n_points": [f.n_points for f in fits]})
        return Status.SUCCESS
