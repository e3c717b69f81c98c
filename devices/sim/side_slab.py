"""Part A and the sucker holding it, as the back-lit front (C2) and side (C3) views see them.

A is a slab: a disc of outer radius R and thickness t as made (devices.sim.part_tolerances), its lower face
a plane, its upper face carrying the bow and the roughness of the parts as made. In an orthographic side
view, the silhouette in an image column is bounded by the highest point of the upper face and the lowest
point of the lower face over that column's lines of sight (the plane of constant lateral camera
coordinate): the envelope of the tilted disc. A face tilted toward the camera by a small angle a shows its
chord's two ends at heights differing by a times the chord, so the band is taller than t by about
2 a sqrt(R^2 - s^2) at lateral distance s from A's centre; a tilt across the view slants it.

The lower face is a plane: its lowest point over a chord is one of the chord's ends, on the rim. The upper
face's highest point is its higher end unless the bow or the roughness lift a point of the chord above it;
that can only happen within U / (slope of the chord) of the higher end, U the largest lift the bow and the
roughness can give, so only that stretch of the chord is searched (all of it for a face seen edge-on).
Each edge is blurred by the defocus of the point that forms it, as B's edge (devices.sim.side_edge); a
wavy edge is smoothed along itself by the same blur (the first-order 2-D blur of side_edge). The band's two
lateral ends get a horizontal ramp; the cylinder's side faces (a micrometre at each end) are not drawn.

The sucker is a tube of radius `sucker_outer_radius_mm` along W4's z axis from A's upper-face centre up past
the frame's top (stated assumption: coaxial with A, the grasp is centred): a dark strip 2 r wide whose sides
are blurred by the defocus of the tube's sides, ending below on its end circle (inside A's band).

A's profile relative to its lower-face centre depends only on its attitude in the camera: it is computed once
per attitude (cached) and shifted to A's position in each frame (vibration moves A, not its attitude).
Lengths in mm unless the name says um or px; (u, v) = (column, row), v down.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from devices.sim.geometry import Pose
from devices.sim.part_tolerances import AsMadeParts
from devices.sim.render import RAMP_PER_SIGMA

CHORD_STEP_UM = 2.0
"""Sampling step along a chord of the upper face where the bow or the roughness could form the edge, um: a
tenth of the roughness's shortest wavelength (20 um), so the sampled maximum is within ~0.01 um of the true."""

CACHED_ATTITUDES = 4
"""Profiles kept per view (A's attitude changes only in a collision or when B carries it)."""


@dataclass(frozen=True)
class Defocus:
    """How a side lens blurs a silhouette edge formed at some depth.

    focus_mm: the focal plane's depth from the view's mid-plane (+ away from the camera).
    depth_of_field_mm: half depth of field about it; blur_px_per_mm: sigma growth beyond it.
    """

    focus_mm: float
    depth_of_field_mm: float
    blur_px_per_mm: float

    def sigma_px(self, base_sigma_px: float, depth_mm: np.ndarray) -> np.ndarray:
        """Blur sigma (px) of edges formed at `depth_mm` (array), the lens's own blur `base_sigma_px` in focus."""
        beyond = np.maximum(np.abs(np.asarray(depth_mm) - self.focus_mm) - self.depth_of_field_mm, 0.0)
        out: np.ndarray = base_sigma_px + self.blur_px_per_mm * beyond
        return out


@dataclass(frozen=True)
class RelativeProfile:
    """A's silhouette relative to its lower-face centre, on a grid of lateral offsets, camera axes, mm.

    s_mm: (n,) lateral offsets from A's lower-face centre, uniform.
    top_mm, bottom_mm: (n,) heights of the band's top and bottom edges (NaN outside A).
    top_depth_mm, bottom_depth_mm: (n,) depths of the points forming them.
    ends_mm: lateral offsets of A's two ends (left, right).
    """

    s_mm: np.ndarray
    top_mm: np.ndarray
    bottom_mm: np.ndarray
    top_depth_mm: np.ndarray
    bottom_depth_mm: np.ndarray
    ends_mm: tuple[float, float]


def _rim_points(m: np.ndarray, radius_mm: float, lateral_axis: int, s_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two rim points over each lateral offset `s_mm` (n,) of a circle of `radius_mm` about the origin of
    a local x-y plane whose axes are `m` (3, 3) in camera axes: (valid (n,), local x-y (2, n, 2))."""
    amp = radius_mm * math.hypot(m[lateral_axis, 0], m[lateral_axis, 1])
    phase = math.atan2(m[lateral_axis, 1], m[lateral_axis, 0])
    x = s_mm / amp
    valid = np.abs(x) <= 1.0
    half = np.arccos(np.clip(x, -1.0, 1.0))
    points = np.stack([np.stack([radius_mm * np.cos(phase + sign * half), radius_mm * np.sin(phase + sign * half)],
                                axis=-1) for sign in (1.0, -1.0)])
    return valid, points


def relative_profile(parts: AsMadeParts, m: np.ndarray, lateral_axis: int, step_mm: float) -> RelativeProfile:
    """A's silhouette for its local axes `m` (3, 3) in camera axes (camera rotation @ A's rotation), sampled
    every `step_mm` of lateral offset; see the module docstring."""
    r, t = parts.parts.a_outer_radius_mm, parts.parts.a_thickness_mm
    depth_axis = 1 - lateral_axis
    amp = r * math.hypot(m[lateral_axis, 0], m[lateral_axis, 1])
    shift = t * m[lateral_axis, 2]  # the upper face's centre, laterally
    ends = (min(-amp, shift - amp), max(amp, shift + amp))
    k = math.ceil(max(abs(ends[0]), abs(ends[1])) / step_mm) + 1
    s = np.arange(-k, k + 1) * step_mm
    n = s.size
    top, bottom = np.full(n, np.nan), np.full(n, np.nan)
    top_depth, bottom_depth = np.full(n, np.nan), np.full(n, np.nan)

    # Lower face (local z = 0), a plane: the lower chord end.
    valid, pts = _rim_points(m, r, lateral_axis, s)
    z = pts[..., 0] * m[2, 0] + pts[..., 1] * m[2, 1]
    d = pts[..., 0] * m[depth_axis, 0] + pts[..., 1] * m[depth_axis, 1]
    low = np.argmin(z, axis=0)
    cols = np.arange(n)
    bottom[valid] = z[low, cols][valid]
    bottom_depth[valid] = d[low, cols][valid]

    # Upper face (local z = t + offset): the higher chord end, or a point near it the bow/roughness lifts.
    valid_u, pts_u = _rim_points(m, r, lateral_axis, s - shift)
    idx = np.flatnonzero(valid & valid_u)
    if idx.size == 0:  # a disc seen exactly edge-on across the view: no chord (not a pose A can take)
        return RelativeProfile(s, top, bottom, top_depth, bottom_depth, ends)
    plane = t * m[2, 2] + pts_u[..., 0] * m[2, 0] + pts_u[..., 1] * m[2, 1]  # (2, n)
    hi = np.argmax(plane, axis=0)[idx]
    p_hi, p_lo = pts_u[hi, idx], pts_u[1 - hi, idx]  # (k, 2)
    drop = plane[hi, idx] - plane[1 - hi, idx]  # >= 0: how much lower the far end's plane is
    length = np.linalg.norm(p_lo - p_hi, axis=1)
    rough = parts.roughness.get("a_upper")
    lift_bound_mm = (max(parts.a_bow_um, 0.0) + (2.0 * rough.amplitude_um * rough.phase_rad.size if rough else 0.0)
                     ) * abs(m[2, 2]) / 1000.0
    with np.errstate(divide="ignore", invalid="ignore"):
        reach = np.where(drop > lift_bound_mm, lift_bound_mm / np.where(drop > 0.0, drop, 1.0), 1.0)
    reach = np.where(lift_bound_mm > 0.0, reach, 0.0)
    step = CHORD_STEP_UM / 1000.0
    count = np.ceil(reach * length / step).astype(int) + 1
    starts = np.concatenate([[0], np.cumsum(count)[:-1]])
    group = np.repeat(np.arange(idx.size), count)
    j = np.arange(group.size) - starts[group]
    lam = np.minimum(j * step / np.maximum(length[group], 1e-12), reach[group])
    local = p_hi[group] + lam[:, None] * (p_lo[group] - p_hi[group])
    height = (t * m[2, 2] + local[:, 0] * m[2, 0] + local[:, 1] * m[2, 1]
              + m[2, 2] * parts.surface_offset_um("a_upper", local) / 1000.0)
    best = starts
    if count.max() > 1:
        # The first sample of each chord at its chord's maximum.
        is_max = np.flatnonzero(height == np.maximum.reduceat(height, starts)[group])
        _, first = np.unique(group[is_max], return_index=True)
        best = is_max[first]
    top[idx] = height[best]
    top_depth[idx] = (t * m[depth_axis, 2] + local[best, 0] * m[depth_axis, 0] + local[best, 1] * m[depth_axis, 1])
    return RelativeProfile(s, top, bottom, top_depth, bottom_depth, ends)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    """render.py's edge ramp: 3 t^2 - 2 t^3 of t = clip(x + 1/2, 0, 1), float32."""
    t = np.clip(x.astype(np.float32) + np.float32(0.5), 0.0, 1.0)
    out: np.ndarray = t * t * (np.float32(3.0) - np.float32(2.0) * t)
    return out


def _ramp_width(sigma_px: np.ndarray | float) -> np.ndarray:
    out: np.ndarray = np.sqrt(np.asarray(sigma_px, dtype=float) ** 2 + 1.0 / 12.0) * RAMP_PER_SIGMA
    return out


@dataclass(frozen=True)
class SlabEdges:
    """A's band in one frame, per column: top and bottom edge rows and blurs (NaN where A is not), and the
    band's ends (u of the left and right ends, their blur sigma), px."""

    top_v_px: np.ndarray
    bottom_v_px: np.ndarray
    top_sigma_px: np.ndarray
    bottom_sigma_px: np.ndarray
    ends_u_px: tuple[float, float]
    ends_sigma_px: tuple[float, float]


class SlabView:
    """A's and the sucker's silhouettes in one side view (C2 or C3).

    Args:
        parts: the parts as made (A's size, bow and roughness).
        camera_rotation: (3, 3) the view's R (world to camera axes).
        lateral_axis: the camera axis along image u (0 for C2, 1 for C3).
        view_centre_mm: (3,) the world point at the frame's centre.
        shape: (rows, cols); um_per_px: the view's pixel size in the object; blur_sigma_px: its blur in focus.
    """

    def __init__(self, parts: AsMadeParts, camera_rotation: np.ndarray, lateral_axis: int,
                 view_centre_mm: np.ndarray, shape: tuple[int, int], um_per_px: float, blur_sigma_px: float) -> None:
        self._parts, self._r = parts, np.asarray(camera_rotation, dtype=float)
        self._lateral, self._depth = lateral_axis, 1 - lateral_axis
        self._centre = np.asarray(view_centre_mm, dtype=float)
        self._shape, self._mm_per_px, self._blur = shape, um_per_px / 1000.0, blur_sigma_px
        self._profiles: OrderedDict[bytes, RelativeProfile] = OrderedDict()

    def _profile(self, a_rotation: np.ndarray) -> RelativeProfile:
        m = self._r @ a_rotation
        key = m.tobytes()
        profile = self._profiles.get(key)
        if profile is None:
            profile = relative_profile(self._parts, m, self._lateral, self._mm_per_px)
            self._profiles[key] = profile
            while len(self._profiles) > CACHED_ATTITUDES:
                self._profiles.popitem(last=False)
        return profile

    def _to_px(self, q: np.ndarray, offset_px: tuple[float, float]) -> tuple[float, float]:
        rows, cols = self._shape
        return ((cols - 1) / 2.0 + offset_px[0] + q[self._lateral] / self._mm_per_px,
                (rows - 1) / 2.0 + offset_px[1] - q[2] / self._mm_per_px)

    def _may_show(self, a_rotation: np.ndarray, q: np.ndarray, u0: float, v0: float, defocus: Defocus | None,
                  ) -> bool:
        """Whether any part of A's silhouette, blurred, can reach the frame: a bound from A's size and tilt,
        so that a frame without A costs no profile."""
        rows, cols = self._shape
        parts = self._parts.parts
        m = self._r @ a_rotation
        reach_l = (parts.a_outer_radius_mm + parts.a_thickness_mm) / self._mm_per_px
        reach_z = (parts.a_outer_radius_mm * math.hypot(m[2, 0], m[2, 1]) + parts.a_thickness_mm + 0.005
                   ) / self._mm_per_px
        sigma = self._blur
        if defocus is not None:  # the edge formed farthest from the focal plane is the most blurred
            farthest = abs(q[self._depth] - defocus.focus_mm) + parts.a_outer_radius_mm
            sigma += defocus.blur_px_per_mm * max(farthest - defocus.depth_of_field_mm, 0.0)
        margin = float(_ramp_width(sigma)) + 2.0
        return (u0 + reach_l + margin >= 0.0 and u0 - reach_l - margin <= cols - 1
                and v0 + reach_z + margin >= 0.0 and v0 - reach_z - margin <= rows - 1)

    def slab_edges(self, a: Pose, offset_px: tuple[float, float], defocus: Defocus | None) -> SlabEdges:
        """A's band in a frame with A at pose `a` (its lower-face frame), shifted by `offset_px`; `defocus`
        None: every edge in focus (the ideal world)."""
        rows, cols = self._shape
        q = self._r @ (a.origin_mm - self._centre)
        u0, v0 = self._to_px(q, offset_px)
        if not self._may_show(a.rotation, q, u0, v0, defocus):
            nothing = np.full(cols, np.nan)
            return SlabEdges(nothing, nothing, nothing, nothing, (math.inf, -math.inf), (self._blur, self._blur))
        profile = self._profile(a.rotation)
        s = (np.arange(cols, dtype=float) - u0) * self._mm_per_px
        def at(values: np.ndarray) -> np.ndarray:
            out: np.ndarray = np.interp(s, profile.s_mm, values, left=np.nan, right=np.nan)
            return out
        top, bottom = at(profile.top_mm), at(profile.bottom_mm)
        top_v, bottom_v = v0 - top / self._mm_per_px, v0 - bottom / self._mm_per_px
        depth_t, depth_b = q[self._depth] + at(profile.top_depth_mm), q[self._depth] + at(profile.bottom_depth_mm)
        if defocus is None:
            sigma_t, sigma_b = np.full(cols, self._blur), np.full(cols, self._blur)
        else:
            sigma_t, sigma_b = defocus.sigma_px(self._blur, depth_t), defocus.sigma_px(self._blur, depth_b)
        inside = np.isfinite(top_v) & np.isfinite(bottom_v)
        if inside.sum() > 1:
            cols_in = np.flatnonzero(inside)
            run = slice(cols_in[0], cols_in[-1] + 1)
            for v, sigma in ((top_v, sigma_t), (bottom_v, sigma_b)):
                v[run] = gaussian_filter1d(v[run], float(np.median(sigma[run])), mode="nearest")
        ends = tuple(u0 + e / self._mm_per_px for e in profile.ends_mm)
        ends_sigma = (self._blur, self._blur)
        if inside.any():
            cols_in = np.flatnonzero(inside)
            ends_sigma = (float(0.5 * (sigma_t + sigma_b)[cols_in[0]]), float(0.5 * (sigma_t + sigma_b)[cols_in[-1]]))
        return SlabEdges(np.where(inside, top_v, np.nan), np.where(inside, bottom_v, np.nan),
                         np.where(inside, sigma_t, np.nan), np.where(inside, sigma_b, np.nan),
                         (float(ends[0]), float(ends[1])), ends_sigma)

    def paint_slab(self, img: np.ndarray, edges: SlabEdges, level: float) -> None:
        """Composite A's band of grey `level` into `img` (rows, cols) float32, in place; nothing outside it."""
        rows, cols = img.shape
        inside = np.isfinite(edges.top_v_px)
        if not inside.any():
            return
        w_t, w_b = _ramp_width(np.where(inside, edges.top_sigma_px, 1.0)), _ramp_width(
            np.where(inside, edges.bottom_sigma_px, 1.0))
        w_e = (float(_ramp_width(edges.ends_sigma_px[0])), float(_ramp_width(edges.ends_sigma_px[1])))
        c0 = max(0, math.floor(edges.ends_u_px[0] - 0.5 * w_e[0]) - 1)
        c1 = min(cols, math.ceil(edges.ends_u_px[1] + 0.5 * w_e[1]) + 2)
        if c0 >= c1:
            return
        cols_in = np.flatnonzero(inside)
        # Columns in the end ramps but beyond the last drawn column carry that column's edges.
        idx = np.clip(np.arange(c0, c1), cols_in[0], cols_in[-1])
        top, bottom = edges.top_v_px[idx], edges.bottom_v_px[idx]
        w_t, w_b = w_t[idx], w_b[idx]
        slope_t = np.gradient(top) if top.size > 1 else np.zeros(top.size)
        slope_b = np.gradient(bottom) if bottom.size > 1 else np.zeros(bottom.size)
        w_t = w_t * np.sqrt(1.0 + slope_t * slope_t)  # the ramp is across the edge: vertical width / cos
        w_b = w_b * np.sqrt(1.0 + slope_b * slope_b)
        r0 = max(0, math.floor(float(np.min(top - 0.5 * w_t))) - 1)
        r1 = min(rows, math.ceil(float(np.max(bottom + 0.5 * w_b))) + 2)
        if r0 >= r1:
            return
        v = np.arange(r0, r1, dtype=float)[:, None]
        alpha = np.clip(_smoothstep((v - top[None, :]) / w_t[None, :])
                        - _smoothstep((v - bottom[None, :]) / w_b[None, :]), 0.0, 1.0)
        u = np.arange(c0, c1, dtype=float)
        across = (_smoothstep((u - edges.ends_u_px[0]) / w_e[0])
                  * (np.float32(1.0) - _smoothstep((u - edges.ends_u_px[1]) / w_e[1])))
        alpha *= across[None, :]
        block = img[r0:r1, c0:c1]
        block += alpha * (np.float32(level) - block)

    def paint_sucker(self, img: np.ndarray, sucker: Pose, offset_px: tuple[float, float], defocus: Defocus | None,
                     level: float) -> None:
        """Composite the sucker's tube (end at `sucker`, its axis along the pose's z) into `img`, in place."""
        rows, cols = img.shape
        radius = self._parts.parts.sucker_outer_radius_mm
        q = self._r @ (sucker.origin_mm - self._centre)
        axis = self._r @ sucker.normal
        if axis[2] <= 1e-6:
            raise ValueError(f"Expected the sucker's axis to point up in the view, got {axis!r}")
        u_end, v_end = self._to_px(q, offset_px)
        lean = axis[self._lateral] / axis[2]  # lateral mm per mm of height: u per px of -v
        half_px = radius / self._mm_per_px * math.sqrt(1.0 + lean * lean)
        # The tube's end circle: its lower arc bounds the strip below (inside A's band while A is held).
        s = (np.arange(cols, dtype=float) - u_end) * self._mm_per_px
        m = self._r @ sucker.rotation
        valid, pts = _rim_points(m, radius, self._lateral, s)
        low = (pts[..., 0] * m[2, 0] + pts[..., 1] * m[2, 1]).min(axis=0)
        if not valid.any():
            return
        cols_in = np.flatnonzero(valid)
        low = np.interp(np.arange(cols, dtype=float), cols_in.astype(float), low[cols_in])
        bottom_v = v_end - low / self._mm_per_px
        sigma = self._blur if defocus is None else float(defocus.sigma_px(self._blur, np.array(q[self._depth]))[()])
        w = float(_ramp_width(sigma))
        r1 = min(rows, math.ceil(float(np.max(bottom_v[cols_in])) + 0.5 * w) + 2)
        if r1 <= 0:
            return
        reach = half_px + abs(lean) * r1 + 0.5 * w + 2.0
        c0, c1 = max(0, math.floor(u_end - reach)), min(cols, math.ceil(u_end + reach) + 1)
        if c0 >= c1:
            return
        v = np.arange(0, r1, dtype=float)[:, None]
        u = np.arange(c0, c1, dtype=float)[None, :]
        u_axis = u_end + lean * (v_end - v)  # the axis's column in each row
        across = (_smoothstep((u - (u_axis - half_px)) / w)
                  * (np.float32(1.0) - _smoothstep((u - (u_axis + half_px)) / w)))
        alpha = across * (np.float32(1.0) - _smoothstep((v - bottom_v[None, c0:c1]) / w))
        block = img[0:r1, c0:c1]
        block += alpha * (np.float32(level) - block)
