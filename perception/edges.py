"""Subpixel angle of the dominant, nearly horizontal edge (B's top edge in the front/side views).

Pipeline: a coarse line from column-binned vertical gradients (RANSAC over the strongest peaks, so a
second edge or a dark object is rejected), then per image column the subpixel peak of the vertical
derivative near that line, a trimmed least-squares curve v = a + b u + c u^2, and a second pass along it
whose derivative scale is matched to the edge's measured blur. The curvature term is there because a real
part's top edge is the outline of its rim: a disc tilted toward the camera shows an elliptic arc (a few px
of sag across the field for B's 8 mm rim at 1-2 deg), not a line; the angle is the curve's slope at the
full image's centre column. Coordinates are full-image px, (u, v) = (column, row).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.ndimage import gaussian_filter1d

from perception.errors import PerceptionError
from perception.image_input import Roi, as_float_image, crop
from perception.subpixel import gaussian_offset

Polarity = Literal["any", "dark_below", "bright_below"]
_POLARITY = {"any": 0, "dark_below": -1, "bright_below": 1}

_BIN_COLUMNS = 8  # coarse pass: columns averaged per bin (noise down by ~3, still ~160 bins)
_COARSE_SIGMA_PX = 1.5
_RANSAC_HYPOTHESES = 200
_RANSAC_THRESHOLD_PX = 2.0
_SEARCH_HALF_PX = 5.0  # fine pass: the edge is looked for this close to the coarse line
_TRIM_SIGMAS = 3.0
_TRIM_FLOOR_PX = 0.15
_FIRST_SIGMA_PX = 1.0
_MIN_SIGMA_PX = 0.7
_MAX_SIGMA_PX = 3.0
_MIN_COLUMN_SHARE = 0.25


@dataclass(frozen=True)
class EdgeFit:
    """A measured straight edge.

    angle_deg: angle from the image u axis at the full image's centre column, positive toward +v
        (atan(dv/du)), degrees.
    rms_px: RMS of the inlier columns' edge positions about the fitted curve, px.
    offset_px: v of the edge at the full image's centre column (W - 1) / 2, px.
    n_points: inlier columns used in the fit.
    curvature_per_px: c of v = a + b u + c u^2 (1/px; 0 for a straight edge).
    """

    angle_deg: float
    rms_px: float
    offset_px: float
    n_points: int
    curvature_per_px: float = 0.0


def _column_peaks(g: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Row indices (k, count) of the ``count`` largest local maxima of each column of ``g`` (-1: none)."""
    core = g[1:-1]
    is_peak = (core > g[:-2]) & (core >= g[2:]) & (core > 0)
    vals = np.where(is_peak, core, -np.inf)
    idx = np.argsort(-vals, axis=0)[:count]
    best = np.take_along_axis(vals, idx, axis=0)
    return np.where(np.isfinite(best), idx + 1, -1), best


def _coarse_line(img: np.ndarray, polarity: int, max_slope: float) -> tuple[float, float, int]:
    """(v at u = 0, slope, polarity) of the dominant edge, from column bins; PerceptionError if none."""
    h, w = img.shape
    nb = w // _BIN_COLUMNS
    if nb < 4 or h < 8:
        raise PerceptionError("no_edge", f"image region {w}x{h} px is too small for an edge fit")
    binned = img[:, : nb * _BIN_COLUMNS].reshape(h, nb, _BIN_COLUMNS).mean(axis=2)
    g = gaussian_filter1d(binned, _COARSE_SIGMA_PX, axis=0, order=1, mode="nearest")
    if polarity == 0:
        # The silhouette edge is the strongest structure: pick the sign that is strongest over the bins.
        polarity = 1 if g.max(axis=0).sum() >= (-g).max(axis=0).sum() else -1
    hs = polarity * g
    rows, vals = _column_peaks(hs, 3)
    noise = 1.4826 * float(np.median(np.abs(g - np.median(g, axis=0))))
    top = vals[0][np.isfinite(vals[0])]
    if top.size == 0:
        raise PerceptionError("no_edge", "no edge in the image")
    thr = max(0.3 * float(np.median(top)), 6.0 * noise)
    ok = (rows >= 0) & (vals >= thr)
    if ok[0].sum() < 4:
        raise PerceptionError("no_edge", "no straight edge across the image")
    u_bin = (np.arange(nb) * _BIN_COLUMNS + (_BIN_COLUMNS - 1) / 2.0)[None, :].repeat(3, axis=0)
    U, V = u_bin[ok], rows[ok].astype(float)
    rng = np.random.default_rng(0x5EED)  # fixed: the same image always gives the same line
    i = rng.integers(0, U.size, (_RANSAC_HYPOTHESES, 2))
    du = U[i[:, 1]] - U[i[:, 0]]
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = (V[i[:, 1]] - V[i[:, 0]]) / du
    good = (np.abs(du) >= 4 * _BIN_COLUMNS) & (np.abs(slope) <= max_slope)
    if not good.any():
        raise PerceptionError("no_edge", "no edge within the allowed angle")
    slope, i = slope[good], i[good]
    icpt = V[i[:, 0]] - slope * U[i[:, 0]]
    res = np.abs(V[None, :] - (icpt[:, None] + slope[:, None] * U[None, :]))
    cost = (np.minimum(res, _RANSAC_THRESHOLD_PX) ** 2).sum(axis=1)
    k = int(np.argmin(cost))
    inl = res[k] < _RANSAC_THRESHOLD_PX
    if inl.sum() < 4:
        raise PerceptionError("no_edge", "too few columns agree on one edge")
    b, a = np.polyfit(U[inl], V[inl], 1)
    return float(a), float(b), polarity


def _fine_points(
    img: np.ndarray, curve: tuple[float, float, float], polarity: int, sigma_px: float, half_px: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Per column with a peak: u and subpixel v of the derivative peak within ``half_px`` of the curve
    v = a + b u + c u^2; also the derivative of the row band searched (rows, columns) and its first row."""
    h, w = img.shape
    a, b, c = curve
    u = np.arange(w, dtype=float)
    v_line = a + b * u + c * u * u
    pad = int(math.ceil(half_px + 4.0 * sigma_px + 2.0))
    r0 = max(0, int(math.floor(v_line.min())) - pad)
    r1 = min(h, int(math.ceil(v_line.max())) + pad + 1)
    band = img[r0:r1]
    g = polarity * gaussian_filter1d(band, sigma_px, axis=0, order=1, mode="nearest")
    rows = np.arange(r0, r1, dtype=float)[:, None]
    near = np.abs(rows - v_line[None, :]) <= half_px
    masked = np.where(near, g, -np.inf)
    k = np.argmax(masked, axis=0)
    inside = (k > 0) & (k < g.shape[0] - 1)
    cols = np.flatnonzero(inside & np.isfinite(masked[k, np.arange(w)]))
    k = k[cols]
    gm, g0, gp = g[k - 1, cols], g[k, cols], g[k + 1, cols]
    is_peak = (g0 >= gm) & (g0 >= gp) & (g0 > 0)
    cols, k, gm, g0, gp = cols[is_peak], k[is_peak], gm[is_peak], g0[is_peak], gp[is_peak]
    v = r0 + k + gaussian_offset(gm, g0, gp)
    return cols.astype(float), v, g, r0


def _trimmed_curve(u: np.ndarray, v: np.ndarray) -> tuple[tuple[float, float, float], np.ndarray]:
    """Least-squares v = a + b u + c u^2 with iterative 3-sigma (robust) trimming; ((a, b, c), inliers)."""
    inl = np.ones(u.size, bool)
    coef = (0.0, 0.0, 0.0)
    for _ in range(10):
        if inl.sum() < 4:
            raise PerceptionError("no_edge", "too few columns agree on one edge")
        c, b, a = np.polyfit(u[inl], v[inl], 2)
        coef = (float(a), float(b), float(c))
        res = v - (a + b * u + c * u * u)
        sigma = 1.4826 * float(np.median(np.abs(res[inl])))
        new = np.abs(res) < max(_TRIM_SIGMAS * sigma, _TRIM_FLOOR_PX)
        if np.array_equal(new, inl):
            break
        inl = new
    return coef, inl


def _edge_width_px(g: np.ndarray, r0: int, u: np.ndarray, v: np.ndarray) -> float | None:
    """Sigma (px) of the mean derivative peak across the inlier columns, aligned on their edge rows."""
    if u.size < 5:
        return None
    # Integer alignment is enough: the width, not the position, is wanted.
    offsets = np.arange(-12, 13)
    rows = np.rint(v).astype(int)[None, :] + offsets[:, None] - r0
    ok = (rows >= 0) & (rows < g.shape[0])
    cols = u.astype(int)[None, :].repeat(offsets.size, axis=0)
    prof = np.where(ok, g[np.clip(rows, 0, g.shape[0] - 1), cols], 0.0).mean(axis=1)
    k = int(np.argmax(prof))
    top = prof[k]
    lo = hi = k
    while lo > 0 and prof[lo - 1] > 0.5 * top:
        lo -= 1
    while hi < prof.size - 1 and prof[hi + 1] > 0.5 * top:
        hi += 1
    if hi - lo < 2 or not top > 0:
        return None
    curvature = np.polyfit(offsets[lo : hi + 1].astype(float), np.log(prof[lo : hi + 1]), 2)[0]
    # Integer alignment adds the variance of a uniform +-0.5 px jitter, 1/12 px^2.
    return float(math.sqrt(max(-0.5 / curvature - 1.0 / 12.0, 0.0))) if curvature < 0 else None


def measure_edge_angle(
    image: np.ndarray,
    roi: Roi | None = None,
    *,
    polarity: Polarity = "any",
    max_angle_deg: float = 10.0,
) -> EdgeFit:
    """Measure the dominant nearly horizontal straight edge: its angle in degrees and position in px.

    The angle is from the image u axis, positive toward +v (atan(dv/du)); edges steeper than
    ``max_angle_deg`` are not considered. ``roi`` = (u0, v0, u1, v1) restricts the search; results are
    in full-image coordinates. ``polarity`` "dark_below" (a back-lit body under its top edge),
    "bright_below" or "any" (the stronger). Raises PerceptionError "no_edge" when there is none and
    "too_few_inliers" when less than a quarter of the columns agree on the line.
    """
    if polarity not in _POLARITY:
        raise ValueError(f"polarity must be one of {sorted(_POLARITY)}, got {polarity!r}")
    if not 0.0 < max_angle_deg < 45.0:
        raise ValueError(f"max_angle_deg must be in (0, 45), got {max_angle_deg}")
    full = as_float_image(image)
    img, (u0, v0) = crop(full, roi)
    max_slope = math.tan(math.radians(max_angle_deg))
    a, b, pol = _coarse_line(img, _POLARITY[polarity], max_slope)
    curve = (a, b, 0.0)
    sigma = _FIRST_SIGMA_PX
    inl = np.zeros(0, bool)
    u = v = np.zeros(0)
    for pass_no in range(2):
        u, v, g, r0 = _fine_points(img, curve, pol, sigma, _SEARCH_HALF_PX if pass_no == 0 else 2.5)
        if u.size < 4:
            raise PerceptionError("no_edge", "no edge points near the coarse line")
        curve, inl = _trimmed_curve(u, v)
        if pass_no == 0:
            width = _edge_width_px(g, r0, u[inl], v[inl])
            if width is not None:
                sigma = float(np.clip(math.sqrt(max(width**2 - sigma**2, 0.0)), _MIN_SIGMA_PX, _MAX_SIGMA_PX))
    share = inl.sum() / img.shape[1]
    if share < _MIN_COLUMN_SHARE:
        raise PerceptionError(
            "too_few_inliers",
            f"only {share:.0%} of the columns agree on the edge (need {_MIN_COLUMN_SHARE:.0%})",
        )
    a, b, c = curve
    res = v[inl] - (a + b * u[inl] + c * u[inl] ** 2)
    centre_u = (full.shape[1] - 1) / 2.0 - u0  # the full image's centre column, in ROI coordinates
    return EdgeFit(
        angle_deg=math.degrees(math.atan(b + 2.0 * c * centre_u)),
        rms_px=math.sqrt(float(np.mean(res**2))),
        offset_px=a + b * centre_u + c * centre_u**2 + v0,
        n_points=int(inl.sum()),
        curvature_per_px=c,
    )
