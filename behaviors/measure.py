"""Measurement leaves (`Check*`-style: they answer in the tick they start): circles, matching, attitude.

The work is done by `perception`. Each measuring leaf has a pure `judge(image, cal, process, origin)`: the
measurement and the decision on its quality figures, for an image whose pixel (0, 0) is `origin` of the
camera's full frame. `update()` runs it on the live frame, writes the blackboard and logs both; `cell
reperceive` runs the same `judge` on the logged frames with changed parameters.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from py_trees.common import Status

from behaviors.context import Roi
from behaviors.geometry import roi_around, top_px_to_world_mm
from behaviors.leaf import CellLeaf
from behaviors.params import ProcessParams
from devices.protocols import Frame
from perception import attitude, circles, edges, matching
from perception.calibration import CellCalibration
from perception.circles import EdgeModel
from perception.errors import PerceptionError

RoiFn = Callable[[CellLeaf, Frame], Roi | None]
EDGE_BAND_PX = 48  # rows kept either side of an edge the attitude was measured on (+-3 deg over 1280 px)
Origin = tuple[int, int]


@dataclass(frozen=True)
class Judgement:
    """A measurement and the leaf's decision on it. `result` in full-frame pixels (and deg)."""

    ok: bool
    reason: str
    message: str
    kind: str
    result: dict[str, Any] = field(default_factory=dict)
    quality: dict[str, Any] = field(default_factory=dict)


def _shift(roi: Roi | None, origin: Origin) -> Roi | None:
    """A full-frame roi in the coordinates of an image whose (0, 0) is `origin`."""
    if roi is None:
        return None
    return roi[0] - origin[0], roi[1] - origin[1], roi[2] - origin[0], roi[3] - origin[1]


class JudgingLeaf(CellLeaf):
    """A leaf whose decision is a pure function of one image (see the module docstring)."""

    kind = ""

    def judge(self, image: np.ndarray, cal: CellCalibration, process: ProcessParams,
              origin: Origin = (0, 0), roi: Roi | None = None) -> Judgement:
        raise NotImplementedError

    def _log(self, judgement: Judgement) -> None:
        self.perception(judgement.kind, judgement.ok, judgement.reason, judgement.result, judgement.quality)

    def judge_views(self, keys: tuple[str, ...]) -> list[tuple[Frame, Judgement]] | None:
        """Judge the frame at each blackboard key; at the first one refused, log it, keep the frame, record the
        failure (its reason, the camera named) and return None."""
        judged = []
        for key in keys:
            frame: Frame = self.get(key)
            judgement = self.judge(frame.image, self.ctx.calibration, self.ctx.process)
            if not judgement.ok:
                self._log(judgement)
                self.keep_frame(frame, judgement.reason)
                self.fail(judgement.reason, f"{frame.camera}: {judgement.message}")
                return None
            judged.append((frame, judgement))
        return judged


class MeasureCircle(JudgingLeaf):
    """Fit the circle of radius in `radius_mm` (min, max) in the top-view frame at `frame_key`.

    Writes its centre in pixels to `px_key` and in world mm (from W1's position) to `mm_key`.
    FAILURE `circle_not_found` or `circle_untrusted` (inlier share or rms outside bounds).
    """

    kind = "circle"

    def __init__(self, name: str, frame_key: str, radius_mm: tuple[float, float], px_key: str,
                 mm_key: str, *, min_inlier_share: float = 0.6, max_rms_px: float = 1.5,
                 roi: RoiFn | None = None, reads: tuple[str, ...] = (), edge_model: EdgeModel = "auto") -> None:
        super().__init__(name, reads=(frame_key, *reads), writes=(px_key, mm_key))
        self.frame_key, self.radius_mm, self.px_key, self.mm_key = frame_key, radius_mm, px_key, mm_key
        self.min_inlier_share, self.max_rms_px, self.roi = min_inlier_share, max_rms_px, roi
        self.edge_model = edge_model  # "occluding" where A is measured over B (see circles.measure_circle)

    def min_inlier(self, process: ProcessParams) -> float:
        return self.min_inlier_share

    def judge(self, image: np.ndarray, cal: CellCalibration, process: ProcessParams,
              origin: Origin = (0, 0), roi: Roi | None = None) -> Judgement:
        px_per_mm = 1000.0 / cal.c1_um_per_px
        radius_px = (self.radius_mm[0] * px_per_mm, self.radius_mm[1] * px_per_mm)
        try:
            fit = circles.measure_circle(image, radius_px, roi=_shift(roi, origin), edge_model=self.edge_model)
        except PerceptionError as error:
            return Judgement(False, "circle_not_found", str(error), self.kind)
        centre = (fit.center_px[0] + origin[0], fit.center_px[1] + origin[1])
        min_share = self.min_inlier(process)
        ok = fit.inlier_share >= min_share and fit.rms_px <= self.max_rms_px
        return Judgement(ok, "" if ok else "circle_untrusted",
                         f"inlier share {fit.inlier_share:.2f} (min {min_share:.2f}), rms {fit.rms_px:.2f} px",
                         self.kind, {"center_px": list(centre), "radius_px": fit.radius_px},
                         {"rms_px": fit.rms_px, "inlier_share": fit.inlier_share, "n_points": fit.n_points})

    def frame_roi(self, frame: Frame) -> Roi | None:
        return self.roi(self, frame) if self.roi else None

    def update(self) -> Status:
        frame: Frame = self.get(self.frame_key)
        roi = self.frame_roi(frame)
        judgement = self.judge(frame.image, self.ctx.calibration, self.ctx.process, roi=roi)
        self._log(judgement)
        if not judgement.ok:
            self.keep_frame(frame, judgement.reason, roi)
            return self.fail(judgement.reason, judgement.message)
        centre = tuple(judgement.result["center_px"])
        self.set(self.px_key, centre)
        self.set(self.mm_key, top_px_to_world_mm(centre, self.ctx.devices.w1.position(), frame.image.shape,
                                                 self.ctx.calibration))
        self.keep_frame(frame, "used_by", roi_around(centre, judgement.result["radius_px"] + 24, frame.image.shape))
        return Status.SUCCESS


STEADY_PX = 0.3  # frames whose centres agree this well were not shaken against each other


class MeasureCircleSteady(MeasureCircle):
    """MeasureCircle on several frames of a still scene (blackboard list at `frame_key`): the centre is the
    mean over the largest group of frames that agree within STEADY_PX; a shaken camera (vibration) moves
    single frames by pixels. FAILURE `image_unsteady` when fewer than half the frames agree, after
    `settle_s` of waiting, so that a Retry around it looks again once the shaking may have stopped.
    """

    def __init__(self, *args: Any, settle_s: float = 2.0, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.settle_s = settle_s
        self._failing_until_s: float | None = None

    def initialise(self) -> None:
        super().initialise()
        self._failing_until_s = None

    def update(self) -> Status:
        if self._failing_until_s is not None:
            return Status.RUNNING if self.ctx.now_s() < self._failing_until_s else Status.FAILURE
        frames: list[Frame] = self.get(self.frame_key)
        judged = [(frame, self.judge(frame.image, self.ctx.calibration, self.ctx.process)) for frame in frames]
        good = [(f, j) for f, j in judged if j.ok]
        if not good:
            frame, judgement = judged[-1]
            self._log(judgement)
            self.keep_frame(frame, judgement.reason)
            return self.fail(judgement.reason, judgement.message)
        centres = np.array([j.result["center_px"] for _, j in good])
        agree = [np.linalg.norm(centres - c, axis=1) <= STEADY_PX for c in centres]
        best = max(agree, key=lambda mask: int(mask.sum()))
        if best.sum() * 2 <= len(frames):
            spread = float(np.ptp(centres, axis=0).max())
            self.perception("circle", False, "image_unsteady", {"centers_px": centres.tolist()}, {"spread_px": spread})
            self.fail("image_unsteady", f"only {int(best.sum())} of {len(frames)} frames agree "
                      f"within {STEADY_PX} px (spread {spread:.2f} px): the camera is shaking")
            self._failing_until_s = self.ctx.now_s() + self.settle_s
            return Status.RUNNING
        mean = centres[best].mean(axis=0)
        centre = (float(mean[0]), float(mean[1]))
        frame, judgement = good[int(np.argmax(best))]
        self.perception("circle", True, "", {"center_px": list(centre), "frames_used": int(best.sum()),
                                             "frames": len(frames)}, judgement.quality)
        self.set(self.px_key, centre)
        self.set(self.mm_key, top_px_to_world_mm(centre, self.ctx.devices.w1.position(), frame.image.shape,
                                                 self.ctx.calibration))
        self.keep_frame(frame, "used_by", roi_around(centre, judgement.result["radius_px"] + 24, frame.image.shape))
        return Status.SUCCESS


class FitACentre(MeasureCircle):
    """Fallback: A's inner-circle centre by a robust circle fit (stains rejected as outliers), near B.

    Trusted only with `process.fallback_min_inlier_share` of the edge found; FAILURE `circle_untrusted`.
    """

    def __init__(self, name: str, frame_key: str = "top/frame") -> None:
        super().__init__(name, frame_key, (0.0, 0.0), "a/center_px", "a/center_mm_fit", reads=("b/center_px",),
                         edge_model="occluding")

    def min_inlier(self, process: ProcessParams) -> float:
        return process.fallback_min_inlier_share

    def judge(self, image: np.ndarray, cal: CellCalibration, process: ProcessParams,
              origin: Origin = (0, 0), roi: Roi | None = None) -> Judgement:
        self.radius_mm = (0.9 * process.a_inner_radius_mm, 1.1 * process.a_inner_radius_mm)
        return super().judge(image, cal, process, origin, roi)

    def frame_roi(self, frame: Frame) -> Roi | None:
        r_in = self.ctx.process.a_inner_radius_mm * 1000.0 / self.ctx.calibration.c1_um_per_px
        return roi_around(self.get("b/center_px"), r_in + 120, frame.image.shape)


class MatchACentre(JudgingLeaf):
    """Find A's inner circle in the top view by matching the model template near B's centre.

    Writes `a/center_px`. FAILURE `match_untrusted` when the match's confidence figures refuse it.
    """

    kind = "match"

    def __init__(self, name: str, frame_key: str = "top/frame", search_half_px: float = 60.0) -> None:
        super().__init__(name, reads=(frame_key, "b/center_px"), writes=("a/center_px",))
        self.frame_key = frame_key
        self.search_half_px = search_half_px
        self._templates: dict[tuple[float, float], np.ndarray] = {}

    def template(self, cal: CellCalibration, process: ProcessParams) -> np.ndarray:
        key = (cal.c1_um_per_px, process.a_inner_radius_mm)
        if key not in self._templates:
            r_in = process.a_inner_radius_mm * 1000.0 / cal.c1_um_per_px
            self._templates[key] = matching.ring_template(r_in, r_in + 60, int(2 * (r_in + 45)) | 1)
        return self._templates[key]

    def judge(self, image: np.ndarray, cal: CellCalibration, process: ProcessParams,
              origin: Origin = (0, 0), roi: Roi | None = None) -> Judgement:
        # A is matched over B: its inner rim may run all but coaxial with B's hole rim.
        found = matching.match(image, self.template(cal, process), roi=_shift(roi, origin), edge_model="occluding")
        centre = [found.center_px[0] + origin[0], found.center_px[1] + origin[1]]
        return Judgement(found.ok, "" if found.ok else "match_untrusted",
                         f"{found.reason or 'trusted'} (score {found.score:.3f}, psr {found.psr:.1f}, "
                         f"second peak {found.second_peak_ratio:.2f})", self.kind, {"center_px": centre},
                         {"score": found.score, "psr": found.psr, "second_peak_ratio": found.second_peak_ratio,
                          "match_reason": found.reason})

    def update(self) -> Status:
        frame: Frame = self.get(self.frame_key)
        template = self.template(self.ctx.calibration, self.ctx.process)
        roi = roi_around(self.get("b/center_px"), (template.shape[0] - 1) / 2 + self.search_half_px,
                         frame.image.shape)
        judgement = self.judge(frame.image, self.ctx.calibration, self.ctx.process, roi=roi)
        self._log(judgement)
        if not judgement.ok:
            self.keep_frame(frame, judgement.reason, roi)
            return self.fail(judgement.reason, judgement.message)
        self.set("a/center_px", tuple(judgement.result["center_px"]))
        self.keep_frame(frame, "used_by", roi)
        return Status.SUCCESS


class MeasureBAttitude(JudgingLeaf):
    """B's attitude (phi_x, phi_y) in deg from its edge contour in the front and side views."""

    kind = "edge"

    def __init__(self, name: str, max_rms_px: float = 1.0) -> None:
        super().__init__(name, reads=("front/frame", "side/frame"), writes=("b/attitude_deg",))
        self.max_rms_px = max_rms_px

    def judge(self, image: np.ndarray, cal: CellCalibration, process: ProcessParams,
              origin: Origin = (0, 0), roi: Roi | None = None) -> Judgement:
        """One view's edge: its angle (deg from u toward +v) and phi = 90 - angle (eqs 6-7)."""
        try:
            fit = edges.measure_edge_angle(image, roi=_shift(roi, origin))
        except PerceptionError as error:
            return Judgement(False, "edge_not_found", str(error), self.kind)
        ok = fit.rms_px <= self.max_rms_px
        return Judgement(ok, "" if ok else "edge_untrusted", f"rms {fit.rms_px:.2f} px", self.kind,
                         {"angle_deg": fit.angle_deg, "phi_deg": 90.0 - fit.angle_deg,
                          "offset_px": fit.offset_px + origin[1]},
                         {"rms_px": fit.rms_px, "n_points": fit.n_points})

    def update(self) -> Status:
        phis, quality = [], []
        judged = self.judge_views(("front/frame", "side/frame"))
        if judged is None:
            return Status.FAILURE
        for frame, judgement in judged:
            rows, cols = frame.image.shape
            edge_v = int(judgement.result["offset_px"])
            band = (0, max(0, edge_v - EDGE_BAND_PX), cols, min(rows, edge_v + EDGE_BAND_PX))
            self.keep_frame(frame, "used_by", band)
            phis.append(judgement.result["phi_deg"])
            quality.append(judgement.quality)
        self.set("b/attitude_deg", (phis[0], phis[1]))
        self.perception("edge", True, "", {"phi_deg": phis},
                        {"rms_px": [q["rms_px"] for q in quality], "n_points": [q["n_points"] for q in quality]})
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
