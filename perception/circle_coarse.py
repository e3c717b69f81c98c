"""Coarse circle detection on a downsampled image: gradient voting for the centre, then the radius.

A Hough-gradient variant restricted to a radius range: every edge pixel votes along its gradient at the
distances of the range, so only circles whose radius is in the range gather votes at one point, and
concentric rims of other radii (A's other rim, B's counterbore) do not. Accuracy is a few px; the
measuring is done by `radial_edges` at full resolution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

# Angular sectors used to judge how much of a circle's circumference has edge support.
_SECTORS = 90
# Most edge pixels used for voting, strongest first: bounds the cost on busy images.
_MAX_EDGE_PIXELS = 40000
# Edge pixels must be this many gradient-noise sigmas strong ...
_EDGE_SNR = 6.0
# ... and this share of the strong-edge level (the 99.9th percentile of the gradient magnitude).
_EDGE_RELATIVE = 0.06


@dataclass(frozen=True)
class CoarseCircle:
    """A coarse circle in full-resolution px, with the share (0..1) of its circumference that has edges."""

    center_px: tuple[float, float]
    radius_px: float
    coverage: float


def _factor(r_lo_px: float) -> int:
    # Downsample while the smallest circle of interest keeps a radius of >= ~32 px.
    return int(min(4, max(1, r_lo_px // 32)))


def _local_maxima(acc: np.ndarray, count: int) -> list[tuple[int, int]]:
    dil = cv2.dilate(acc, np.ones((7, 7), np.uint8))
    peak = (acc >= dil) & (acc > 0.25 * float(acc.max()))
    rows, cols = np.nonzero(peak)
    order = np.argsort(-acc[rows, cols])[:count]
    return [(int(rows[i]), int(cols[i])) for i in order]


def _subpixel(acc: np.ndarray, row: int, col: int) -> tuple[float, float]:
    h, w = acc.shape
    du = dv = 0.0
    if 0 < col < w - 1:
        a, b, c = acc[row, col - 1], acc[row, col], acc[row, col + 1]
        den = a - 2 * b + c
        du = float(np.clip(0.5 * (a - c) / den, -0.5, 0.5)) if den < 0 else 0.0
    if 0 < row < h - 1:
        a, b, c = acc[row - 1, col], acc[row, col], acc[row + 1, col]
        den = a - 2 * b + c
        dv = float(np.clip(0.5 * (a - c) / den, -0.5, 0.5)) if den < 0 else 0.0
    return col + du, row + dv


def coarse_circles(
    img: np.ndarray, r_lo_px: float, r_hi_px: float, polarity: int, max_candidates: int = 4
) -> list[CoarseCircle]:
    """Candidate circles with radius in [r_lo_px, r_hi_px], best coverage first (may be empty).

    ``img`` float32 at full resolution; ``polarity`` +1 dark inside, -1 bright inside, 0 either.
    """
    f = _factor(r_lo_px)
    h, w = (img.shape[0] // f) * f, (img.shape[1] // f) * f
    small = cv2.resize(img[:h, :w], (w // f, h // f), interpolation=cv2.INTER_AREA) if f > 1 else img
    small = cv2.GaussianBlur(small, (0, 0), 1.0)
    gx = cv2.Sobel(small, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(small, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    mag = np.hypot(gx, gy)
    # Most pixels are flat: the median absolute gradient measures the noise (a sparse grid is enough).
    noise = 1.4826 * float(np.median(np.abs(gx[::3, ::3]))) + 1e-6
    strong = float(np.percentile(mag[::2, ::2], 99.9))
    thr = max(_EDGE_SNR * noise, _EDGE_RELATIVE * strong)
    rows, cols = np.nonzero(mag > thr)
    if rows.size < 8:
        return []
    m = mag[rows, cols]
    if rows.size > _MAX_EDGE_PIXELS:
        keep = np.argpartition(-m, _MAX_EDGE_PIXELS)[:_MAX_EDGE_PIXELS]
        rows, cols, m = rows[keep], cols[keep], m[keep]
    du, dv = gx[rows, cols] / m, gy[rows, cols] / m
    lo, hi = r_lo_px / f, r_hi_px / f
    radii = np.arange(lo, hi + 0.75, 0.75, dtype=np.float32)
    # The gradient points from dark to bright: a dark-inside circle has its centre behind the gradient.
    signs = [1.0, -1.0] if polarity == 0 else [float(polarity)]
    hs, ws = small.shape
    acc = np.zeros(hs * ws, np.float64)
    cols_f, rows_f = cols.astype(np.float32)[:, None], rows.astype(np.float32)[:, None]
    for s in signs:
        # float32 and int32 throughout: this is the bulk of the coarse step's arithmetic.
        iu = np.rint(cols_f - np.float32(s) * du[:, None] * radii).astype(np.int32).ravel()
        iv = np.rint(rows_f - np.float32(s) * dv[:, None] * radii).astype(np.int32).ravel()
        ok = (iu >= 0) & (iu < ws) & (iv >= 0) & (iv < hs)
        acc += np.bincount(iv[ok] * ws + iu[ok], minlength=hs * ws)
    acc2 = cv2.GaussianBlur(acc.reshape(hs, ws).astype(np.float32), (0, 0), 1.5)
    found = []
    for row, col in _local_maxima(acc2, max_candidates):
        cu_s, cv_s = _subpixel(acc2, row, col)
        circle = _radius_and_coverage(rows, cols, du, dv, m, cu_s, cv_s, lo, hi, polarity)
        if circle is None:
            continue
        r_s, coverage = circle
        # Small-image pixel j covers full pixels f*j .. f*j+f-1, whose centre is f*j + (f-1)/2.
        centre = (f * cu_s + (f - 1) / 2.0, f * cv_s + (f - 1) / 2.0)
        found.append(CoarseCircle(centre, f * r_s, coverage))
    found.sort(key=lambda c: -c.coverage)
    return found


def _radius_and_coverage(
    rows: np.ndarray,
    cols: np.ndarray,
    du: np.ndarray,
    dv: np.ndarray,
    mag: np.ndarray,
    cu: float,
    cv: float,
    lo: float,
    hi: float,
    polarity: int,
) -> tuple[float, float] | None:
    """The best-supported radius around (cu, cv) in [lo, hi] and its circumference coverage."""
    ru, rv = cols - cu, rows - cv
    dist = np.hypot(ru, rv)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = (ru * du + rv * dv) / dist
    aligned = (np.abs(cos) > 0.85) if polarity == 0 else (polarity * cos > 0.85)
    sel = aligned & (dist >= lo - 1.0) & (dist <= hi + 1.0)
    if sel.sum() < 8:
        return None
    d = dist[sel]
    bins = np.arange(lo - 1.0, hi + 1.5, 0.5)
    # Weighted by gradient magnitude: the thresholded edge band is several px thick, its middle is
    # where the gradient peaks.
    hist, _ = np.histogram(d, bins, weights=mag[sel])
    hist = np.convolve(hist, [1, 2, 3, 2, 1], mode="same")
    k = int(np.argmax(hist))
    r = 0.5 * (bins[k] + bins[k + 1])
    near = np.abs(d - r) < 1.5
    ang = np.arctan2(rv[sel][near], ru[sel][near])
    sectors = np.unique(((ang + math.pi) / (2 * math.pi) * _SECTORS).astype(int) % _SECTORS)
    return float(min(max(r, lo), hi)), sectors.size / _SECTORS
