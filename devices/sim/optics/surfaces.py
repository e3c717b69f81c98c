"""Maps of a scene's surfaces on the supersampled grid: area coverage of circles and half-planes, a rough
surface's reflectance texture, and stains.

Coordinates: (u, v) = (column, row) in camera px, (0, 0) the centre of the top-left pixel (as perception
measures). Subpx k of pixel i along an axis has its centre at i - 0.5 + (k + 0.5) / s for s subpx per px.
Coverage is each subpx's area share inside the shape, to first order in its signed distance to the
boundary (exact for a straight boundary through the subpx, within 1e-3 of the area for the parts' radii).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from scipy.ndimage import gaussian_filter


def subpx_axis(n_px: int, supersample: int) -> np.ndarray:
    """Centres of the subpx along one axis of ``n_px`` pixels, in px (float32)."""
    k = np.arange(n_px * supersample, dtype=np.float64)
    return ((k + 0.5) / supersample - 0.5).astype(np.float32)


def radius_map(shape_px: tuple[int, int], supersample: int, center_px: tuple[float, float]) -> np.ndarray:
    """Distance (px) of every subpx centre from ``center_px`` = (u, v): float32 (rows * s, cols * s)."""
    u = subpx_axis(shape_px[1], supersample) - np.float32(center_px[0])
    v = subpx_axis(shape_px[0], supersample) - np.float32(center_px[1])
    return np.sqrt(u[None, :] ** 2 + v[:, None] ** 2)


def inside_circle(r_px: np.ndarray, radius_px: float, supersample: int) -> np.ndarray:
    """Area share (0..1, float32) of each subpx inside the circle of ``radius_px`` about the centre of
    ``r_px`` (a `radius_map`)."""
    # Signed distance in subpx: +0.5 subpx inside the boundary is fully covered.
    return np.clip((np.float32(radius_px) - r_px) * np.float32(supersample) + np.float32(0.5), 0.0, 1.0)


def annulus(r_px: np.ndarray, inner_px: float, outer_px: float, supersample: int) -> np.ndarray:
    """Area share of each subpx inside the ring inner_px < r < outer_px."""
    return inside_circle(r_px, outer_px, supersample) - inside_circle(r_px, inner_px, supersample)


def below_line(shape_px: tuple[int, int], supersample: int, angle_deg: float, v_at_center_px: float) -> np.ndarray:
    """Area share of each subpx below (larger v than) the straight line through (u_c, v_at_center_px) at
    ``angle_deg`` from the u axis (positive toward +v), u_c = (cols - 1) / 2 the centre column."""
    t = math.radians(angle_deg)
    u = subpx_axis(shape_px[1], supersample) - np.float32((shape_px[1] - 1) / 2.0)
    v = subpx_axis(shape_px[0], supersample) - np.float32(v_at_center_px)
    # Signed distance to the line (normal (-sin t, cos t)), subpx.
    d = (v[:, None] * np.float32(math.cos(t)) - u[None, :] * np.float32(math.sin(t))) * np.float32(supersample)
    return np.clip(d + np.float32(0.5), 0.0, 1.0)


def texture(shape_px: tuple[int, int], supersample: int, rng: np.random.Generator, contrast: float,
            correlation_um: float, um_per_px: float) -> np.ndarray:
    """Reflectance texture of a rough (lapped, turned) face: 1 + contrast * a unit-variance Gaussian random
    field whose correlation falls to 1/e at ``correlation_um``, on the subpx grid (float32).

    White noise filtered by a Gaussian of sigma s has the correlation exp(-r^2 / (4 s^2)): s = length / 2.
    The field is drawn on the pixel grid (a 10 um texture is smooth at 3.5 um) and interpolated linearly.
    """
    rows, cols = shape_px
    if contrast == 0.0:
        return np.ones((rows * supersample, cols * supersample), np.float32)
    sigma_px = 0.5 * correlation_um / um_per_px
    field = gaussian_filter(rng.standard_normal(shape_px), sigma_px, mode="wrap")
    field *= contrast / max(float(field.std()), 1e-12)
    fine = cv2.resize(field.astype(np.float32), (cols * supersample, rows * supersample),
                      interpolation=cv2.INTER_LINEAR)
    return np.float32(1.0) + fine


def stain_factor(shape_px: tuple[int, int], supersample: int, stains: list[tuple[float, float, float, float, float]],
                 base_level: float) -> np.ndarray:
    """The reflectance factor (float32, 1 = clean) of a face of ``base_level`` under round stains.

    Each stain is (u_px, v_px, radius_px, level, softness): inside, the face reads ``level``; its edge
    falls off as a raised cosine over softness * radius (dried residue thins out at its rim).
    """
    rows, cols = shape_px[0] * supersample, shape_px[1] * supersample
    out = np.ones((rows, cols), np.float32)
    for u, v, radius, level, softness in stains:
        width = max(softness * radius, 0.5 / supersample)
        reach = radius + 0.5 * width
        # Only the stain's bounding box is computed: stains are small against the frame.
        r0 = max(0, math.floor((v - reach + 0.5) * supersample))
        r1 = min(rows, math.ceil((v + reach + 0.5) * supersample) + 1)
        c0 = max(0, math.floor((u - reach + 0.5) * supersample))
        c1 = min(cols, math.ceil((u + reach + 0.5) * supersample) + 1)
        if r0 >= r1 or c0 >= c1:
            continue
        uu = ((np.arange(c0, c1) + 0.5) / supersample - 0.5 - u).astype(np.float32)
        vv = ((np.arange(r0, r1) + 0.5) / supersample - 0.5 - v).astype(np.float32)
        r = np.sqrt(uu[None, :] ** 2 + vv[:, None] ** 2)
        x = np.clip((r - (radius - 0.5 * width)) / width, 0.0, 1.0)  # 0 inside, 1 outside
        weight = 0.5 * (1.0 + np.cos(np.pi * x))
        darkening = np.float32(1.0 - level / base_level) * weight.astype(np.float32)
        # Overlapping stains: each removes its share of what the others left.
        out[r0:r1, c0:c1] *= np.float32(1.0) - darkening
    return out
