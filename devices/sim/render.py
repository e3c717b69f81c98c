"""Fast analytic rendering of flat-shaded, defocused discs, rings and half-planes into float32 images.

Why analytic: the edge of a Gaussian-blurred uniform disc (radius >> sigma) is the Gaussian CDF of
(R - r). A smoothstep of the clipped linear ramp (R - r) / w + 1/2 over w = 4.26 sigma matches that CDF to
2 % of the step (a linear ramp: 10 %); where the blur is not small against the radius the edge's curvature
adds a few % more. So a blurred scene of uniform surfaces needs no convolution: each
shape is composited as `img += alpha * (level - img)`, computed only where alpha is neither 0 nor 1.
Shapes are processed in bands of rows; per band the columns surely inside are filled with one slice
assignment and only the edge columns get the exact ramp. A 1280 x 1024 frame takes a few milliseconds.

Pixel (u, v) = (column, row) has its centre at integer (u, v).
"""

from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np

from devices.sim.texture import PlacedTexture

RAMP_PER_SIGMA = 4.26  # smoothstep width per sigma that best fits the Gaussian CDF
BAND_ROWS_MIN = 8
BAND_ROWS_MAX = 160
BAND_CHORD_BUDGET_PX = 64.0  # chord change per band side that is rendered exactly



def ramp_width_px(sigma_px: float) -> float:
    """Width (px) of the smoothstep edge equivalent to a Gaussian blur of `sigma_px` seen by square pixels.

    The pixel's own area adds a variance of 1/12 px^2 (sampling at pixel centres would alias sharp edges).
    """
    return math.sqrt(sigma_px * sigma_px + 1.0 / 12.0) * RAMP_PER_SIGMA


def _smoothstep(x: np.ndarray) -> np.ndarray:
    """3 t^2 - 2 t^3 of t = clip(x + 1/2, 0, 1), in place where possible."""
    t = np.clip(x + np.float32(0.5), 0.0, 1.0)
    return t * t * (np.float32(3.0) - np.float32(2.0) * t)


def _chord(radius: float, dy: float) -> float | None:
    """Half-length of the chord of a circle at distance dy from its centre, or None if it misses."""
    if radius <= 0.0 or dy >= radius:
        return None
    return math.sqrt(radius * radius - dy * dy)


def _subtract(lo: int, hi: int, holes: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """The half-open interval [lo, hi) minus sorted, disjoint half-open `holes`."""
    out = []
    cur = lo
    for h_lo, h_hi in holes:
        if h_lo > cur:
            out.append((cur, min(h_lo, hi)))
        cur = max(cur, h_hi)
        if cur >= hi:
            break
    if cur < hi:
        out.append((cur, hi))
    return [(a, b) for a, b in out if b > a]


def _ring_alpha(
    du: np.ndarray, dv: np.ndarray, r_out: float | None, r_in: float | None, inv_w: float
) -> np.ndarray:
    """Coverage (rows, cols) of a ring at offsets du (cols,) and dv (rows,) from its centre.

    `r_out` None: the outer edge is known to be beyond the block (coverage 1 there); `r_in` None: no hole
    edge in the block.
    """
    r = np.sqrt(du[None, :] ** 2 + dv[:, None] ** 2)
    w = np.float32(inv_w)
    if r_out is not None:
        alpha = _smoothstep((np.float32(r_out) - r) * w)
        if r_in is not None:
            alpha -= _smoothstep((np.float32(r_in) - r) * w)
        return alpha
    if r_in is None:
        return np.ones_like(r)
    return np.float32(1.0) - _smoothstep((np.float32(r_in) - r) * w)


def _bands(top: int, bottom: int, vc: float, radius: float) -> list[tuple[int, int]]:
    """Row bands over [top, bottom): tall where the circle's chord changes slowly, short near its poles.

    Each band costs a few numpy calls, and the columns where its chord varies are computed exactly, so
    bands are sized to keep that variation near BAND_CHORD_BUDGET_PX per side (fewer, larger calls win).
    """
    out = []
    a = top
    while a < bottom:
        dy = abs(a - vc)
        chord = _chord(radius, dy) or 0.0
        h = int(min(BAND_ROWS_MAX, max(BAND_ROWS_MIN, BAND_CHORD_BUDGET_PX * chord / max(dy, 1.0))))
        out.append((a, min(a + h, bottom)))
        a += h
    return out


def _span_distances(lo: float, hi: float, c: float) -> tuple[float, float]:
    """Nearest and farthest |x - c| over x in [lo, hi]."""
    near = 0.0 if lo <= c <= hi else min(abs(lo - c), abs(hi - c))
    return near, max(abs(lo - c), abs(hi - c))


def paint_ring(
    img: np.ndarray, uc: float, vc: float, r_out_px: float, r_in_px: float | None, sigma_px: float,
    level: float, texture: PlacedTexture | None = None,
) -> None:
    """Composite a uniform ring (a disc when `r_in_px` is None) of grey `level`, blurred by `sigma_px`.

    `img` (rows, cols) float32 is changed in place; centre (uc, vc) and radii in px. `texture`: the face's
    reflectance (already blurred with it), which multiplies `level` pixel by pixel; None: uniform.
    """
    rows, cols = img.shape
    width = ramp_width_px(sigma_px)
    inv_w = 1.0 / width
    margin = 0.5 * width + 0.5
    reach = r_out_px + margin
    top, bottom = max(0, math.floor(vc - reach)), min(rows, math.ceil(vc + reach) + 1)
    if top >= bottom or uc + reach < 0 or uc - reach > cols - 1:
        return
    lvl = np.float32(level)
    for a, b in _bands(top, bottom, vc, reach):
        dy_near, dy_far = _span_distances(a, b - 1, vc)
        outer = _chord(reach, dy_near)
        if outer is None:
            continue
        o_lo, o_hi = max(0, math.floor(uc - outer)), min(cols, math.ceil(uc + outer) + 1)
        if o_lo >= o_hi:
            continue
        # Columns whose coverage is known for every row of the band: 0 (inside the hole) or 1 (fill).
        known: list[tuple[int, int]] = []
        fills: list[tuple[int, int]] = []
        full = _chord(r_out_px - margin, dy_far)
        hole_edge = _chord(r_in_px + margin, dy_near) if r_in_px is not None else None
        hole_void = _chord(r_in_px - margin, dy_far) if r_in_px is not None else None
        if full is not None:
            f_lo, f_hi = math.ceil(uc - full), math.floor(uc + full) + 1
            if hole_edge is None:
                fills = [(f_lo, f_hi)]
            else:
                fills = [(f_lo, math.floor(uc - hole_edge) + 1), (math.ceil(uc + hole_edge), f_hi)]
        known = list(fills)
        if hole_void is not None:
            known.append((math.ceil(uc - hole_void), math.floor(uc + hole_void) + 1))
        known = sorted((max(lo, o_lo), min(hi, o_hi)) for lo, hi in known)
        known = [(lo, hi) for lo, hi in known if hi > lo]
        for lo, hi in fills:
            lo, hi = max(lo, o_lo), min(hi, o_hi)
            if hi > lo:
                if texture is None:
                    img[a:b, lo:hi] = lvl
                else:
                    texture.fill(img, a, b, lo, hi, lvl)
        dv = np.arange(a, b, dtype=np.float32) - np.float32(vc)
        for lo, hi in _subtract(o_lo, o_hi, known):
            dx_near, dx_far = _span_distances(lo, hi - 1, uc)
            d_min, d_max = math.hypot(dx_near, dy_near), math.hypot(dx_far, dy_far)
            need_out = r_out_px if d_max > r_out_px - margin else None
            need_in = r_in_px if r_in_px is not None and d_min < r_in_px + margin else None
            if need_in is not None and d_max < need_in - margin:
                continue  # wholly inside the hole
            du = np.arange(lo, hi, dtype=np.float32) - np.float32(uc)
            alpha = _ring_alpha(du, dv, need_out, need_in, inv_w)
            block = img[a:b, lo:hi]
            if texture is None:
                block += alpha * (lvl - block)
            else:
                block += alpha * (texture.block(a, b, lo, hi) * lvl - block)


def paint_spot_on_ring(
    img: np.ndarray,
    spot: tuple[float, float, float, float],
    ring: tuple[float, float, float, float | None],
    sigma_px: float,
    level: float,
) -> None:
    """Composite a soft dark spot that exists only where a ring is (a stain on A's upper surface).

    `spot` = (u, v, radius_px, extra soft-edge width px), `ring` = (u, v, r_out_px, r_in_px).
    """
    su, sv, sr, soft = spot
    rows, cols = img.shape
    width = math.hypot(ramp_width_px(sigma_px), soft)
    reach = sr + 0.5 * width + 1.0
    top, bottom = max(0, math.floor(sv - reach)), min(rows, math.ceil(sv + reach) + 1)
    left, right = max(0, math.floor(su - reach)), min(cols, math.ceil(su + reach) + 1)
    if top >= bottom or left >= right:
        return
    dv = np.arange(top, bottom, dtype=np.float32)
    du = np.arange(left, right, dtype=np.float32)
    alpha = _ring_alpha(du - np.float32(su), dv - np.float32(sv), sr, None, 1.0 / width)
    ru, rv, r_out, r_in = ring
    alpha *= _ring_alpha(du - np.float32(ru), dv - np.float32(rv), r_out, r_in, 1.0 / ramp_width_px(sigma_px))
    block = img[top:bottom, left:right]
    block += alpha * (np.float32(level) - block)


def paint_gaussian_spot(img: np.ndarray, u: float, v: float, sigma_px: float, peak_level: float) -> None:
    """Add a Gaussian of `peak_level` grey levels at its centre (u, v) px and `sigma_px` to `img` in place (a
    light source on the scene, such as the LTMI's laser spot: added to what is there, not composited over it).
    Only the pixels within 4 sigma are touched; a spot wholly outside the image changes nothing."""
    rows, cols = img.shape
    reach = 4.0 * sigma_px + 1.0
    top, bottom = max(0, math.floor(v - reach)), min(rows, math.ceil(v + reach) + 1)
    left, right = max(0, math.floor(u - reach)), min(cols, math.ceil(u + reach) + 1)
    if top >= bottom or left >= right:
        return
    dv = np.arange(top, bottom, dtype=np.float32) - np.float32(v)
    du = np.arange(left, right, dtype=np.float32) - np.float32(u)
    k = np.float32(-0.5 / (sigma_px * sigma_px))
    img[top:bottom, left:right] += np.float32(peak_level) * np.exp(k * (dv[:, None] ** 2 + du[None, :] ** 2))


def paint_half_plane(
    img: np.ndarray, u0: float, v0: float, angle_rad: float, sigma_px: float, level: float
) -> None:
    """Composite the region below a straight edge through (u0, v0) at `angle_rad` from +u toward +v.

    "Below" is the side of larger v (the body of B under its top edge in a back-lit side view).
    """
    rows, cols = img.shape
    width = ramp_width_px(sigma_px)
    ca, sa = math.cos(angle_rad), math.sin(angle_rad)
    if ca <= 1e-6:
        raise ValueError(f"Expected an edge angle within (-90, 90) deg, got {math.degrees(angle_rad)!r}")
    slope = sa / ca
    ends = (v0 + slope * (0 - u0), v0 + slope * (cols - 1 - u0))
    margin = (0.5 * width + 0.5) / ca
    first = min(rows, max(0, math.floor(min(ends) - margin)))
    last = min(rows, max(0, math.ceil(max(ends) + margin) + 1))
    lvl = np.float32(level)
    img[last:, :] = lvl
    if last > first:
        dv = np.arange(first, last, dtype=np.float32) - np.float32(v0)
        du = np.arange(cols, dtype=np.float32) - np.float32(u0)
        d = (dv[:, None] * np.float32(ca) - du[None, :] * np.float32(sa)) * np.float32(1.0 / width)
        alpha = _smoothstep(d)
        block = img[first:last, :]
        block += alpha * (lvl - block)


@lru_cache(maxsize=8)
def illumination_field(shape: tuple[int, int], gradient: float) -> np.ndarray:
    """A fixed, smooth multiplicative illumination field (rows, cols) float32 within 1 +- `gradient`.

    A tilted plane plus a vignette, the shape of an off-axis ring light; read-only (shared by frames).
    """
    rows, cols = shape
    x = np.linspace(-1.0, 1.0, cols, dtype=np.float32)[None, :]
    y = np.linspace(-1.0, 1.0, rows, dtype=np.float32)[:, None]
    field = 0.6 * x + 0.3 * y - 0.4 * (x * x + y * y) + 0.4
    field = field / np.max(np.abs(field))
    out = (1.0 + gradient * field).astype(np.float32)
    out.setflags(write=False)
    return out


class NoiseBank:
    """Pre-drawn Gaussian noise, sliced at a random offset per frame (no 1.3 M fresh draws per frame).

    Args:
        rng: draws the bank once (its own stream: when it is drawn does not matter).
        shape: (rows, cols) of the frames it serves.
        pad_px: extra rows and columns, the range of the random offsets.
    """

    def __init__(self, rng: np.random.Generator, shape: tuple[int, int], pad_px: int = 96) -> None:
        self.shape = shape
        self._rng = rng
        self._unit: np.ndarray | None = None  # drawn at the first frame: cells that never render stay cheap
        self._scaled: dict[float, np.ndarray] = {}
        self._pad = pad_px

    def sample(self, rng: np.random.Generator, sigma_levels: float) -> np.ndarray:
        """A (rows, cols) float32 view of noise with standard deviation `sigma_levels` (do not write)."""
        bank = self._scaled.get(sigma_levels)
        if bank is None:
            if self._unit is None:
                rows, cols = self.shape
                self._unit = self._rng.standard_normal((rows + self._pad, cols + self._pad), dtype=np.float32)
            bank = self._unit * np.float32(sigma_levels)
            self._scaled[sigma_levels] = bank
        r0, c0 = (int(k) for k in rng.integers(0, self._pad + 1, size=2))
        rows, cols = self.shape
        return bank[r0 : r0 + rows, c0 : c0 + cols]


def finish(img: np.ndarray, illumination: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """The 8-bit frame: `img` (float32, changed in place) times `illumination` plus `noise`, saturated."""
    cv2.multiply(img, illumination, dst=img)
    out: np.ndarray = cv2.add(img, noise, dtype=cv2.CV_8U)
    return out
