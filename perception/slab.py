"""The thickness of a thin slab (part A) from a back-lit side view, in pixels.

A hovers over B: in a front or side view its silhouette is a thin dark band above B's dark body, with the
sucker that holds it rising from the band's middle to the frame's top. The band's top and bottom edges are
the envelope of the tilted disc (devices.sim.side_slab explains the optics): in the column at lateral distance
x from A's centre the band is the slab's thickness plus 2 k sqrt(R^2 - x^2), k the disc's tilt toward the
camera (rad), R A's lateral half-extent, and a tilt across the view slants both edges alike. So per column,
with v down and u the column,

    top(u)    = a_top    + b (u - u_ref) - k G(u - u_c - d),     G(x) = sqrt(R^2 - x^2),
    bottom(u) = a_bottom + b (u - u_ref) + k G(u - u_c),

where d = (a_bottom - a_top) b is the upper face's lateral shift on a slanted slab. The thickness is the
band's height where the envelope vanishes, perpendicular to the edges: (a_bottom - a_top) / sqrt(1 + b^2),
and divided by sqrt(1 - k^2) for the disc's tilt toward the camera (its faces seen at that angle).

Pipeline: per column from the top, the first dark run is A's band (or, where it starts at the top row, the
sucker's column); the band ends at its strongest dark-to-bright step, which need not climb back to the
background where B's blurred far rim rises close under A. The band's two lateral ends, where the frame shows
them, are located to sub-pixel across its middle rows; they pin u_c and R. The top and bottom edges are
located per column to sub-pixel (the peak of the vertical derivative of Gaussian, interpolated on its
logarithm; along a column a slanted edge's crossing is exact, its profile only wider by 1 / cos of the
slope), then the model above is fitted: a search over u_c with R nominal, then Gauss-Newton on (a_top,
a_bottom, b, k, u_c, R) with the ends' columns and R's tolerance as further observations, trimming edge points
beyond 3 robust sigmas. The standard error counts the residuals' correlation along the edges (the roughness
of A's faces). Coordinates are full-image px, (u, v) = (column, row), v down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from perception.errors import PerceptionError
from perception.image_input import Roi, as_float_image, crop
from perception.subpixel import gaussian_offset

DERIVATIVE_SIGMA_PX = 1.0
"""Gaussian scale of the vertical derivative the edges are located on, px."""
SEARCH_HALF_PX = 4
"""An edge is looked for this many rows either side of the band's first and last dark row."""
SUCKER_MARGIN_PX = 12
"""Columns this close to the sucker's are left out: its blurred side darkens the background over A there."""
END_SHARE = 0.97
"""Columns within this share of R from A's centre are used: nearer its ends the envelope turns steeply."""
CENTRE_SEARCH_PX = 40
"""The first pass looks for A's centre column this far either side of the sucker's middle ..."""
TIP_CENTRE_SEARCH_PX = 5
"""... or this far from where the band's ends put it (R nominal)."""
TRIM_SIGMAS = 3.0
TRIM_FLOOR_PX = 0.1
TIP_BORDER_PX = 10
"""A band end this close to the frame's side is taken for the frame cutting A off, not for A's end."""
TIP_ROWS_INSET_PX = 3
"""The band's end is located on its rows this far inside its top and bottom edges (its corners round off)."""
CORRELATION_BLOCK_PX = 16
"""Columns per block when judging how correlated the edges' residuals are."""
MIN_COLUMNS = 40
"""Fewer fitted columns than this: no slab (a band this short cannot tell the thickness from the tilt)."""


@dataclass(frozen=True)
class SlabFit:
    """A slab's thickness in one side view.

    thickness_px: the slab's thickness perpendicular to its edges, the envelope of its tilt removed, px.
    thickness_sigma_px: its standard error from the fit's residuals, px.
    tilt_rad: k, the disc's tilt toward the camera (the envelope's growth per px of half-chord), rad.
    slope: b, the edges' dv/du (the tilt across the view).
    centre_u_px: u_c, the column of A's centre; radius_px: R, A's lateral half-extent, px.
    top_v_px: the top edge's row at u_c, envelope removed, px.
    columns: columns used in the fit (beside the sucker), of `columns_found` band columns.
    columns_left, columns_right: of them, left and right of A's centre.
    rms_px: rms of the edge rows about the fit, px.
    edge_sigma_px: the edges' blur (Gaussian sigma) measured from their derivative peaks, px.
    ends: how many of the band's two lateral ends were in the frame and located (they pin u_c and R).
    """

    thickness_px: float
    thickness_sigma_px: float
    tilt_rad: float
    slope: float
    centre_u_px: float
    radius_px: float
    top_v_px: float
    columns: int
    columns_found: int
    columns_left: int
    columns_right: int
    rms_px: float
    edge_sigma_px: float
    ends: int


@dataclass(frozen=True)
class _Tip:
    """One of the band's lateral ends where it is in the frame: its column (px) and standard error (px)."""

    side: str  # "left" or "right"
    u_px: float
    sigma_px: float


@dataclass(frozen=True)
class _Band:
    """The band's columns and, per column, its first dark row and the row of its bottom edge (the strongest
    dark-to-bright step below), and the sucker's columns, from the thresholded image."""

    columns: np.ndarray
    first_dark: np.ndarray
    last_dark: np.ndarray
    sucker: np.ndarray
    contrast: float


def _find_band(img: np.ndarray, max_height_px: float) -> _Band:
    """Per column from the top: the first dark run is A's band, or the sucker's where it starts at the top
    row. The band ends at its bottom edge, a dark-to-bright step: where B's edge rises close under A (B's far
    rim, blurred by the lens focused on A) the band need not reach the background again, so its end is the
    strongest rise below its top, taken if it climbs a third of the way back to the background."""
    h, w = img.shape
    smooth = gaussian_filter1d(gaussian_filter1d(img, 1.0, axis=0), 1.0, axis=1)
    bright, dark_level = np.percentile(smooth, 95), np.percentile(smooth, 2)
    contrast = bright - dark_level
    if contrast < 20.0:
        raise PerceptionError("no_slab", f"no silhouette in the image (contrast {contrast:.0f} levels)")
    dark = smooth < dark_level + 0.5 * contrast
    has_dark = dark.any(axis=0)
    first = np.where(has_dark, np.argmax(dark, axis=0), h)
    sucker = np.flatnonzero(has_dark & (first == 0))
    candidates = np.flatnonzero(has_dark & (first > 0) & (first < h - 4))
    reach = int(math.ceil(max_height_px)) + 2
    rows = first[candidates][None, :] + np.arange(2, reach + 1)[:, None]
    inside = rows < h - 1
    rows = np.clip(rows, 0, h - 1)
    # The rise below each row (over 3 rows) and the level it climbs to.
    level = smooth[rows, candidates[None, :]]
    after = smooth[np.clip(rows + 3, 0, h - 1), candidates[None, :]]
    rise = np.where(inside, after - level, -np.inf)
    k = np.argmax(rise, axis=0)
    climbs = rise[k, np.arange(candidates.size)] >= contrast / 3.0
    last = rows[k, np.arange(candidates.size)] + 1
    height = last - first[candidates] + 1
    band = climbs & (height >= 3) & (height <= max_height_px)
    return _Band(candidates[band], first[candidates][band], last[band], sucker, float(contrast))


def _edge_rows(g: np.ndarray, r0: int, cols: np.ndarray, guess: np.ndarray, sign: float,
               ) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel rows of the peak of `sign * g` near rows `guess` in columns `cols`: (rows, found mask)."""
    offsets = np.arange(-SEARCH_HALF_PX, SEARCH_HALF_PX + 1)
    r = guess[None, :] + offsets[:, None] - r0
    ok = (r >= 1) & (r < g.shape[0] - 1)
    vals = np.where(ok, sign * g[np.clip(r, 0, g.shape[0] - 1), cols[None, :]], -np.inf)
    k = np.argmax(vals, axis=0)
    rk = r[k, np.arange(cols.size)]
    inner = (rk >= 1) & (rk < g.shape[0] - 1)
    rk = np.clip(rk, 1, g.shape[0] - 2)
    ym, y0, yp = (sign * g[rk + d, cols] for d in (-1, 0, 1))
    found = inner & (y0 > 0) & (y0 >= ym) & (y0 >= yp)
    return r0 + rk + gaussian_offset(ym, y0, yp), found


def _edge_sigma(g: np.ndarray, r0: int, cols: np.ndarray, rows: np.ndarray, sign: float) -> float:
    """Gaussian sigma (px) of the edges' mean derivative profile, aligned on their rows, less the filter's."""
    offsets = np.arange(-5, 6)
    r = np.rint(rows).astype(int)[None, :] + offsets[:, None] - r0
    r = np.clip(r, 0, g.shape[0] - 1)
    prof = (sign * g[r, cols[None, :]]).mean(axis=1)
    k = int(np.argmax(prof))
    lo, hi = max(k - 2, 0), min(k + 3, prof.size)
    seg = prof[lo:hi]
    if seg.size < 3 or np.any(seg <= 0.0):
        return math.inf
    curvature = np.polyfit(offsets[lo:hi].astype(float), np.log(seg), 2)[0]
    if curvature >= 0.0:
        return math.inf
    total = -0.5 / curvature - 1.0 / 12.0 - DERIVATIVE_SIGMA_PX**2
    return math.sqrt(max(total, 0.0))


def _design(u: np.ndarray, is_top: np.ndarray, centre: float, radius: float, shift: float, u_ref: float,
            ) -> np.ndarray:
    """Columns of the linear model in (a_top, a_bottom, b, k) for edge points at `u` (top or bottom)."""
    x = u - centre - np.where(is_top, shift, 0.0)
    env = np.sqrt(np.maximum(radius * radius - x * x, 0.0))
    return np.stack([is_top.astype(float), (~is_top).astype(float), u - u_ref,
                     np.where(is_top, -env, env)], axis=1)


def _jacobian(p: np.ndarray, u: np.ndarray, is_top: np.ndarray, u_ref: float) -> tuple[np.ndarray, np.ndarray]:
    """(model rows, Jacobian (n, 6)) of the edge model at parameters p = (a_top, a_bottom, b, k, u_c, R)."""
    shift = (p[1] - p[0]) * p[2]
    a = _design(u, is_top, p[4], p[5], shift, u_ref)
    x = u - p[4] - np.where(is_top, shift, 0.0)
    env = np.sqrt(np.maximum(p[5] ** 2 - x * x, 1e-9))
    sign = np.where(is_top, -1.0, 1.0)
    return a @ p[:4], np.column_stack([a, sign * p[3] * x / env, sign * p[3] * p[5] / env])


def _tip_rows(p: np.ndarray, tips: list[_Tip]) -> tuple[np.ndarray, np.ndarray]:
    """(weighted residuals, weighted Jacobian rows) of the band's measured ends at parameters p: the lower
    face's lateral extreme u_c -+ R, the upper face's beyond it by its shift where that is outward."""
    shift = (p[1] - p[0]) * p[2]
    res, rows = [], []
    for tip in tips:
        sign = -1.0 if tip.side == "left" else 1.0
        outward = min(shift, 0.0) if tip.side == "left" else max(shift, 0.0)
        res.append((tip.u_px - (p[4] + sign * p[5] + outward)) / tip.sigma_px)
        rows.append(np.array([0.0, 0.0, 0.0, 0.0, 1.0, sign]) / tip.sigma_px)
    return np.array(res), np.array(rows).reshape(-1, 6)


def _correlation_inflation(u: np.ndarray, res: np.ndarray, block_px: int) -> float:
    """How much more the mean of `res` (residuals along columns `u`) varies than white noise would: the
    variance of block means of `block_px` columns over the white expectation (at least 1)."""
    blocks = np.floor(u / block_px)
    _, inverse, counts = np.unique(blocks, return_inverse=True, return_counts=True)
    full = counts >= block_px // 2
    if full.sum() < 4:
        return 1.0
    means = np.bincount(inverse, weights=res)[full] / counts[full]
    white = float(np.mean(res**2))
    if white <= 0.0:
        return 1.0
    return max(1.0, float(np.mean(means**2 * counts[full])) / white)


def _fit(u: np.ndarray, v: np.ndarray, is_top: np.ndarray, centre0: float, radius0: float,
         radius_tolerance_px: float, tips: list[_Tip] | None = None, search_px: float = CENTRE_SEARCH_PX,
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    """Robust fit of p = (a_top, a_bottom, b, k, u_c, R) to edge rows `v` at columns `u` (and the band's
    measured ends `tips`): (p, its covariance (6, 6), inlier mask, rms px, u_ref)."""
    tips = tips or []
    u_ref = float(np.mean(u))
    # First pass: u_c on a grid (R nominal), the linear parameters solved for each.
    best: tuple[float, np.ndarray] | None = None
    for centre in np.arange(centre0 - search_px, centre0 + search_px + 0.5, 1.0):
        a = _design(u, is_top, float(centre), radius0, 0.0, u_ref)
        coef, *_ = np.linalg.lstsq(a, v, rcond=None)
        cost = float(np.sum((v - a @ coef) ** 2))
        if best is None or cost < best[0]:
            best = (cost, np.array([*coef, centre, radius0]))
    assert best is not None
    p = best[1]
    # A slab slanted across the view shows its rim's lateral half-extent shortened by the cosine of the tilt.
    radius0 = radius0 / math.sqrt(1.0 + float(p[2]) ** 2)
    prior = 1.0 / radius_tolerance_px
    keep = np.ones(u.size, bool)
    for _ in range(12):
        for _ in range(20):  # Gauss-Newton on the kept points, R held near its nominal value by the prior
            model, jac = _jacobian(p, u[keep], is_top[keep], u_ref)
            tip_res, tip_jac = _tip_rows(p, tips)
            jac_all = np.vstack([jac, tip_jac, [0.0, 0.0, 0.0, 0.0, 0.0, prior]])
            res_all = np.concatenate([v[keep] - model, tip_res, [(radius0 - p[5]) * prior]])
            step, *_ = np.linalg.lstsq(jac_all, res_all, rcond=None)
            p = p + step
            if np.max(np.abs(step)) < 1e-7:
                break
        res = v - _jacobian(p, u, is_top, u_ref)[0]
        sigma = 1.4826 * float(np.median(np.abs(res[keep])))
        new = np.abs(res) < max(TRIM_SIGMAS * sigma, TRIM_FLOOR_PX)
        if np.array_equal(new, keep) or new.sum() < 2 * MIN_COLUMNS:
            break
        keep = new
    model, jac = _jacobian(p, u[keep], is_top[keep], u_ref)
    res = v[keep] - model
    rms = math.sqrt(float(np.mean(res**2)))
    # The residuals are not white (the roughness of A's faces wiggles an edge over tens of columns): the
    # edges' weight is divided by how much their block means vary beyond white noise.
    inflation = max(_correlation_inflation(u[keep][edge], res[edge], CORRELATION_BLOCK_PX)
                    for edge in (is_top[keep], ~is_top[keep]))
    resid_var = inflation * float(np.sum(res**2)) / max(int(keep.sum()) - 6, 1)
    _, tip_jac = _tip_rows(p, tips)
    info = jac.T @ jac / max(resid_var, 1e-12) + tip_jac.T @ tip_jac
    info[5, 5] += prior * prior
    try:
        cov = np.linalg.inv(info)
    except np.linalg.LinAlgError:
        cov = np.full((6, 6), np.inf)
    return p, cov, keep, rms, u_ref


def _measure_tip(img: np.ndarray, band: _Band, side: str) -> _Tip | None:
    """The sub-pixel column of the band's `side` end, from the horizontal derivative of the band's middle
    rows there; None where the band runs to the frame's side (A cut off) or its end shows no clear edge."""
    h, w = img.shape
    cols = band.columns
    end = int(cols[0]) if side == "left" else int(cols[-1])
    if end < TIP_BORDER_PX or end > w - 1 - TIP_BORDER_PX:
        return None
    inner = (cols >= end) & (cols <= end + 10) if side == "left" else (cols <= end) & (cols >= end - 10)
    if inner.sum() < 5:
        return None
    r0 = int(np.median(band.first_dark[inner])) + TIP_ROWS_INSET_PX
    r1 = int(np.median(band.last_dark[inner])) - TIP_ROWS_INSET_PX + 1
    if r1 - r0 < 2:
        return None
    c0, c1 = max(0, end - 12), min(w, end + 13)
    profile = img[r0:r1, c0:c1].mean(axis=0)
    g = gaussian_filter1d(profile, DERIVATIVE_SIGMA_PX, order=1, mode="nearest")
    sign = -1.0 if side == "left" else 1.0  # going right: into the band (darker) at its left end
    k = int(np.argmax(sign * g))
    if not 0 < k < g.size - 1 or sign * g[k] <= 0.0:
        return None
    offset = float(gaussian_offset(sign * g[k - 1], sign * g[k], sign * g[k + 1]))
    # A true end goes from the band's dark to the background across it; where the band only dips under B's
    # blurred edge, its rows stay dark beyond.
    inside = img[r0:r1, end + 5:end + 12] if side == "left" else img[r0:r1, max(0, end - 11):max(0, end - 4)]
    outside = img[r0:r1, max(0, end - 11):max(0, end - 4)] if side == "left" else img[r0:r1, end + 5:end + 12]
    if inside.shape[1] < 3 or outside.shape[1] < 3 or float(outside.mean() - inside.mean()) < 0.6 * band.contrast:
        return None
    # The edge's noise: the image noise (from the band's dark middle) over the derivative's peak, per row.
    noise = float(np.std(np.diff(inside, axis=1))) / math.sqrt(2.0)
    sigma = max(0.05, 1.5 * noise / (sign * g[k]) / math.sqrt(r1 - r0))
    return _Tip(side, c0 + k + offset, sigma)


def measure_slab(image: np.ndarray, radius_px: float, *, radius_tolerance_px: float = 3.0,
                 max_height_px: float = 80.0, roi: Roi | None = None) -> SlabFit:
    """The thickness (px, perpendicular to its edges) of the slab hovering over B in a back-lit side view.

    radius_px: A's nominal outer radius in the view's pixels; radius_tolerance_px: how far its true one may
    be from it (the fit holds R near it by this). max_height_px: the tallest band taken for A (thickness
    plus the envelope of its tilt). `roi` = (u0, v0, u1, v1) restricts the search; results are in full-image
    coordinates. Raises PerceptionError "no_slab" when no band is found on both sides of the sucker, or on one
    side with its end in the frame (A out of the field, hidden by B's edge, inside B's counterbore, or no
    sucker above a band), "too_few_columns" when too few columns give both edges.
    """
    if not radius_px > 0.0 or not radius_tolerance_px > 0.0:
        raise ValueError(f"Expected positive radius_px and radius_tolerance_px, got {radius_px!r}, "
                         f"{radius_tolerance_px!r}")
    full = as_float_image(image)
    img, (u0, v0) = crop(full, roi)
    band = _find_band(img, max_height_px)
    if band.columns.size < MIN_COLUMNS:
        raise PerceptionError("no_slab", f"no thin dark band above B ({band.columns.size} columns)")
    if band.sucker.size == 0:
        raise PerceptionError("no_slab", "a dark band without the sucker above it: not A on its sucker")
    # The sucker's columns: the longest contiguous run of them; A's centre is near its middle, and where the
    # band's ends are in the frame, R from them.
    runs = np.split(band.sucker, np.flatnonzero(np.diff(band.sucker) > 1) + 1)
    sucker = max(runs, key=len)
    tips = {side: tip for side in ("left", "right") if (tip := _measure_tip(img, band, side)) is not None}
    if "left" in tips and "right" in tips:
        centre0, search_px = 0.5 * (tips["left"].u_px + tips["right"].u_px), TIP_CENTRE_SEARCH_PX
    elif tips:
        tip = next(iter(tips.values()))
        centre0 = tip.u_px + (radius_px if tip.side == "left" else -radius_px)
        search_px = TIP_CENTRE_SEARCH_PX
    else:
        centre0, search_px = 0.5 * (float(sucker[0]) + float(sucker[-1])), CENTRE_SEARCH_PX
    cols, first, last = band.columns, band.first_dark, band.last_dark
    near_sucker = (cols > sucker[0] - SUCKER_MARGIN_PX) & (cols < sucker[-1] + SUCKER_MARGIN_PX)
    use = ~near_sucker & (np.abs(cols - centre0) < END_SHARE * radius_px)
    use &= (cols > 1) & (cols < img.shape[1] - 2)
    cols, first, last = cols[use], first[use], last[use]
    sides = {side for side, mask in (("left", cols < centre0), ("right", cols > centre0)) if mask.sum() >= 10}
    # One side alone tells the thickness from the tilt only with its own end in the frame (that pins the
    # centre and the radius together where that side's envelope is least sensitive to them).
    if cols.size < MIN_COLUMNS or not (len(sides) == 2 or (len(sides) == 1 and sides <= set(tips))):
        raise PerceptionError("no_slab", f"A's band is seen on {' and '.join(sorted(sides)) or 'neither'} side of "
                              f"the sucker ({cols.size} columns, ends seen: {', '.join(sorted(tips)) or 'none'})")
    r0 = max(0, int(first.min()) - SEARCH_HALF_PX - 4)
    r1 = min(img.shape[0], int(last.max()) + SEARCH_HALF_PX + 5)
    g = gaussian_filter1d(img[r0:r1], DERIVATIVE_SIGMA_PX, axis=0, order=1, mode="nearest")
    top, top_ok = _edge_rows(g, r0, cols, first, -1.0)
    bottom, bottom_ok = _edge_rows(g, r0, cols, last, 1.0)
    ok = top_ok & bottom_ok & (bottom - top > 2.0)
    cols, top, bottom = cols[ok], top[ok], bottom[ok]
    if cols.size < MIN_COLUMNS:
        raise PerceptionError("too_few_columns", f"only {cols.size} columns show both of A's edges")
    u = np.concatenate([cols, cols]).astype(float)
    v = np.concatenate([top, bottom])
    is_top = np.concatenate([np.ones(cols.size, bool), np.zeros(cols.size, bool)])
    p, cov, keep, rms, u_ref = _fit(u, v, is_top, centre0, radius_px, radius_tolerance_px, list(tips.values()),
                                    search_px)
    a_top, a_bottom, b, k, centre, radius = (float(x) for x in p)
    used = keep[: cols.size] & keep[cols.size:]
    if used.sum() < MIN_COLUMNS:
        raise PerceptionError("too_few_columns", f"only {int(used.sum())} columns agree on A's edges")
    root = math.sqrt(1.0 + b * b) * math.sqrt(max(1.0 - k * k, 1e-12))
    thickness = (a_bottom - a_top) / root
    var = cov[0, 0] + cov[1, 1] - 2.0 * cov[0, 1]
    sigma = math.sqrt(var) / root if math.isfinite(var) and var >= 0.0 else math.inf
    blur = max(_edge_sigma(g, r0, cols[used], top[used], -1.0), _edge_sigma(g, r0, cols[used], bottom[used], 1.0))
    return SlabFit(
        thickness_px=thickness, thickness_sigma_px=sigma, tilt_rad=k, slope=b, centre_u_px=centre + u0,
        radius_px=radius, top_v_px=a_top + b * (centre - u_ref) + v0, columns=int(used.sum()),
        columns_found=int(band.columns.size), columns_left=int((used & (cols < centre)).sum()),
        columns_right=int((used & (cols > centre)).sum()), rms_px=rms, edge_sigma_px=blur, ends=len(tips),
    )
