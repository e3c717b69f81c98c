"""A's thickness measured in the front (C2) and side (C3) views while A hovers over B.

The controller's depth target puts A's lower surface `process.a_thickness_mm` below the upper surface the
LTMI reads, so an error in A's thickness goes straight into the glue gap. A is a 30 um slice lapped to
+-2 um: it is measured, not assumed. The only contact-free view of A's lower surface is from the side: A's
silhouette in the back-lit front and side views is a thin band above B's (perception.slab). Those lenses focus
on B's edge for B's attitude, some 4 mm from A in depth, where A's 12 px band is blurred past measuring: the
focus stages W2 and W3 (CellDevices.extras["w2"], ["w3"]; devices.sim.side_focus) first bring the focal planes
to A's centre, as the paper moves the side views "independently for auto focus".

`measure_a_thickness(process)` is the subtree: refocus, grab both views (frames averaged), measure.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import py_trees
from py_trees.common import ParallelPolicy, Status
from py_trees.composites import Parallel, Sequence

from behaviors.imaging import GrabFrame
from behaviors.leaf import CellLeaf
from behaviors.measure import Judgement, JudgingLeaf, Origin, _shift
from behaviors.params import ProcessParams
from devices.protocols import Frame, Stage
from perception.calibration import CellCalibration
from perception.errors import PerceptionError
from perception.slab import measure_slab

Behaviour = py_trees.behaviour.Behaviour

FOCUS_STAGES: dict[str, tuple[str, str, int]] = {"c2": ("w2", "y", 1), "c3": ("w3", "x", 0)}
"""Per side view: its focus stage in CellDevices.extras, the stage's axis, and the camera axis along its
optic axis (the focal plane's depth is that component of R_cX_W1 @ (p - the views' centre))."""

THICKNESS_FRAMES = 4
"""Exposures averaged per view: the edges' noise halves (0.13 to 0.07 px per column), for 0.15 s more."""
SIGMA_FLOOR_UM = 0.05
"""Least standard error granted to one view's thickness when the two are weighted: no view is trusted to
better than its edges' unmodelled roughness."""
RADIUS_TOLERANCE_UM = 3.0
"""How far A's true outer radius may be from its nominal one, as the fit's prior: the machining tolerance of
such a part (+-2 um), with margin. The band's ends, where the frame shows them, pin it far better."""
BAND_MARGIN_PX = 60
"""Rows kept above and below A's band when its frame is logged for `cell reperceive`."""


class FocusSideViewsOnA(CellLeaf):
    """Move the focal planes of the front and side views to A's centre, expected at world x-y `centre_key`.

    The focus stages' axes read the focal plane's depth from the views' centre (the preparation's nominal
    B, the operator's setting of the views) along each camera's optic axis, mm. A cell without the stages
    (no extras "w2", "w3") keeps its lenses where they are: the measurement then judges the blur it sees.
    FAILURE `stage_timeout` when a stage is still travelling after `timeout_s`.
    """

    def __init__(self, name: str, centre_key: str = "b/center_mm", timeout_s: float = 30.0) -> None:
        super().__init__(name, reads=(centre_key,))
        self.centre_key, self.timeout_s = centre_key, timeout_s
        self._moving: list[Stage] = []
        self._deadline_s = 0.0

    def _stage(self, name: str) -> Stage | None:
        stage = self.ctx.devices.extras.get(name)
        return stage if isinstance(stage, Stage) else None

    def targets_mm(self, centre_xy_mm: tuple[float, float]) -> dict[str, float]:
        """The focal-plane depth (mm) each view's stage is sent to for A centred at `centre_xy_mm`."""
        prep, cal = self.ctx.preparation, self.ctx.calibration
        offset = np.array([centre_xy_mm[0] - prep.b_center_xy_mm[0], centre_xy_mm[1] - prep.b_center_xy_mm[1], 0.0])
        rotations = {"c2": cal.R_c2_w1, "c3": cal.R_c3_w1}
        return {view: float((rotations[view] @ offset)[axis]) for view, (_, _, axis) in FOCUS_STAGES.items()}

    def initialise(self) -> None:
        super().initialise()
        centre = self.get(self.centre_key)
        self._moving = []
        missing = []
        for view, depth in self.targets_mm((float(centre[0]), float(centre[1]))).items():
            name, axis, _ = FOCUS_STAGES[view]
            stage = self._stage(name)
            if stage is None:
                missing.append(name)
                continue
            self.command(name, "move_to", **{axis: depth})
            stage.move_to({axis: depth})
            self._moving.append(stage)
        self._deadline_s = self.ctx.now_s() + self.timeout_s
        self.feedback_message = (f"focusing {', '.join(s.name for s in self._moving) or 'nothing'} on A"
                                 + (f"; no focus stage {', '.join(missing)}: lenses left where they are"
                                    if missing else ""))

    def update(self) -> Status:
        if not any(stage.is_moving() for stage in self._moving):
            return Status.SUCCESS
        if self.ctx.now_s() > self._deadline_s:
            for stage in self._moving:
                stage.stop()
            return self.fail("stage_timeout", f"focus stages still moving after {self.timeout_s:.0f} s")
        return Status.RUNNING

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID and self.status == Status.RUNNING:
            for stage in self._moving:
                if stage.is_moving():
                    stage.stop()


class MeasureAThickness(JudgingLeaf):
    """A's thickness (mm) from its band in the front and side views, written to `a/thickness_mm`.

    Each view gives the thickness in its pixels (perception.slab), converted with the calibrated pixel size
    (CellCalibration.c2_um_per_px, c3_um_per_px); the two are weighted by their standard errors. FAILURE
    `a_not_seen` when a view shows no band of A on its sucker; `thickness_untrusted` when a view's edges are
    blurred or ragged, the views disagree, the combined standard error exceeds `max_sigma_um`, or the result
    is more than `max_deviation_um` from the nominal thickness.
    """

    kind = "slab"

    def __init__(self, name: str, front_key: str = "front/frame", side_key: str = "side/frame", *,
                 max_sigma_um: float = 0.3, max_blur_px: float = 3.0, max_rms_px: float = 0.5,
                 max_deviation_um: float = 10.0, agreement_sigmas: float = 4.0) -> None:
        super().__init__(name, reads=(front_key, side_key), writes=("a/thickness_mm",))
        self.keys = (front_key, side_key)
        self.max_sigma_um, self.max_blur_px, self.max_rms_px = max_sigma_um, max_blur_px, max_rms_px
        self.max_deviation_um, self.agreement_sigmas = max_deviation_um, agreement_sigmas

    def judge(self, image: np.ndarray, cal: CellCalibration, process: ProcessParams,
              origin: Origin = (0, 0), roi: tuple[int, int, int, int] | None = None) -> Judgement:
        """One view's band: its thickness and standard error in px, and the decision on its edges' quality.

        A's nominal radius is put in px with the mean of the two side views' pixel sizes (a prior held to
        RADIUS_TOLERANCE_UM: their 0.01 % difference is far inside it)."""
        um_per_px = 0.5 * (cal.c2_um_per_px + cal.c3_um_per_px)
        try:
            fit = measure_slab(image, process.a_outer_radius_mm * 1000.0 / um_per_px,
                               radius_tolerance_px=RADIUS_TOLERANCE_UM / um_per_px, roi=_shift(roi, origin))
        except PerceptionError as error:
            return Judgement(False, "a_not_seen", str(error), self.kind)
        problems = []
        if fit.edge_sigma_px > self.max_blur_px:
            problems.append(f"edges blurred (sigma {fit.edge_sigma_px:.1f} px > {self.max_blur_px:g}): A out of focus")
        if fit.rms_px > self.max_rms_px:
            problems.append(f"edges ragged (rms {fit.rms_px:.2f} px > {self.max_rms_px:g})")
        if not math.isfinite(fit.thickness_sigma_px):
            problems.append("the fit does not determine the thickness")
        ok = not problems
        message = "; ".join(problems) or (f"{fit.thickness_px:.2f} +- {fit.thickness_sigma_px:.2f} px over "
                                          f"{fit.columns} columns, {fit.ends} end(s) seen")
        return Judgement(ok, "" if ok else "thickness_untrusted", message, self.kind,
                         {"thickness_px": fit.thickness_px, "thickness_sigma_px": fit.thickness_sigma_px,
                          "tilt_rad": fit.tilt_rad, "slope": fit.slope, "centre_u_px": fit.centre_u_px + origin[0],
                          "radius_px": fit.radius_px, "top_v_px": fit.top_v_px + origin[1]},
                         {"columns": fit.columns, "columns_found": fit.columns_found,
                          "columns_left": fit.columns_left, "columns_right": fit.columns_right,
                          "rms_px": fit.rms_px, "edge_sigma_px": fit.edge_sigma_px, "ends": fit.ends})

    def _um_per_px(self, camera: str) -> float:
        cal = self.ctx.calibration
        return cal.c2_um_per_px if camera == "c2" else cal.c3_um_per_px

    def _band_roi(self, frame: Frame, judgement: Judgement) -> tuple[int, int, int, int]:
        rows, cols = frame.image.shape
        top = int(judgement.result["top_v_px"])
        return (0, max(0, top - BAND_MARGIN_PX), cols, min(rows, top + BAND_MARGIN_PX))

    def combine(self, views: list[tuple[float, float]]) -> tuple[float, float, str]:
        """(thickness um, standard error um, problem or "") of the views' (thickness um, standard error um)."""
        values = np.array([t for t, _ in views])
        sigmas = np.maximum(np.array([s for _, s in views]), SIGMA_FLOOR_UM)
        weights = 1.0 / sigmas**2
        mean = float(np.sum(weights * values) / np.sum(weights))
        sigma = float(1.0 / math.sqrt(float(np.sum(weights))))
        nominal_um = self.ctx.process.a_thickness_mm * 1000.0
        if len(views) == 2 and abs(values[0] - values[1]) > self.agreement_sigmas * math.hypot(*sigmas):
            return mean, sigma, (f"the views disagree: {values[0]:.2f} and {values[1]:.2f} um "
                                 f"(+- {sigmas[0]:.2f}, {sigmas[1]:.2f})")
        if sigma > self.max_sigma_um:
            return mean, sigma, f"standard error {sigma:.2f} um > {self.max_sigma_um:g} um"
        if abs(mean - nominal_um) > self.max_deviation_um:
            return mean, sigma, (f"{mean:.2f} um is more than {self.max_deviation_um:g} um from the nominal "
                                 f"{nominal_um:g} um")
        return mean, sigma, ""

    def update(self) -> Status:
        views: list[tuple[float, float]] = []
        per_view: dict[str, Any] = {}
        judged = self.judge_views(tuple(self.keys))
        if judged is None:
            return Status.FAILURE
        for frame, judgement in judged:
            scale = self._um_per_px(frame.camera)
            views.append((judgement.result["thickness_px"] * scale, judgement.result["thickness_sigma_px"] * scale))
            per_view[frame.camera] = {**judgement.result, **judgement.quality, "thickness_um": views[-1][0],
                                      "thickness_sigma_um": views[-1][1]}
            self.keep_frame(frame, "used_by", self._band_roi(frame, judgement))
        thickness_um, sigma_um, problem = self.combine(views)
        result = {"thickness_um": thickness_um, "views": per_view}
        quality = {"sigma_um": sigma_um}
        if problem:
            self.perception(self.kind, False, "thickness_untrusted", result, quality)
            return self.fail("thickness_untrusted", problem)
        self.set("a/thickness_mm", thickness_um / 1000.0)
        self.perception(self.kind, True, "", result, quality)
        self.feedback_message = f"A is {thickness_um:.2f} +- {sigma_um:.2f} um thick"
        return Status.SUCCESS


def measure_a_thickness(process: ProcessParams, centre_key: str = "b/center_mm", focus: bool = True) -> Behaviour:
    """A's thickness while it hovers over B: the front and side views refocused on A (W2, W3; A's centre
    expected at world x-y `centre_key`, where the coarse alignment brought it; `focus` False when a leaf
    before has done so), THICKNESS_FRAMES exposures of each averaged, measured and combined into
    `a/thickness_mm` (mm). `process` gives A's nominal size."""
    del process  # the leaves read it from their context at run time, as `cell reperceive` gives it them
    return Sequence("ThicknessOfA", memory=True, children=[
        *([FocusSideViewsOnA("FocusSideViewsOnA", centre_key)] if focus else []),
        Parallel("GrabFrontSideOfA", policy=ParallelPolicy.SuccessOnAll(), children=[
            GrabFrame("GrabFrontOfA", "c2", "front/frame", average_frames=THICKNESS_FRAMES),
            GrabFrame("GrabSideOfA", "c3", "side/frame", average_frames=THICKNESS_FRAMES)]),
        MeasureAThickness("MeasureAThickness"),
    ])
