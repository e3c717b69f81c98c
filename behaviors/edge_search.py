"""Where a probe leaves a face: a raster from inside the face toward its edge, then bisection of the crossing.

Pure decision logic (no devices): the LTMI guiding leaf (behaviors.ltmi_guide) reads at `position_um`, tells
`report` whether that reading was on the face, and moves on to the next position until `done`. Positions are
signed distances (um) into the face from where the edge is expected: positive inside the face, negative
beyond the edge.
"""

from __future__ import annotations

import math


def spot_edge_inset_um(diameter_um: float, valid_share: float) -> float:
    """How far inside a straight edge (um) a round spot's centre is when the share of the spot still on the
    face falls to `valid_share` (0.5..1): the distance of the chord that cuts off 1 - valid_share of the
    disc. A sensor that reads only while that share of its spot is on one surface stops reading there."""
    if not 0.5 <= valid_share < 1.0 or not diameter_um > 0:
        raise ValueError(f"Expected a share in [0.5, 1) and a positive diameter, got {valid_share!r}, {diameter_um!r}")
    off = 1.0 - valid_share

    def cut_off(h: float) -> float:  # share of the unit disc beyond a chord at distance h from its centre
        return (math.acos(h) - h * math.sqrt(1.0 - h * h)) / math.pi

    lo, hi = 0.0, 1.0  # cut_off falls from 0.5 at h = 0 to 0 at h = 1
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if cut_off(mid) > off else (lo, mid)
    return 0.5 * (lo + hi) * diameter_um / 2.0


NO_FACE = "no_face"
"""The first reading, `half_range_um` inside the expected edge, was not on the face."""

NO_EDGE = "no_edge"
"""The readings stayed on the face down to `half_range_um` beyond the expected edge."""


class EdgeSearch:
    """A coarse raster from +`half_range_um` down in steps of `step_um` until the first reading off the face,
    then bisection of the last (on, off) bracket until it is at most `resolution_um` wide.

    Attributes:
        position_um: where to read next (valid while not `done`).
        done: True once the edge is bracketed finely enough or the search has failed.
        reason: "" while searching or when found; NO_FACE or NO_EDGE when it failed.
        edge_um: the bracket's middle once found (the last on and first off readings' midpoint), else None.
        readings: how many readings were reported.
    """

    def __init__(self, half_range_um: float, step_um: float, resolution_um: float) -> None:
        if not (half_range_um > 0 and step_um > 0 and resolution_um > 0) or not all(
                math.isfinite(v) for v in (half_range_um, step_um, resolution_um)):
            raise ValueError(f"Expected positive finite search figures (um), got half range {half_range_um!r}, "
                             f"step {step_um!r}, resolution {resolution_um!r}")
        self.half_range_um, self.step_um, self.resolution_um = half_range_um, step_um, resolution_um
        self.position_um = half_range_um
        self.done = False
        self.reason = ""
        self.edge_um: float | None = None
        self.readings = 0
        self._on_um: float | None = None
        self._off_um: float | None = None

    @property
    def bracket_um(self) -> tuple[float | None, float | None]:
        """(last position read on the face, first position read off it), um; None where not yet read."""
        return self._on_um, self._off_um

    def report(self, on_face: bool) -> None:
        """The reading at `position_um` was (or was not) on the face: choose the next position."""
        if self.done:
            raise RuntimeError("EdgeSearch.report() after the search is done")
        self.readings += 1
        if self._on_um is None and self._off_um is None and not on_face:
            self._finish(NO_FACE)
            return
        if on_face:
            self._on_um = self.position_um
        else:
            self._off_um = self.position_um
        if self._off_um is None:  # still coarse: step toward (and past) the expected edge
            self.position_um -= self.step_um
            if self.position_um < -self.half_range_um - 1e-9:
                self._finish(NO_EDGE)
            return
        assert self._on_um is not None
        if self._on_um - self._off_um <= self.resolution_um + 1e-9:
            self.edge_um = 0.5 * (self._on_um + self._off_um)
            self._finish("")
            return
        self.position_um = 0.5 * (self._on_um + self._off_um)

    def _finish(self, reason: str) -> None:
        self.done, self.reason = True, reason
