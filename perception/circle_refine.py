"""Refinement of a circle's edge where a second, concentric-ish edge lies close on its dark side.

The case it is for: ring A over B. A (bright, in focus) hides what lies under it; through A's hole the
camera sees B's floor as a crescent and B's hole rim a few px inside A's inner rim, blurred; around A's
outer rim B's counterbore rim runs a few px outside. Within ~3 blur sigmas the two edges merge into one
derivative peak, which the ray edge finder of `radial_edges` then puts between them (up to ~0.6 px off,
varying around the circle, so the centre is pulled by up to half a px).

The remedy is a model of what the camera sees, fitted to the ray profiles of the whole circle at once:
the bright part's edge occludes the scene beyond it,

    I(r, theta) = g(theta) * (D + alpha * (L_bright - D)),   D = L_far + (L_near - L_far) * beta,

alpha = Phi(x_A / s_A) the bright part's coverage, beta = Phi(x_B / s_B) the dark-side scene's second
edge, x the distance toward the bright side from either circle, g = 1 + g_u cos(theta) + g_v sin(theta) the
illumination's slope. Both circles have their own centre, radius and blur. Levenberg-Marquardt on the
13 parameters over 120 rays (3 deg sectors), float32; a few ms. Used by `circles.measure_circle`.

Steps: ray profiles around the caller's circle, 20 px into the dark side and 6 px (or 3 blur sigmas)
into the bright side; rays whose bright side is off the smooth level around the circle (a stain on the
part) are left out. A second edge is looked for by its own derivative peaks where it stands clear of
the first (which gives its circle as a start) and, merged into the first, by the first angular harmonic
of the merged peak's width (which gives the side it is on). Each start is fitted, rays the model does
not explain dropped and the fit redone; the result must be credible (levels within the profiles',
the occluding part the brightest, a real second step, A within 2 px of the caller's circle) and a
merged second edge must also lower the cost of the one-edge model by far more than noise would.
Otherwise there is no second edge to model, and the caller keeps its own measurement.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from perception.circle_fit import fit_circle_algebraic
from perception.radial_edges import ray_profiles

_TANH_SCALE = math.sqrt(2.0 / math.pi)
_TANH_CUBIC = 0.044715
# Parameter vector: A's centre offset from the sampling centre (u, v), radius, blur; B's likewise;
# levels bright (A), near (B's side toward A) and far; illumination slope (u, v).
_AU, _AV, _AR, _AS, _BU, _BV, _BR, _BS, _LA, _LN, _LF, _GU, _GV = range(13)
_N_PARAMS = 13
_GEOMETRY = [_AU, _AV, _AR, _BU, _BV, _BR]
_ALL = np.arange(_N_PARAMS)
# The one-edge model: the second edge parked beyond the window, its near level the dark side's.
_ONE_EDGE = np.array([_AU, _AV, _AR, _AS, _LA, _LF, _GU, _GV])

# Rays of the model fit (each averages the sub-rays of a 3 deg sector) and sampling along them, px.
FIT_RAYS = 120
FIT_STEP_PX = 0.5
# The window along each ray: this far into the dark side (room for a second edge up to ~10 px away plus
# its blur and a stretch of its far level) and into the bright side, px.
DARK_REACH_PX = 20.0
BRIGHT_REACH_PX = 6.0
_MIN_RAYS = 24
# Sub-rays averaged per model ray at most: beyond ~8 the noise is already far below the model's needs.
_MAX_SUB_RAYS = 8
_FINE_REACH_PX = 6.0
_MAX_ITERATIONS = 25
_ONE_EDGE_ITERATIONS = 8
_REFIT_ITERATIONS = 10
_MIN_BLUR_PX = 0.25
_MAX_SECOND_BLUR_PX = 8.0
# A second edge is looked for by its derivative peaks, this many noise sigmas and this share of the first
# edge's peak strong, ...
_PEAK_SNR = 8.0
_PEAK_SHARE = 0.1
# ... or, merged into the first, by the first angular harmonic of the peak's width (lone edges: < 5) or of
# its area over its height (< 25 with a few stains). Stains not caught by the bright-side test can
# exceed both; the gain test below then refuses the second edge.
_MERGE_SIGNIFICANCE = 6.0
_MERGE_AREA_SIGNIFICANCE = 25.0
_MERGED_START_PX = 1.5
_COAXIAL_START_PX = 0.6  # a coaxial second edge starts this far inside the first (toward the dark side)
# Rays whose residual RMS exceeds this many times the median are dropped and the fit redone.
_RAY_RMS_FACTOR = 2.0
# A ray whose bright side is darker (or brighter) than the smooth level around the circle by this share
# of that level (or 5 robust sigmas, if more) is left out: a stain.
_STAIN_SHARE = 0.03
# The two-edge model must lower the cost below the one-edge model's by this many residual variances
# (single edges with stains: < 70; a second edge even 0.5 px from the first: > 400).
_MIN_GAIN = 200.0
# A fit whose residual RMS is within this factor of the profiles' noise needs no other start.
_GOOD_FIT = 1.3
# Credibility: A may move this far from the caller's circle, px; the second step must be this share of
# the whole contrast.
_MAX_SHIFT_PX = 2.0
_MIN_SECOND_STEP = 0.08


@dataclass(frozen=True)
class TwoEdgeFit:
    """The occluding (bright-side) circle and the second edge behind it, from the intensity model.

    center_px, radius_px, blur_px: the bright part's circle, in the coordinates of the image passed.
    second_center_px, second_radius_px, second_blur_px: the dark-side edge's circle.
    levels: (bright, near, far) grey levels: the bright part, the dark side between the two edges,
    and beyond the second. rms: RMS residual of the model, grey levels. n_rays: rays used (of FIT_RAYS).
    """

    center_px: tuple[float, float]
    radius_px: float
    blur_px: float
    second_center_px: tuple[float, float]
    second_radius_px: float
    second_blur_px: float
    levels: tuple[float, float, float]
    rms: float
    n_rays: int


def _edge(z: np.ndarray, derivative: bool) -> tuple[np.ndarray, np.ndarray]:
    """The Gaussian edge profile Phi(z) and, if asked, its derivative, by the tanh approximation
    0.5 (1 + tanh(sqrt(2 / pi) (z + 0.044715 z^3))): within 2e-4 of Phi, odd about 0 like it (so no
    bias of the edge's position), and ~4x faster than scipy's ndtr with exp; the derivative is the
    approximation's own, so the Jacobian stays exact for the model evaluated."""
    z2 = z * z
    u = z2 * _TANH_CUBIC
    u += 1.0
    u *= z
    u *= _TANH_SCALE
    t = np.tanh(u, out=u)
    cdf = t + 1.0
    cdf *= 0.5
    if not derivative:
        return cdf, cdf
    pdf = t * t
    np.subtract(1.0, pdf, out=pdf)
    z2 *= 3.0 * _TANH_CUBIC
    z2 += 1.0
    pdf *= z2
    pdf *= 0.5 * _TANH_SCALE
    return cdf, pdf


def _rho(eu: float, ev: float, radius: float, nu: np.ndarray, nv: np.ndarray) -> tuple[np.ndarray, ...]:
    """Distance along unit rays (nu, nv) from the origin to a circle centred at (eu, ev), and its partial
    derivatives with respect to eu, ev and the radius."""
    c = eu * nv - ev * nu
    q = np.sqrt(np.maximum(radius * radius - c * c, 1e-6))
    return eu * nu + ev * nv + q, nu - c * nv / q, nv + c * nu / q, radius / q


class _Model:
    """The occluding-edge model on ray profiles ``y`` (rays, samples) at angles ``theta`` and radii ``r``
    (samples,) from the sampling centre. float32 throughout: the model is evaluated ~20 times a fit."""

    def __init__(self, y: np.ndarray, theta: np.ndarray, r: np.ndarray, polarity: int) -> None:
        self.y = y.astype(np.float32)
        self.nu = np.cos(theta).astype(np.float32)[:, None]
        self.nv = np.sin(theta).astype(np.float32)[:, None]
        self.r = r.astype(np.float32)[None, :]
        self.pol = float(polarity)
        self.one_edge = False  # True: no second edge (beta = 0: the dark side is at the far level)

    def residual(self, params: np.ndarray, jacobian: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """The residual y - model (rays, samples) and, if asked, the model's Jacobian (13, rays * samples)
        with respect to the parameters (Gauss-Newton steps solve J J^T dp = J res). Written for speed:
        per-ray factors (rays, 1) first, each full-size product once, in place."""
        nu, nv, r, pol = self.nu, self.nv, self.r, self.pol
        p = [float(v) for v in params]  # Python floats keep the arrays float32
        rho_a, da_u, da_v, da_r = _rho(p[_AU], p[_AV], p[_AR], nu, nv)
        rho_b, db_u, db_v, db_r = _rho(p[_BU], p[_BV], p[_BR], nu, nv)
        za = r - rho_a
        za *= pol / p[_AS]
        zb = r - rho_b
        zb *= pol / p[_BS]
        alpha, pdf_a = _edge(za, jacobian)
        step_b = p[_LN] - p[_LF]
        if self.one_edge:
            beta, pdf_b = np.zeros_like(zb), np.zeros_like(zb)
            dark = np.full_like(zb, p[_LF])
        else:
            beta, pdf_b = _edge(zb, jacobian)
            dark = beta * step_b
            dark += p[_LF]
        contrast = p[_LA] - dark  # (LA - D)
        inner = contrast * alpha
        inner += dark
        g = 1.0 + p[_GU] * nu + p[_GV] * nv
        res: np.ndarray = self.y - g * inner
        if not jacobian:
            return res, None
        J = np.empty((_N_PARAMS, *res.shape), np.float32)
        # d model / d rho_a = -pol g (LA - D) pdf(za) / s_a.
        amp_a = pdf_a
        amp_a *= contrast
        amp_a *= g * (1.0 / p[_AS])
        np.multiply(amp_a, -pol * da_u, out=J[_AU])
        np.multiply(amp_a, -pol * da_v, out=J[_AV])
        np.multiply(amp_a, -pol * da_r, out=J[_AR])
        np.multiply(amp_a, za, out=J[_AS])
        J[_AS] *= -1.0
        shadow = 1.0 - alpha
        shadow *= g
        amp_b = pdf_b
        amp_b *= shadow
        amp_b *= step_b / p[_BS]
        np.multiply(amp_b, -pol * db_u, out=J[_BU])
        np.multiply(amp_b, -pol * db_v, out=J[_BV])
        np.multiply(amp_b, -pol * db_r, out=J[_BR])
        np.multiply(amp_b, zb, out=J[_BS])
        J[_BS] *= -1.0
        np.multiply(alpha, g, out=J[_LA])
        np.multiply(shadow, beta, out=J[_LN])
        np.subtract(shadow, J[_LN], out=J[_LF])
        np.multiply(inner, nu, out=J[_GU])
        np.multiply(inner, nv, out=J[_GV])
        return res, J.reshape(_N_PARAMS, -1)


def _levenberg_marquardt(
    model: _Model, p0: np.ndarray, max_iterations: int, free: np.ndarray = _ALL
) -> tuple[np.ndarray, float]:
    """Least squares of the model's residual over the parameters ``free`` (indices), from ``p0``."""
    p = p0.copy()
    lam = 1e-3
    geometry = np.isin(free, _GEOMETRY)
    every = free.size == _N_PARAMS
    res, J = model.residual(p, True)
    assert J is not None
    J = J if every else J[free]
    cost = float(np.dot(res.ravel(), res.ravel()))
    for _ in range(max_iterations):
        H = (J @ J.T).astype(np.float64)
        grad = (J @ res.ravel()).astype(np.float64)
        scale = np.diag(H).copy() + 1e-12
        done = improved = False
        while lam < 1e8:
            try:
                step = np.linalg.solve(H + lam * np.diag(scale), grad)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            # A trust region on the geometry: no circle moves by more than a px per iteration.
            geo = float(np.abs(step[geometry]).max()) if geometry.any() else 0.0
            if geo > 1.0:
                step = step / geo
            trial = p.copy()
            trial[free] += step
            trial[_AS] = max(trial[_AS], _MIN_BLUR_PX)
            trial[_BS] = max(trial[_BS], _MIN_BLUR_PX)
            res_t, J_t = model.residual(trial, True)
            cost_t = float(np.dot(res_t.ravel(), res_t.ravel()))
            if np.isfinite(cost_t) and cost_t <= cost:
                # Converged: the cost no longer falls, or no circle moves by a thousandth of a px.
                done = cost - cost_t <= 1e-5 * cost or (geo if geometry.any() else 0.0) < 1e-3
                assert J_t is not None
                p, cost, res, J = trial, cost_t, res_t, J_t if every else J_t[free]
                lam = max(0.1 * lam, 1e-9)
                improved = True
                break
            lam *= 10.0
        if not improved or done:
            break
    return p, cost


def _derivative(prof: np.ndarray) -> np.ndarray:
    """Derivative along each ray toward the bright side, grey levels per px (Gaussian of 1 px)."""
    out: np.ndarray = gaussian_filter1d(prof, 1.0 / FIT_STEP_PX, axis=1, order=1, mode="nearest") / FIT_STEP_PX
    return out


def _second_edge_start(
    g: np.ndarray, theta: np.ndarray, x: np.ndarray, radius: float, polarity: int, blur_a: float
) -> tuple[float, float, float] | None:
    """(u, v, radius) of the second edge relative to the sampling centre, from the strongest derivative
    peak of each ray on the dark side that stands clear of the first edge's own flank; None when too
    few rays show one."""
    sigma = math.hypot(blur_a, 1.0)  # the first edge's derivative peak: its blur and the 1 px filter
    dark = (x >= -DARK_REACH_PX + 2.0) & (x <= -1.5 * sigma)
    if dark.sum() < 3:
        return None
    first = g[:, np.abs(x) <= 1.0].max(axis=1, keepdims=True)
    # What is left of the derivative once the first edge's Gaussian flank is taken off (either sign).
    flank = first * np.exp(-0.5 * (x[dark] / sigma) ** 2)
    gd = g[:, dark]
    excess = np.where(gd > 0, np.maximum(gd - flank, 0.0), gd)
    mag = np.abs(excess)
    # Noise from neighbouring rays' differences: the second edge moves slowly around the circle and cancels.
    noise = 1.4826 * float(np.median(np.abs(np.diff(gd, axis=0)))) / math.sqrt(2.0) + 1e-9
    k = np.argmax(mag, axis=1)
    rows = np.arange(gd.shape[0])
    inner = (k > 0) & (k < gd.shape[1] - 1)
    kc = np.clip(k, 1, gd.shape[1] - 2)
    local = inner & (mag[rows, kc] >= mag[rows, kc - 1]) & (mag[rows, kc] >= mag[rows, kc + 1])
    strong = local & (mag[rows, k] > max(_PEAK_SNR * noise, _PEAK_SHARE * float(np.median(first))))
    if strong.sum() < max(8, 0.08 * g.shape[0]):
        return None
    rb = radius + polarity * x[dark][k[strong]]
    pts = np.column_stack([np.cos(theta[strong]) * rb, np.sin(theta[strong]) * rb])
    try:
        circle = fit_circle_algebraic(pts)
        for _ in range(2):
            off = np.abs(np.hypot(pts[:, 0] - circle[0], pts[:, 1] - circle[1]) - circle[2])
            keep = off < 2.0
            if keep.sum() < 8:
                return None
            circle = fit_circle_algebraic(pts[keep])
    except ValueError:
        return None
    if abs(circle[2] - radius) > DARK_REACH_PX or math.hypot(circle[0], circle[1]) > DARK_REACH_PX:
        return None
    return circle


def _clean_bright_side(
    prof: np.ndarray, theta: np.ndarray, x: np.ndarray, blur_a: float, valid: np.ndarray
) -> np.ndarray:
    """Rays whose bright side (past the first edge's blur) is at the bright part's level, which varies
    only smoothly around the circle (illumination): a stain on the part darkens the rays it covers."""
    side = x >= 2.5 * blur_a + 0.5
    level = np.full(theta.shape, np.nan)
    level[valid] = np.median(prof[valid][:, side], axis=1)
    if valid.sum() < 3:
        return valid
    A = np.column_stack([np.ones_like(theta), np.cos(theta), np.sin(theta)])
    fit = np.full(theta.shape, float(np.median(level[valid])))  # robust start: stains are the minority
    ok = valid
    for _ in range(3):
        res = np.where(valid, level - fit, np.inf)
        spread = 1.4826 * float(np.median(np.abs(res[ok]))) + 1e-6
        ok = valid & (np.abs(res) <= max(5.0 * spread, _STAIN_SHARE * abs(float(np.median(fit)))))
        if ok.sum() < 3:
            return ok
        coef, *_ = np.linalg.lstsq(A[ok], level[ok], rcond=None)
        fit = A @ coef
    return ok


def _first_harmonic(values: np.ndarray, theta: np.ndarray) -> tuple[float, float]:
    """(significance, angle rad) of the first angular harmonic of per-ray ``values`` (rays in angle
    order): its amplitude over its standard error, the noise taken from neighbouring rays' differences
    (what varies slowly around the circle, the signal, cancels there)."""
    n = values.size
    h1 = 2.0 / n * complex(np.sum(values * np.exp(1j * theta)))
    noise = 1.4826 * float(np.median(np.abs(np.diff(values)))) / math.sqrt(2.0) + 1e-12
    return abs(h1) / (noise * math.sqrt(2.0 / n)), math.atan2(h1.imag, h1.real)


def _merged_side(g: np.ndarray, theta: np.ndarray, x: np.ndarray, blur_a: float) -> float | None:
    """Direction (rad) in which a second edge merges into the first from its dark side, or None.

    Where the second edge runs within ~2 blur sigmas of the first, the two derivative peaks merge into
    one lower, wider peak; its width (second moment, and area over height) then varies around the
    circle, widest where the second edge is closest on the dark side. A lone edge's width varies only
    with noise and the odd partly stained ray.
    """
    w = np.abs(x) <= 3.0 * math.hypot(blur_a, 1.0) + 2.0
    gw = np.clip(g[:, w], 0.0, None)
    m0 = gw.sum(axis=1) + 1e-12
    m1 = (gw * x[w]).sum(axis=1) / m0
    m2 = (gw * (x[w][None, :] - m1[:, None]) ** 2).sum(axis=1) / m0
    height = g[:, np.abs(x) <= 1.0].max(axis=1) + 1e-12
    z_width, angle = _first_harmonic(m2, theta)
    z_area, angle_area = _first_harmonic(m0 / height, theta)
    if z_width > _MERGE_SIGNIFICANCE:
        return angle
    return angle_area if z_area > _MERGE_AREA_SIGNIFICANCE else None


def _subset(model: _Model, rows: np.ndarray) -> _Model:
    return _Model(model.y[rows], np.arctan2(model.nv[rows, 0], model.nu[rows, 0]), model.r[0], int(model.pol))


def fit_two_edges(
    img: np.ndarray,
    circle: tuple[float, float, float],
    polarity: int,
    blur_px: float,
    ray_ok: np.ndarray | None = None,
    coaxial: bool = False,
) -> TwoEdgeFit | None:
    """Fit the occluding-edge model around ``circle`` = (u, v, radius) px of float32 ``img``.

    ``polarity`` +1: the circle's inside is dark (a hole), -1: its inside is bright. ``blur_px`` is a
    start for the circle's blur. ``ray_ok`` (bool, one per ray of the caller's even split of the
    circle, e.g. 360) marks rays whose edge agreed with the circle: others (a stain, the image border)
    are left out. ``coaxial``: a second edge is expected, possibly all but coaxial with the circle and
    merged into it all round (A centred over a hole of its own radius, where the fine-centre servo ends:
    the edge points are pulled by up to ~0.3 of the offset there); the model is then also started from a
    concentric second edge when neither test below sees one (one more fit when there is none). Returns None
    when no second edge is seen on the dark side or the model does not fit
    credibly; the caller keeps its own measurement then.
    """
    cu, cv, radius = circle
    blur_a = max(float(blur_px), 0.5)
    x = np.arange(-DARK_REACH_PX, max(BRIGHT_REACH_PX, 3.0 * blur_a + 2.0) + 1e-9, FIT_STEP_PX)
    radii = radius + polarity * x
    order = np.argsort(radii)
    prof, theta = ray_profiles(img, (cu, cv), radii[order], FIT_RAYS, radius, _MAX_SUB_RAYS)
    prof = prof[:, np.argsort(order)].astype(np.float64)
    keep = ~np.isnan(prof).any(axis=1)
    if ray_ok is not None and ray_ok.size:
        ok = np.asarray(ray_ok, bool)
        # Caller's ray i (centred at (i + 0.5) / n of the turn) falls in sector floor((i + 0.5) F / n).
        sector = ((np.arange(ok.size) + 0.5) * FIT_RAYS / ok.size).astype(int)
        bad = np.bincount(sector[~ok], minlength=FIT_RAYS)[:FIT_RAYS]
        keep &= bad == 0
    keep &= _clean_bright_side(prof, theta, x, blur_a, keep)
    if keep.sum() < _MIN_RAYS:
        return None
    prof, theta = prof[keep], theta[keep]
    g = _derivative(prof)
    start = _second_edge_start(g, theta, x, radius, polarity, blur_a)
    merged = _merged_side(g, theta, x, blur_a)
    if start is None and merged is None and not coaxial:
        return None
    bright_side = x >= 2.5 * blur_a + 1.0
    bright = float(np.median(prof[:, bright_side]))
    far = float(np.median(prof[:, x <= -DARK_REACH_PX + 3.0]))
    # The profiles' own noise, from neighbouring rays on the bright side (its slow variation cancels).
    noise = 1.4826 * float(np.median(np.abs(np.diff(prof[:, bright_side], axis=0)))) / math.sqrt(2.0)
    base = np.zeros(_N_PARAMS)
    base[_AR], base[_AS], base[_LA], base[_LF] = radius, blur_a, bright, far
    base[_BR], base[_BS], base[_LN] = radius, blur_a, far  # (no second edge: its step is 0)
    starts: list[tuple[np.ndarray, bool]] = []  # (start, merged)
    if start is not None:
        p0 = base.copy()
        p0[_BU], p0[_BV], p0[_BR] = start
        p0[_BS] = 1.5 * blur_a
        # Between the edges, where they stand apart: the near level.
        nu, nv = np.cos(theta)[:, None], np.sin(theta)[:, None]
        xb = polarity * (_rho(start[0], start[1], start[2], nu, nv)[0] - radius)  # second edge's x per ray
        between = (x[None, :] < -2.5 * blur_a) & (x[None, :] > xb + 2.0)
        p0[_LN] = float(np.median(prof[between])) if between.sum() > 20 else 0.5 * (bright + far)
        starts.append((p0, False))
    if merged is not None:
        # Merged: the second edge just inside the dark side where the peak is widest, at the same radius;
        # no plateau between the edges to read the near level from: start it halfway.
        p0 = base.copy()
        p0[_BU] = -polarity * _MERGED_START_PX * math.cos(merged)
        p0[_BV] = -polarity * _MERGED_START_PX * math.sin(merged)
        p0[_BR], p0[_BS], p0[_LN] = radius, 2.0 * blur_a, 0.5 * (bright + far)
        starts.append((p0, True))
    if coaxial and start is None and merged is None:
        # Concentric, just inside on the dark side; as a merged start, the gain test below decides.
        p0 = base.copy()
        p0[_BR], p0[_BS], p0[_LN] = radius - polarity * _COAXIAL_START_PX, blur_a, 0.5 * (bright + far)
        starts.append((p0, True))
    # The model needs the fine step only near the first edge: the dark side beyond is sampled at 1 px.
    cols = np.flatnonzero((x >= -_FINE_REACH_PX) | (np.arange(x.size) % 2 == 0))
    full = _Model(prof[:, cols], theta, radii[cols], polarity)
    level_range = (float(np.percentile(prof, 1)), float(np.percentile(prof, 99)))
    best: tuple[np.ndarray, float, _Model, bool] | None = None
    for p0, from_merged in starts:
        p, cost, model = _fit(full, p0)
        if not _credible(p, base, blur_a, level_range):
            continue
        if best is None or cost / model.y.size < best[1] / best[2].y.size:
            best = (p, cost, model, from_merged)
        if math.sqrt(cost / model.y.size) <= _GOOD_FIT * noise:
            break  # as good as the noise allows: no other start can do better
    if best is None:
        return None
    p, cost, model, from_merged = best
    n = model.y.size
    if from_merged:
        # A merged second edge, unlike one standing apart, could be a lone edge's oddity (a partly
        # stained ray, the edge profile's shape): it must explain much more than noise, lowering the
        # one-edge model's cost by _MIN_GAIN residual variances. (The one-edge fit starts from the
        # caller's circle, its optimum when there is one edge: a few iterations do.)
        model.one_edge = True
        _, cost1 = _levenberg_marquardt(model, base, _ONE_EDGE_ITERATIONS, _ONE_EDGE)
        model.one_edge = False
        if (cost1 - cost) / max(cost / n, 1e-12) < _MIN_GAIN:
            return None
    return TwoEdgeFit(
        center_px=(cu + float(p[_AU]), cv + float(p[_AV])),
        radius_px=float(p[_AR]),
        blur_px=float(p[_AS]),
        second_center_px=(cu + float(p[_BU]), cv + float(p[_BV])),
        second_radius_px=float(p[_BR]),
        second_blur_px=float(p[_BS]),
        levels=(float(p[_LA]), float(p[_LN]), float(p[_LF])),
        rms=math.sqrt(cost / n),
        n_rays=int(model.y.shape[0]),
    )


def _fit(model: _Model, p0: np.ndarray) -> tuple[np.ndarray, float, _Model]:
    """LM from ``p0``; then the rays the model does not explain (a stain near the edge, a speck) are
    dropped and the fit redone. Returns the parameters, the cost and the model of the rays kept."""
    p, cost = _levenberg_marquardt(model, p0, _MAX_ITERATIONS)
    res, _ = model.residual(p, False)
    ray_rms = np.sqrt(np.mean(res * res, axis=1))
    good = ray_rms <= _RAY_RMS_FACTOR * float(np.median(ray_rms))
    if not good.all() and good.sum() >= _MIN_RAYS:
        model = _subset(model, np.flatnonzero(good))
        p, cost = _levenberg_marquardt(model, p, _REFIT_ITERATIONS)
    return p, cost, model


def _credible(p: np.ndarray, p0: np.ndarray, blur_a: float, level_range: tuple[float, float]) -> bool:
    """The fit describes a bright part's edge in front of a second, nearby edge of real contrast, with
    levels that the profiles show."""
    if not np.all(np.isfinite(p)):
        return False
    lo_data, hi_data = level_range
    margin = 0.1 * (hi_data - lo_data)
    if not all(lo_data - margin <= p[k] <= hi_data + margin for k in (_LA, _LN, _LF)):
        return False
    moved = math.hypot(p[_AU] - p0[_AU], p[_AV] - p0[_AV])
    lo = min(p[_LN], p[_LF])
    return bool(
        moved <= _MAX_SHIFT_PX
        and abs(p[_AR] - p0[_AR]) <= _MAX_SHIFT_PX
        and p[_AS] <= max(3.0, 2.0 * blur_a + 1.0)
        and _MIN_BLUR_PX < p[_BS] <= _MAX_SECOND_BLUR_PX
        # The occluding part is the brightest, and the second edge has a real step.
        and p[_LA] - max(p[_LN], p[_LF]) >= 0.1 * (p[_LA] - lo)
        and abs(p[_LN] - p[_LF]) >= _MIN_SECOND_STEP * (p[_LA] - lo)
        and math.hypot(p[_BU] - p[_AU], p[_BV] - p[_AV]) <= DARK_REACH_PX
        and abs(p[_BR] - p[_AR]) <= DARK_REACH_PX
    )
