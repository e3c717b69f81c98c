"""Subpixel edge candidates along rays cast from a centre: the measuring step of circle fitting.

Distances in px; image coordinates (u, v) = (column, row) with (0, 0) the centre of the top-left pixel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.ndimage import gaussian_filter1d

from perception.errors import PerceptionError
from perception.subpixel import gaussian_offset

# Radial sampling step along a ray, px: two samples per pixel keep the bilinear profile smooth.
RAY_STEP_PX = 0.5
# Scale of the derivative-of-Gaussian along the ray, px. It sets the noise averaging of each edge point
# and how close two edges may come before they merge (about 2.5 sigma of blur plus this).
DERIVATIVE_SIGMA_PX = 1.0
# Sub-rays are spaced about this far apart at the edge and averaged in groups into one ray, so that every
# pixel along the circumference contributes (a single 1-px ray would waste most of them).
SUB_RAY_SPACING_PX = 1.0
MAX_SUB_RAYS = 4096
# A peak must reach this share of its ray's strongest peak to stay a candidate.
MIN_RELATIVE_PEAK = 0.3
# ... and stand this many derivative-noise sigmas above zero.
MIN_PEAK_SNR = 5.0
MAX_CANDIDATES_PER_RAY = 3


@dataclass(frozen=True)
class RayEdges:
    """Edge candidates along ``n_rays`` rays: ``points_px`` (m, 2), the ray index of each (sorted),
    its derivative strength (grey levels per px, along the chosen polarity) and the ray angles (rad);
    ``derivative`` (n_rays, k) is the signed radial derivative along each ray at ``radii_px`` (k,),
    multiplied by the polarity (edges of interest are positive peaks)."""

    points_px: np.ndarray
    ray: np.ndarray
    strength: np.ndarray
    angles_rad: np.ndarray
    derivative: np.ndarray
    radii_px: np.ndarray
    n_rays: int
    n_valid_rays: int
    polarity: int = 1


def edge_width_px(edges: RayEdges, rays: np.ndarray, radius_px: float) -> float | None:
    """The sigma (px) of the mean derivative peak of ``rays`` at ``radius_px``, from its bright flank.

    The rays' edges sit at nearly one radius once a circle is fitted, so their mean derivative is a
    clean peak (single-ray estimates near the top are biased low by noise). Only the flank toward the
    edge's bright side is used, down to half height: that side is the measured part's own surface
    (A's ring, B's floor), while the dark side may hold the next part's edge (B's hole rim under A's
    hole, blurred and merged), which would widen the peak and with it the matched filter.
    Returns None when the peak is unclear.
    """
    if rays.size < 5:
        return None
    mean = edges.derivative[np.unique(rays)].mean(axis=0)
    k = int(np.argmin(np.abs(edges.radii_px - radius_px)))
    top = mean[k]
    if not top > 0:
        return None
    step = 1 if edges.polarity > 0 else -1  # toward the bright side
    end = k
    while 0 <= end + step < mean.size and mean[end + step] > 0.5 * top:
        end += step
    idx = np.arange(k, end + step, step) if end != k else np.array([k])
    if idx.size < 3:
        return None
    x2 = (edges.radii_px[idx] - radius_px) ** 2
    # log g = c - x^2 / (2 s^2): a straight line in x^2.
    slope = np.polyfit(x2, np.log(mean[idx]), 1)[0]
    return float(np.sqrt(-0.5 / slope)) if slope < 0 else None


def ray_profiles(
    img: np.ndarray,
    center: tuple[float, float],
    radii: np.ndarray,
    n_rays: int,
    r_edge_px: float,
    max_per_ray: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Ray-averaged intensity profiles (n_rays, len(radii)) and the rays' angles (rad); a ray leaving the
    image is all NaN. Each ray averages sub-rays about `SUB_RAY_SPACING_PX` apart at ``r_edge_px`` (at
    most ``max_per_ray`` of them)."""
    if radii.size == 0 or n_rays < 1:
        return np.full((max(n_rays, 0), radii.size), np.nan, np.float32), np.zeros(max(n_rays, 0))
    per_ray = max(1, min(MAX_SUB_RAYS, math.ceil(2.0 * math.pi * r_edge_px / SUB_RAY_SPACING_PX)) // n_rays)
    if max_per_ray is not None:
        per_ray = max(1, min(per_ray, max_per_ray))
    n_sub = per_ray * n_rays
    theta = (np.arange(n_sub) + 0.5) * (2.0 * math.pi / n_sub)
    map_u = (center[0] + np.cos(theta)[:, None] * radii[None, :]).astype(np.float32)
    map_v = (center[1] + np.sin(theta)[:, None] * radii[None, :]).astype(np.float32)
    h, w = img.shape
    inside = (map_u >= 0) & (map_u <= w - 1) & (map_v >= 0) & (map_v <= h - 1)
    prof = cv2.remap(img, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    prof = np.where(inside, prof, np.nan)
    prof = prof.reshape(n_rays, per_ray, len(radii)).mean(axis=1)
    angles = theta.reshape(n_rays, per_ray).mean(axis=1)
    return prof, angles


def ray_edge_candidates(
    img: np.ndarray,
    center: tuple[float, float],
    r_lo_px: float,
    r_hi_px: float,
    n_rays: int,
    polarity: int,
    derivative_sigma_px: float = DERIVATIVE_SIGMA_PX,
) -> RayEdges:
    """Subpixel edge candidates at radii r_lo_px..r_hi_px from ``center`` along ``n_rays`` rays.

    ``img`` is float32. ``polarity`` +1 keeps edges that get brighter outward (dark inside), -1 the
    opposite, 0 picks whichever is stronger over all rays. Each candidate is a local maximum of the
    derivative of the ray profile, located by Gaussian interpolation. Raises PerceptionError
    "radius_out_of_range" for an empty radius window (r_hi_px < r_lo_px, e.g. a pass whose previous
    circle came out far off the expected radius).
    """
    if not r_lo_px <= r_hi_px:
        raise PerceptionError("radius_out_of_range",
                              f"empty radius window {r_lo_px:.1f}-{r_hi_px:.1f} px (a previous fit went astray)")
    pad = 4.0 * derivative_sigma_px + 1.0
    lo = max(r_lo_px - pad, 0.5)
    radii = np.arange(lo, r_hi_px + pad + RAY_STEP_PX / 2, RAY_STEP_PX)
    prof, angles = ray_profiles(img, center, radii, n_rays, 0.5 * (r_lo_px + r_hi_px))
    valid = ~np.isnan(prof).any(axis=1)
    if not valid.any():
        return RayEdges(np.zeros((0, 2)), np.zeros(0, int), np.zeros(0), angles, prof, radii, n_rays, 0)
    g = (
        gaussian_filter1d(np.nan_to_num(prof), sigma=derivative_sigma_px / RAY_STEP_PX, order=1, axis=1, mode="nearest")
        / RAY_STEP_PX
    )
    in_window = (radii >= r_lo_px) & (radii <= r_hi_px)
    if polarity == 0:
        gw = g[valid][:, in_window]
        polarity = 1 if gw.max(axis=1).sum() >= (-gw).max(axis=1).sum() else -1
    hs = polarity * g
    hs[~valid] = 0.0
    # Noise of the derivative: its spread across rays at a fixed radius. Rays agree on the edge radius
    # (to the centre's error), so unlike the spread along a ray this is not inflated by the edge itself.
    gv = g[valid][:, ::4]  # every 4th radius (2 px apart) is plenty for a robust spread, and 4x cheaper
    noise = 1.4826 * float(np.median(np.abs(gv - np.median(gv, axis=0)))) + 1e-6
    core = hs[:, 1:-1]
    is_peak = (core > hs[:, :-2]) & (core >= hs[:, 2:]) & in_window[1:-1][None, :]
    ray_max = np.where(is_peak, core, 0.0).max(axis=1, keepdims=True)
    is_peak &= (core >= MIN_RELATIVE_PEAK * ray_max) & (core >= MIN_PEAK_SNR * noise)
    rows, cols = np.nonzero(is_peak)
    if rows.size == 0:
        return RayEdges(np.zeros((0, 2)), np.zeros(0, int), np.zeros(0), angles, hs, radii, n_rays, 0, polarity)
    cols = cols + 1
    strength = hs[rows, cols]
    # Keep the strongest few per ray: sort by ray, then by strength descending.
    order = np.lexsort((-strength, rows))
    rows, cols, strength = rows[order], cols[order], strength[order]
    first = np.r_[0, np.flatnonzero(np.diff(rows)) + 1]
    rank = np.arange(rows.size) - np.repeat(first, np.diff(np.r_[first, rows.size]))
    keep = rank < MAX_CANDIDATES_PER_RAY
    rows, cols, strength = rows[keep], cols[keep], strength[keep]
    off = gaussian_offset(hs[rows, cols - 1], hs[rows, cols], hs[rows, cols + 1])
    r = radii[cols] + off * RAY_STEP_PX
    th = angles[rows]
    pts = np.column_stack([center[0] + r * np.cos(th), center[1] + r * np.sin(th)])
    return RayEdges(pts, rows, strength, angles, hs, radii, n_rays, int(valid.sum()), polarity)
