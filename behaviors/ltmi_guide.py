"""The LTMI guided by the top view (paper, section III.A and V): the paper profile's way to a point.

The paper calibrates the laser-to-camera offset once (eqs 1-2) and "guides" the LTMI with the top view, and
says the guiding is where most of its 53 s for A's attitude and its 35 s for P2' go; it does not say how.
In this cell the top view can never see the spot: both are rigid on W1, ~12.7 mm apart, and C1's field is
4.5 x 3.6 mm (devices.sim.laser_spot). So C1 cannot watch the spot onto the point. What a cell engineer can
do is register the spot, next to each point, against a feature whose place the top view has fixed: the
face's rim nearest the point, on the bearing from the part's centre through it (A's outer rim for P1..P3,
A's hole rim for P2', B's hole rim for B's floor point).

1. `MeasureGuideEdge` (top view): the point from the centre C1 measured (eqs 1-2), and the rim on its bearing
   in C1's frame of the part (taken where W1 was then), found to a subpixel: it must be there, whole. The
   rim is registered against where the drawing puts it about that centre (radii +-2 um as made), not where
   the image puts it: 1.5 mm out, the pixel equivalent's calibration error (0.3 % in the shipped
   calibration) would move it by ~5 um. The image's offset from the drawing is logged.
2. `RegisterSpot` (LTMI): W1 puts the spot (by the calibrated offset) SEARCH_HALF_RANGE_UM inside the rim
   and steps it across, one reading per step, until the sensor stops reading; the crossing is bisected.
   The sensor stops when 30 % of its spot is off the face, EDGE_INSET_UM inside the rim whatever lies
   beyond; the rest of the crossing's distance from the rim is the spot's misregistration along the bearing:
   what W1's long move (its crosstalk, ~1 um per mm over 12.7 mm; its backlash) and the offset's calibration
   put between the spot and where it was sent.
3. `MeasureGuidedPoint` (LTMI): the reading at the point, the misregistration taken out along the bearing.
   The point is recorded as the calibrated offset gives it (W1 plus the offset, as the open-loop leaf does),
   so a later read at the same place (the depth servo's) comes back to the very W1 position.

Every second of it is stage travel (with acceleration and settling), LTMI readings and ticks. The rim says
nothing along itself: the misregistration across the bearing stays (up to ~18 um on the paper world). P2'
(0.65 mm out) and A's hole rim lie inside the sucker's tube (0.9 mm): this cell's top view and LTMI do not
see the sucker (devices.sim.world), an opaque one would hide that rim and leave A's outer rim, 0.85 mm away.
The optimised profile does not guide (behaviors.stages_optimised: the calibrated offset, open loop).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import py_trees
from py_trees.common import Status
from py_trees.composites import Sequence
from py_trees.decorators import Retry

from behaviors.edge_search import NO_EDGE, NO_FACE, EdgeSearch, spot_edge_inset_um
from behaviors.geometry import ltmi_w1_target_mm, roi_around, top_px_to_world_mm, world_to_top_px
from behaviors.leaf import CellLeaf
from behaviors.ltmi import MeasureLtmiPoint, PointFn, poll_ltmi
from devices.protocols import DeviceError, Frame, LtmiReading
from perception.errors import PerceptionError
from perception.ray_edge import edge_along_ray

Behaviour = py_trees.behaviour.Behaviour

LTMI_SPOT_DIAMETER_UM = 30.0
"""The sensor's spot diameter, um (its datasheet; stated assumption, the paper world's LTMI has this spot)."""
LTMI_VALID_SHARE = 0.7
"""The sensor reports a height only while at least this share of its spot lies on one surface (its datasheet;
stated assumption, as the paper world's LTMI does): at an edge it stops reading before its centre gets there."""
EDGE_INSET_UM = spot_edge_inset_um(LTMI_SPOT_DIAMETER_UM, LTMI_VALID_SHARE)
"""How far inside an edge the spot's centre is when its reading stops, um (4.8 um: the chord cutting 30 % off
a 30 um disc). Whatever lies beyond (nothing, B's top far below, B's floor) does not move it: the reading
may be pulled off the face's height by the light from beyond first, but it is still a reading."""
SEARCH_HALF_RANGE_UM = 40.0
"""The raster starts this far inside the edge and gives up this far beyond it, um: about three times the
misregistration expected (W1's crosstalk over the 12.7 mm move, ~1 um per mm, ~13 um at most; the offset's
calibration ~2 um; A's and B's radii as made +-2 um)."""
RASTER_STEP_UM = 10.0
"""The coarse raster's step toward the edge, um: a third of the spot."""
EDGE_RESOLUTION_UM = 2.5
"""The crossing is bisected to this bracket, um (the registration is its middle: +-1.25 um)."""
TIE_MM = 0.001
"""Rims closer to a tie than this (mm) count as one: the outer one is taken (A's P1..P3, d = 1.0 mm)."""
IMAGE_WINDOW_UM = 60.0
"""The top view looks for the rim this far either side of the drawing's radius, um (the pixel equivalent's
error, A's tilt and its radius as made move it by a few um)."""
IMAGE_HALF_ARC_UM = 50.0
"""... averaging the image along +-this much of the rim, um (29 one-pixel sub-rays at 3.5 um/px)."""


@dataclass(frozen=True)
class GuideView:
    """Where the guiding finds what the top view saw of the part: blackboard keys of the part's centre
    (world x, y mm), of the top-view frame and of W1's position when it was grabbed; the radii (mm) of the
    face the point lies on, (inner, outer): its nearer edge is the one registered against."""

    centre_key: str
    frame_key: str
    view_key: str
    face_radii_mm: tuple[float, float]


class GuideAttempts:
    """Tries of one guided point since its last success (a retry probes elsewhere round the same circle)."""

    def __init__(self) -> None:
        self.count = 0

    def begin(self) -> int:
        """The attempt starting now (0 for the first), counted."""
        attempt = self.count
        self.count += 1
        return attempt

    def reset(self) -> None:
        """The point was measured: the next guiding starts again at the first attempt."""
        self.count = 0


def _unit(dx: float, dy: float) -> tuple[float, float]:
    norm = math.hypot(dx, dy)
    if not norm > 0.0:
        raise ValueError(f"Expected a point away from the part's centre, got an offset of ({dx!r}, {dy!r}) mm")
    return dx / norm, dy / norm


class MeasureGuideEdge(CellLeaf):
    """Step 1 of the guiding (answers at once): the point `point(leaf, attempt)`, the face's rim nearer to it
    on the bearing from the part's centre (the outer one on a tie), where the drawing puts that rim about
    the centre, and a check that the top view's frame shows the rim there.

    Writes `plan_key`: {"target_mm", "edge_mm" (world x, y mm), "into_face" (unit vector into the face at the
    rim), "edge" ("inner" or "outer"), "attempt"}. FAILURE `guide_edge_not_seen` (no rim within
    IMAGE_WINDOW_UM of the drawing's on that bearing: out of the frame, too faint, or not there).
    """

    def __init__(self, name: str, point: PointFn, attempts: GuideAttempts, plan_key: str, view: GuideView,
                 *, reads: tuple[str, ...] = ()) -> None:
        super().__init__(name, reads=(view.centre_key, view.frame_key, view.view_key, *reads), writes=(plan_key,))
        self.point, self.attempts, self.plan_key, self.view = point, attempts, plan_key, view
        self._attempt = 0

    def initialise(self) -> None:
        super().initialise()
        self._attempt = self.attempts.begin()

    def update(self) -> Status:
        cal, view = self.ctx.calibration, self.view
        frame: Frame = self.get(view.frame_key)
        w1, centre = self.get(view.view_key), self.get(view.centre_key)
        target = self.point(self, self._attempt)
        ux, uy = _unit(target[0] - centre[0], target[1] - centre[1])
        r_in, r_out = view.face_radii_mm
        r_point = math.hypot(target[0] - centre[0], target[1] - centre[1])
        outer = r_out - r_point <= r_point - r_in + TIE_MM
        radius_mm, sign = (r_out, -1.0) if outer else (r_in, 1.0)
        shape = frame.image.shape
        centre_px = world_to_top_px((centre[0], centre[1]), w1, shape, cal)
        px_per_um = 1.0 / cal.c1_um_per_px
        radius_px = radius_mm * 1000.0 * px_per_um
        window = (radius_px - IMAGE_WINDOW_UM * px_per_um, radius_px + IMAGE_WINDOW_UM * px_per_um)
        try:
            edge = edge_along_ray(frame.image, centre_px, math.atan2(uy, ux), window, int(sign),
                                  IMAGE_HALF_ARC_UM * px_per_um)
        except PerceptionError as error:
            self.perception("guide_edge", False, "guide_edge_not_seen", {"target_mm": list(target)}, {})
            self.keep_frame(frame, "guide_edge_not_seen", roi_around(centre_px, radius_px + 40, shape))
            return self.fail("guide_edge_not_seen", f"{'outer' if outer else 'inner'} edge at {radius_mm} mm: {error}")
        # The rim is registered against where the part's drawing puts it (+-2 um as made) about the centre the
        # top view measured, not where the image puts it: 1.5 mm out, the pixel equivalent's calibration
        # (a few 0.1 %) would move it by ~5 um. The image shows that the rim is there, whole, at this bearing.
        edge_mm = (centre[0] + ux * radius_mm, centre[1] + uy * radius_mm)
        seen_mm = top_px_to_world_mm(edge.point_px, w1, shape, cal)
        which = "outer" if outer else "inner"
        target_mm = (float(target[0]), float(target[1]))
        plan = {"target_mm": target_mm, "edge_mm": edge_mm, "into_face": (sign * ux, sign * uy), "edge": which,
                "attempt": self._attempt}
        seen_um = ((seen_mm[0] - edge_mm[0]) * ux + (seen_mm[1] - edge_mm[1]) * uy) * 1000.0
        self.perception("guide_edge", True, "", {"edge_px": list(edge.point_px), "edge_mm": list(edge_mm),
                                                 "seen_minus_drawn_um": seen_um, "target_mm": list(target_mm),
                                                 "edge": which},
                        {"snr": edge.snr, "strength": edge.strength, "sub_rays": edge.sub_rays})
        self.set(self.plan_key, plan)
        self.feedback_message = f"{which} edge at {edge_mm[0]:.4f}, {edge_mm[1]:.4f} mm"
        return Status.SUCCESS


class RegisterSpot(CellLeaf):
    """Step 2 of the guiding (runs until done): the LTMI's spot stepped across the edge of `plan_key` (W1
    moved by the calibrated offset), one reading per step (EdgeSearch), until the crossing is bracketed.

    Writes `registration_key`: the spot's misregistration along the plan's `into_face`, um (how much further
    into the face W1 must put the spot for it to land where it was sent). Each step is logged (the W1 move,
    the reading and where it was). A step is on the face while the sensor gives a height. FAILURE
    `ltmi_guide_no_face` (no reading at the first step, inside the rim: the spot is far off, or on a stain)
    or `ltmi_guide_no_edge` (the sensor never stopped reading within the raster's reach beyond the rim).
    """

    def __init__(self, name: str, plan_key: str, registration_key: str) -> None:
        super().__init__(name, reads=(plan_key,), writes=(registration_key,))
        self.plan_key, self.registration_key = plan_key, registration_key
        self._search = EdgeSearch(SEARCH_HALF_RANGE_UM, RASTER_STEP_UM, EDGE_RESOLUTION_UM)
        self._face_mm: float | None = None
        self._triggered = False
        self._plan: dict[str, Any] = {}

    def initialise(self) -> None:
        super().initialise()
        self._plan = self.get(self.plan_key)
        self._search = EdgeSearch(SEARCH_HALF_RANGE_UM, RASTER_STEP_UM, EDGE_RESOLUTION_UM)
        self._face_mm = None
        self._go(self._search.position_um)

    def update(self) -> Status:
        self._triggered, reading = poll_ltmi(self, self._triggered)
        if reading is None:
            return Status.RUNNING
        self._search.report(self._on_face(reading))
        if self._search.done:
            return self._finish()
        self._go(self._search.position_um)
        return Status.RUNNING

    def _go(self, into_um: float) -> None:
        edge, into = self._plan["edge_mm"], self._plan["into_face"]
        spot = (edge[0] + into[0] * into_um / 1000.0, edge[1] + into[1] * into_um / 1000.0)
        x, y = ltmi_w1_target_mm(spot, self.ctx.calibration)
        self.command("w1", "move_to", x=x, y=y, guide_into_face_um=into_um)
        self.ctx.devices.w1.move_to({"x": x, "y": y})
        self._triggered = False

    def _on_face(self, reading: LtmiReading) -> bool:
        """Whether the spot is still on the face: the sensor gave a height (logged with where it was read)."""
        height = reading.height_mm
        self.ctx.emit("/device", {"device": "ltmi", "command": "reading",
                                  "args": {"height_mm": height, "reason": reading.reason,
                                           "w1": self.ctx.devices.w1.position(),
                                           "guide_into_face_um": self._search.position_um}})
        if height is not None and (not isinstance(height, (int, float)) or not math.isfinite(height)):
            raise DeviceError("ltmi", "bad_reading", f"expected a finite height in mm or None, got {height!r}")
        if height is not None and self._face_mm is None:
            self._face_mm = float(height)
        return height is not None

    def _finish(self) -> Status:
        search = self._search
        on_um, off_um = search.bracket_um
        result = {"edge": self._plan["edge"], "on_um": on_um, "off_um": off_um, "readings": search.readings}
        if search.reason:
            reason = {NO_FACE: "ltmi_guide_no_face", NO_EDGE: "ltmi_guide_no_edge"}[search.reason]
            self.perception("ltmi_edge", False, reason, result, {})
            where = (f"{SEARCH_HALF_RANGE_UM:.0f} um inside" if search.reason == NO_FACE
                     else f"from {SEARCH_HALF_RANGE_UM:.0f} um inside to {SEARCH_HALF_RANGE_UM:.0f} um beyond")
            return self.fail(reason, f"the spot was {'off' if search.reason == NO_FACE else 'on'} the face {where} "
                                     f"the {self._plan['edge']} edge the top view saw ({search.readings} readings)")
        assert search.edge_um is not None
        registration_um = search.edge_um - EDGE_INSET_UM
        self.perception("ltmi_edge", True, "", {**result, "registration_um": registration_um},
                        {"face_height_mm": self._face_mm})
        self.set(self.registration_key, registration_um)
        self.feedback_message = f"spot {registration_um:+.1f} um off along the bearing ({search.readings} readings)"
        return Status.SUCCESS


class MeasureGuidedPoint(MeasureLtmiPoint):
    """Step 3 of the guiding: MeasureLtmiPoint at the plan's point moved into the face by the registration
    (so the spot lands on the point itself); a success ends the point's attempts."""

    def __init__(self, name: str, attempts: GuideAttempts, plan_key: str, registration_key: str, out_key: str,
                 *, samples: int = 1) -> None:
        def registered(leaf: CellLeaf, _attempt: int) -> tuple[float, float]:
            plan, shift_mm = leaf.get(plan_key), leaf.get(registration_key) / 1000.0
            target, into = plan["target_mm"], plan["into_face"]
            return target[0] + into[0] * shift_mm, target[1] + into[1] * shift_mm

        super().__init__(name, registered, out_key, reads=(plan_key, registration_key), samples=samples)
        self.attempts = attempts

    def update(self) -> Status:
        status = super().update()
        if status == Status.SUCCESS:
            self.attempts.reset()
        return status


def guided_ltmi_point(name: str, point: PointFn, out_key: str, reads: tuple[str, ...], retries: int,
                      samples: int, view: GuideView) -> Behaviour:
    """The LTMI guided by the top view to `point` (the paper profile's), writing (x, y, z) mm to `out_key`.

    A failure of any step (the edge unseen, the spot not registered, no reading at the point) retries the
    whole guiding, with `point` given the next attempt (it probes further round its circle), `retries`
    times in all.
    """
    attempts = GuideAttempts()
    plan_key, registration_key = f"guide/{out_key}", f"guide/{out_key}/registration_um"
    return Retry(f"Retry[{name}]", Sequence(f"Guide[{name}]", memory=True, children=[
        MeasureGuideEdge(f"FindEdge[{name}]", point, attempts, plan_key, view, reads=reads),
        RegisterSpot(f"RegisterSpot[{name}]", plan_key, registration_key),
        MeasureGuidedPoint(name, attempts, plan_key, registration_key, out_key, samples=samples),
    ]), retries)

