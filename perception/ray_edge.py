"""One edge along one ray from a centre, located to a subpixel: where a part's rim crosses a given bearing.

Used to record, in the top view, where the face's edge lies next to a point the LTMI is to be guided to
(behaviors.ltmi_guide). Distances in px; image coordinates (u, v) = (column, row) with (0, 0) the centre of
the top-left pixel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.ndimage import gaussian_filter1d

from perception.errors import PerceptionError
from perception.radial_edges import DERIVATIVE_SIGMA_PX, RAY_STEP_PX
from perception.subpixel import gaussian_offset

MIN_EDGE_SNR = 8.0
"""The edge's derivative peak must stand this many noise sigmas (of the strip's mean derivative) above 0."""


@dataclass(frozen=True)
class RayEdge:
    """The edge found along one bearing.

    Attributes:
        radius_px: its distance from the centre along the bearing, px.
        point_px: (u, v) of the edge on the bearing, px.
        strength: the mean derivative at the edge along the chosen polarity, grey levels per px.
        snr: that strength over the noise of the strip's mean derivative.
        sub_rays: how many sub-rays (of the strip across the bearing) were averaged.
    """

    radius_px: float
    point_px: tuple[float, float]
    strength: float
    snr: float
    sub_rays: int


def edge_along_ray(image: np.ndarray, centre_px: tuple[float, float], bearing_rad: float,
                   radius_window_px: tuple[float, float], polarity: int, half_arc_px: float) -> RayEdge:
    """The strongest edge of `polarity` at radii within `radius_window_px` (lo, hi) along `bearing_rad`.

    `polarity` +1: the image gets brighter going out from the centre (a dark hole inside a bright face),
    -1: darker (a bright face ending on a dark background). The profile is the mean of sub-rays fanned
    over +-`half_arc_px` of arc at the window's middle radius, 1 px apart (rays, not parallel lines, so
    that a circle's edge lies at one radius on all of them). Its derivative of a Gaussian peaks at the
    edge, located by Gaussian interpolation.

    Raises PerceptionError "ray_outside_image" (a sub-ray leaves the image within the window),
    "radius_out_of_range" (an empty window), or "edge_not_found" (no peak stands MIN_EDGE_SNR above the
    noise in the window).
    """
    r_lo, r_hi = radius_window_px
    if not 0.0 < r_lo < r_hi:
        raise PerceptionError("radius_out_of_range", f"expected 0 < lo < hi px, got {radius_window_px!r}")
    if polarity not in (-1, 1):
        raise ValueError(f"Expected polarity +1 or -1, got {polarity!r}")
    pad = 4.0 * DERIVATIVE_SIGMA_PX + 1.0
    radii = np.arange(max(r_lo - pad, 0.5), r_hi + pad + RAY_STEP_PX / 2, RAY_STEP_PX)
    r_mid = 0.5 * (r_lo + r_hi)
    n_half = max(0, math.floor(half_arc_px))
    offsets = np.arange(-n_half, n_half + 1, dtype=float) / r_mid
    theta = bearing_rad + offsets
    map_u = (centre_px[0] + np.cos(theta)[:, None] * radii[None, :]).astype(np.float32)
    map_v = (centre_px[1] + np.sin(theta)[:, None] * radii[None, :]).astype(np.float32)
    rows, cols = image.shape
    if map_u.min() < 0 or map_u.max() > cols - 1 or map_v.min() < 0 or map_v.max() > rows - 1:
        raise PerceptionError("ray_outside_image", f"the bearing {math.degrees(bearing_rad):.1f} deg leaves the "
                                                   f"image between radii {r_lo:.0f} and {r_hi:.0f} px")
    profiles = cv2.remap(image.astype(np.float32), map_u, map_v, cv2.INTER_LINEAR)
    derivative = polarity * gaussian_filter1d(profiles, sigma=DERIVATIVE_SIGMA_PX / RAY_STEP_PX, order=1, axis=1,
                                              mode="nearest") / RAY_STEP_PX
    mean = derivative.mean(axis=0)
    # The noise of the mean: the sub-rays' spread at each radius (they cross the edge at one radius, so the
    # edge itself does not widen it), robust, over sqrt(n).
    spread = 1.4826 * np.median(np.abs(derivative - np.median(derivative, axis=0)), axis=0)
    noise = float(np.median(spread)) / math.sqrt(len(theta)) + 1e-6
    inside = np.flatnonzero((radii >= r_lo) & (radii <= r_hi))
    k = int(inside[np.argmax(mean[inside])])
    peak = float(mean[k])
    if peak < MIN_EDGE_SNR * noise or k == 0 or k == len(radii) - 1:
        raise PerceptionError("edge_not_found", f"no edge of polarity {polarity:+d} between radii {r_lo:.0f} and "
                                                f"{r_hi:.0f} px (best {peak:.2f} levels/px, noise {noise:.2f})")
    radius = float(radii[k] + gaussian_offset(mean[k - 1], mean[k], mean[k + 1]) * RAY_STEP_PX)
    point = (centre_px[0] + radius * math.cos(bearing_rad), centre_px[1] + radius * math.sin(bearing_rad))
    return RayEdge(radius, point, peak, peak / noise, len(theta))
