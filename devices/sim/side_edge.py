"""B's top edge as the back-lit front (C2) and side (C3) views see it in the paper world.

B is a cylinder of radius R (parts.b_outer_radius_mm) whose top face is turned with a 45-degree chamfer of
width c: the flat top ends at the rim circle of radius R - c, and the chamfer falls from there to R. In an
orthographic side view, the silhouette's upper boundary in an image column is the highest point of B over
that column's lines of sight (the plane of constant lateral camera coordinate). For the cell's tilts (a few
degrees, far below the chamfer's 45) that point lies on the rim circle: the plane cuts the circle twice
(near and far side of B) and the higher of the two forms the edge. A tilt toward or away from the camera
lifts one side, so the edge is a half-ellipse, not a straight line. Burrs and roughness are heights on
the rim, indexed by the rim's angle in B's frame: they move with B.

Each column's edge is blurred by the defocus of the rim point that forms it (its depth from the view's
mid-plane through B's nominal centre). Blur is two-dimensional: to first order in the edge's wiggle (small
against the blur), a blurred wavy edge is a straight blurred edge at the wiggle smoothed along the edge by
the same Gaussian; so the edge rows are smoothed across columns before the per-column ramp.

Per-trial draws (chamfer, burrs, roughness) come only from the caller's generator (SimCell's
error_rng["side_views"]). Lengths in mm unless the name says um or px.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from devices.sim.error_budget import SideViewErrors
from devices.sim.render import RAMP_PER_SIGMA

RIM_STEP_UM = 2.5
"""Sampling step of the rim's height profile along the rim, um: one side-view pixel, and at most a
sixth of the roughness's default correlation length (15 um), so the profile is resolved."""

MAX_RIM_SAMPLES = 1 << 17
"""At most this many rim samples (a 20 mm rim at 1 um steps): bounds the per-trial setup."""


@dataclass(frozen=True)
class Rim:
    """B's top rim as made, in B's frame (drawn per trial).

    chamfer_mm: width of the 45-degree chamfer (the flat top ends at b_outer_radius_mm - chamfer_mm).
    angles_rad: (n,) uniform grid over [0, 2 pi) of the rim's angle from B's local x toward local y.
    height_mm: (n,) height of the rim above B's flat top face there (roughness plus burrs), mm.
    burr_count: how many burrs were drawn.
    """

    chamfer_mm: float
    angles_rad: np.ndarray
    height_mm: np.ndarray
    burr_count: int

    def heights_mm(self, angle_rad: np.ndarray) -> np.ndarray:
        """Rim height (mm) at rim angles `angle_rad` (any real angle: periodic, linear between samples)."""
        out: np.ndarray = np.interp(angle_rad, self.angles_rad, self.height_mm, period=2.0 * math.pi)
        return out


@dataclass(frozen=True)
class SideEdge:
    """What the paper world adds to a side view of B: its rim as made, and the side lens's defocus.

    depth_of_field_mm: half depth of field about the focal plane.
    blur_px_per_mm: growth of the blur sigma per mm of depth beyond it.
    focus_depth_mm: depth of the focal plane from the view's mid-plane through B's nominal centre (+ away
        from the camera), when the lens does not follow the edge.
    focus_on_edge: the lens's autofocus keeps the rim point forming the edge at the field's centre in focus
        ([sim.errors.side_views] focus = "edge"); then focus_depth_mm is not used.
    """

    rim: Rim
    depth_of_field_mm: float
    blur_px_per_mm: float
    focus_depth_mm: float = 0.0
    focus_on_edge: bool = False


def _roughness_um(rng: np.random.Generator, n: int, step_um: float, sigma_um: float,
                  correlation_um: float) -> np.ndarray:
    """(n,) periodic Gaussian height noise of rms `sigma_um` whose autocorrelation is a Gaussian of
    standard deviation `correlation_um` (white noise through a Gaussian kernel of correlation / sqrt 2)."""
    white = rng.standard_normal(n)
    if sigma_um == 0.0:
        return np.zeros(n)
    kernel_sigma = correlation_um / math.sqrt(2.0) / step_um  # samples
    smooth = gaussian_filter1d(white, kernel_sigma, mode="wrap")
    # Variance of unit white noise through a normalised Gaussian kernel of s samples: 1 / (2 sqrt(pi) s).
    gain = math.sqrt(2.0 * math.sqrt(math.pi) * kernel_sigma) if kernel_sigma >= 0.5 else 1.0
    out: np.ndarray = smooth * gain * sigma_um
    return out


def _burrs_um(rng: np.random.Generator, n: int, rim_length_um: float, table: SideViewErrors) -> tuple[np.ndarray, int]:
    """(n,) heights of the burrs along the rim, um, and their count.

    The count is Poisson(burrs_per_mm * rim length); each burr sits at a uniform position, is a raised
    cosine bump of a length uniform in burr_length_um and a height uniform in 0..burr_height_um.
    """
    count = int(rng.poisson(table.burrs_per_mm * rim_length_um / 1000.0))
    centres = rng.uniform(0.0, rim_length_um, size=count)
    lengths = rng.uniform(*table.burr_length_um, size=count)
    heights = rng.uniform(0.0, table.burr_height_um, size=count)
    s = np.arange(n) * (rim_length_um / n)
    out = np.zeros(n)
    for centre, length, height in zip(centres, lengths, heights, strict=True):
        # Distance along the rim, the short way round (the rim is closed).
        d = np.abs((s - centre + 0.5 * rim_length_um) % rim_length_um - 0.5 * rim_length_um)
        near = d < 0.5 * length
        out[near] += height * 0.5 * (1.0 + np.cos(2.0 * math.pi * d[near] / length))
    return out, count


def draw_side_edge(b_outer_radius_mm: float, table: SideViewErrors, rng: np.random.Generator) -> SideEdge:
    """One trial's B rim (chamfer, roughness, burrs) and the side lens's defocus, from `table` (already
    scaled by the severity) and `rng` (the side views' own stream), in a fixed order of draws."""
    chamfer_mm = float(rng.uniform(*table.chamfer_um)) / 1000.0
    radius_mm = b_outer_radius_mm - chamfer_mm
    rim_length_um = 2.0 * math.pi * radius_mm * 1000.0
    step_um = min(RIM_STEP_UM, table.roughness_correlation_um / 6.0)
    n = min(MAX_RIM_SAMPLES, max(64, math.ceil(rim_length_um / step_um)))
    step_um = rim_length_um / n
    rough = _roughness_um(rng, n, step_um, table.roughness_sigma_um, table.roughness_correlation_um)
    burrs, count = _burrs_um(rng, n, rim_length_um, table)
    angles = np.arange(n) * (2.0 * math.pi / n)
    rim = Rim(chamfer_mm, angles, (rough + burrs) / 1000.0, count)
    return SideEdge(rim, table.depth_of_field_mm, table.blur_px_per_mm, focus_on_edge=table.focus == "edge")


@dataclass(frozen=True)
class EdgeProfile:
    """B's silhouette edge in a side frame, per image column.

    v_px: (cols,) row of the edge (the body lies at larger v); +inf where no part of B is in the column.
    sigma_px: (cols,) blur sigma of the edge there.
    depth_mm: (cols,) depth of the rim point forming the edge from the view's mid-plane (+ away from the
        camera).
    focus_mm: depth of the focal plane the blur was computed for (the same axis), mm.
    """

    v_px: np.ndarray
    sigma_px: np.ndarray
    depth_mm: np.ndarray
    focus_mm: float = 0.0


def edge_profile(edge: SideEdge, rim_radius_mm: float, to_camera: np.ndarray, top_centre_cam_mm: np.ndarray,
                 lateral_axis: int, shape: tuple[int, int], um_per_px: float, offset_px: tuple[float, float],
                 blur_sigma_px: float, focus_mm: float | None = None) -> EdgeProfile:
    """The edge row and blur of every column of a side frame.

    focus_mm: the focal plane's depth where the focus stage (W2, W3) put it; None: where the lens's own
    focusing puts it (`edge.focus_on_edge`, else `edge.focus_depth_mm`).

    to_camera: (3, 3) B's local axes in camera axes (camera rotation @ B's rotation).
    top_centre_cam_mm: (3,) B's top-face centre in camera axes, relative to the view centre, mm.
    lateral_axis: the camera axis along image u (0 for C2, 1 for C3); the other horizontal one is depth.
    A camera point q maps to u = uc + q[lateral] / px + offset_u, v = vc - q[2] / px + offset_v.
    """
    rows, cols = shape
    mm_per_px = um_per_px / 1000.0
    depth_axis = 1 - lateral_axis
    m, t = to_camera, top_centre_cam_mm
    # Lateral position of the rim point at angle theta: t_l + r (m_l0 cos + m_l1 sin) (+ m_l2 h, a tenth of
    # a um for a 3 um burr at a 2-degree tilt: left out).
    amp = rim_radius_mm * math.hypot(m[lateral_axis, 0], m[lateral_axis, 1])
    phase = math.atan2(m[lateral_axis, 1], m[lateral_axis, 0])
    s_mm = ((np.arange(cols, dtype=float) - offset_px[0]) - (cols - 1) / 2.0) * mm_per_px
    x = (s_mm - t[lateral_axis]) / amp
    inside = np.abs(x) <= 1.0
    half = np.arccos(np.clip(x, -1.0, 1.0))
    best_z = np.full(cols, -np.inf)
    best_depth = np.zeros(cols)
    for sign in (1.0, -1.0):
        theta = phase + sign * half
        c, s = np.cos(theta), np.sin(theta)
        h = edge.rim.heights_mm(theta)
        z = t[2] + rim_radius_mm * (m[2, 0] * c + m[2, 1] * s) + m[2, 2] * h
        depth = t[depth_axis] + rim_radius_mm * (m[depth_axis, 0] * c + m[depth_axis, 1] * s) + m[depth_axis, 2] * h
        higher = z > best_z
        best_z = np.where(higher, z, best_z)
        best_depth = np.where(higher, depth, best_depth)
    if focus_mm is None:
        focus_mm = edge.focus_depth_mm
        if edge.focus_on_edge and inside.any():
            columns = np.flatnonzero(inside)
            focus_mm = float(best_depth[columns[np.argmin(np.abs(columns - (cols - 1) / 2.0))]])
    beyond = np.maximum(np.abs(best_depth - focus_mm) - edge.depth_of_field_mm, 0.0)
    sigma = blur_sigma_px + edge.blur_px_per_mm * beyond
    v = (rows - 1) / 2.0 + offset_px[1] - best_z / mm_per_px
    if inside.all():
        v = gaussian_filter1d(v, float(np.median(sigma)), mode="nearest")
    v = np.where(inside, v, np.inf)
    return EdgeProfile(v, sigma, best_depth, float(focus_mm))


def paint_edge(img: np.ndarray, profile: EdgeProfile, level: float) -> None:
    """Composite B's body below the edge rows of `profile`, each column blurred by its own sigma.

    The ramp is render.py's: a smoothstep over ramp_width_px(sigma) = sqrt(sigma^2 + 1/12) * RAMP_PER_SIGMA
    of the distance across the edge (the row distance times the cosine of the edge's local slope).
    `img` (rows, cols) float32 is changed in place.
    """
    rows, cols = img.shape
    v_edge, sigma = profile.v_px, profile.sigma_px
    body = np.isfinite(v_edge)
    if not body.any():
        return
    width = np.sqrt(sigma * sigma + 1.0 / 12.0) * RAMP_PER_SIGMA
    v_body = np.where(body, v_edge, 0.0)
    slope = np.gradient(v_body) if cols > 1 else np.zeros(cols)
    cos_slope = 1.0 / np.sqrt(1.0 + slope * slope)
    margin = 0.5 * width / cos_slope + 0.5
    first = min(rows, max(0, math.floor(float(np.min((v_body - margin)[body])))))
    last = min(rows, max(0, math.ceil(float(np.max((v_body + margin)[body]))) + 1))
    lvl = np.float32(level)
    if body.all():
        img[last:, :] = lvl
    else:
        img[last:, body] = lvl
    if last > first:
        scale = np.where(body, cos_slope / width, 0.0).astype(np.float32)
        dv = np.arange(first, last, dtype=np.float32)[:, None] - v_body.astype(np.float32)[None, :]
        t = np.clip(dv * scale[None, :] + np.float32(0.5), 0.0, 1.0)
        alpha = t * t * (np.float32(3.0) - np.float32(2.0) * t)
        alpha[:, ~body] = 0.0
        block = img[first:last, :]
        block += alpha * (lvl - block)
