"""Focus measures of an image (higher = sharper) and the sub-step peak of a focus sweep.

Every measure is quadratic in the grey levels and divided by the squared mean level, so it is
dimensionless and does not change when the light level changes by a global factor (the cell's light
drifts by several per cent between frames, as much as a focus step changes the score).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from perception.image_input import Roi, as_float_image, crop

# Box size of the local mean that "normalized_variance" divides out, px: wider than an in-focus edge,
# narrow enough that the ratio still changes with blur (at 65 px a 1.5x blur changed it by < 5 %), and
# far narrower than the illumination's gradient.
_LOCAL_MEAN_PX = 15
_IMMERKAER = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)
_LOG_SIGMA_PX = 1.0


def _log_norm2() -> float:
    """Squared L2 norm of the Laplacian-of-Gaussian filter as applied: its noise gain."""
    delta = np.zeros((41, 41), np.float32)
    delta[20, 20] = 1.0
    response = cv2.Laplacian(cv2.GaussianBlur(delta, (0, 0), _LOG_SIGMA_PX), cv2.CV_32F, ksize=1)
    return float(np.sum(response.astype(np.float64) ** 2))


_LOG_NORM2 = _log_norm2()


def _noise_variance(img: np.ndarray) -> float:
    """Variance of the sensor noise, grey levels^2, from a robust Immerkaer estimate.

    The kernel (1, -2, 1) x (1, -2, 1) cancels smooth structure. Its responses are trimmed at 4 robust
    sigmas, which drops the few edge pixels (counted, they would make the estimate depend on focus),
    and their RMS is used rather than their median, which steps with the integer grey levels.
    """
    if min(img.shape) < 3:
        return 0.0
    resp = cv2.filter2D(img, cv2.CV_32F, _IMMERKAER, borderType=cv2.BORDER_REFLECT)[1:-1:2, 1:-1:2]
    r = resp.ravel().astype(np.float64)
    s0 = float(np.median(np.abs(r))) / 0.6745
    if s0 <= 0.0:
        s0 = float(np.sqrt(np.mean(r * r)))
    kept = r[np.abs(r) < 4.0 * s0] if s0 > 0.0 else r
    # The kernel's squared L2 norm is 36.
    return float(np.mean(kept * kept)) / 36.0 if kept.size else 0.0


def _relative(signal: float, noise_term: float, mean: float) -> float:
    # Subtract the noise's share first: it does not scale with the light level, the signal does.
    return 0.0 if mean <= 1e-9 else float(max(signal - noise_term, 0.0) / (mean * mean))


def _variance(img: np.ndarray) -> float:
    mean, std = cv2.meanStdDev(img)
    return _relative(float(std[0, 0]) ** 2, _noise_variance(img), float(mean[0, 0]))


def _normalized_variance(img: np.ndarray) -> float:
    # Dividing by a local mean removes uneven illumination as well as the global level.
    k = min(_LOCAL_MEAN_PX, (min(img.shape) // 2) * 2 + 1)
    local = np.maximum(cv2.blur(img, (k, k), borderType=cv2.BORDER_REFLECT), 1e-3)
    ratio = img / local
    noise = _noise_variance(img) * float(np.mean(1.0 / (local * local)))
    return float(max(float(np.var(ratio)) - noise, 0.0))


def _tenengrad(img: np.ndarray) -> float:
    gx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3)
    # Each 3x3 Sobel kernel has squared L2 norm 12.
    return _relative(float(np.mean(gx * gx + gy * gy)), 24.0 * _noise_variance(img), float(np.mean(img)))


def _laplacian_variance(img: np.ndarray) -> float:
    # Laplacian of a Gaussian (sigma 1 px): a bare 3x3 Laplacian of this camera's frames is 90 % noise.
    lap = cv2.Laplacian(cv2.GaussianBlur(img, (0, 0), _LOG_SIGMA_PX), cv2.CV_32F, ksize=1)
    return _relative(float(np.var(lap)), _LOG_NORM2 * _noise_variance(img), float(np.mean(img)))


def _brenner(img: np.ndarray) -> float:
    # Both directions: a one-directional Brenner is blind to edges parallel to it.
    dx = img[:, 2:] - img[:, :-2]
    dy = img[2:, :] - img[:-2, :]
    value = (float(np.mean(dx * dx)) if dx.size else 0.0) + (float(np.mean(dy * dy)) if dy.size else 0.0)
    # Each 2-px difference has squared L2 norm 2.
    return _relative(value, 4.0 * _noise_variance(img), float(np.mean(img)))


_METHODS: dict[str, Callable[[np.ndarray], float]] = {
    "variance": _variance,
    "normalized_variance": _normalized_variance,
    "tenengrad": _tenengrad,
    "laplacian_variance": _laplacian_variance,
    "brenner": _brenner,
}
FOCUS_METHODS = tuple(_METHODS)


def measure(image: np.ndarray, method: str = "tenengrad", *, roi: Roi | None = None) -> float:
    """The sharpness of ``image`` (or its ``roi`` = (u0, v0, u1, v1)) by ``method``; dimensionless.

    Methods: "variance" (grey-level variance / mean^2), "normalized_variance" (variance of the image
    divided by its local mean: also insensitive to uneven illumination), "tenengrad" (mean squared Sobel
    gradient / mean^2), "laplacian_variance" (variance of the Laplacian / mean^2), "brenner" (mean squared
    2-px difference, both directions, / mean^2). Higher is sharper; all are invariant to a global gain.
    """
    fn = _METHODS.get(method)
    if fn is None:
        raise ValueError(f"unknown focus method {method!r}; choose one of {', '.join(FOCUS_METHODS)}")
    img, _ = crop(as_float_image(image), roi)
    if min(img.shape) < 3:
        raise ValueError(f"image region {img.shape[1]}x{img.shape[0]} px is too small for a focus measure")
    return fn(img)


def measure_roi(image: np.ndarray, roi: Roi, method: str = "tenengrad") -> float:
    """`measure` of the region ``roi`` = (u0, v0, u1, v1) of ``image``; dimensionless."""
    return measure(image, method, roi=roi)


@dataclass(frozen=True)
class FocusPeak:
    """The peak of a focus sweep.

    z_mm: sub-step position of the peak, mm (the best sample's z when the peak is at a sweep end).
    significance: (peak score - median score) / (1.4826 MAD of the scores): how far the peak stands
    above the sweep's floor in units of the floor's spread; below ~3 there is no real peak.
    at_sweep_end: the best sample is the first or the last one: the true peak may lie outside the sweep.
    """

    z_mm: float
    significance: float
    at_sweep_end: bool = False


def _vertex(z: np.ndarray, s: np.ndarray) -> float:
    """z of the vertex of the parabola through three (z, s) samples (any spacing), clamped to them."""
    (z0, z1, z2), (s0, s1, s2) = z, s
    d01, d12 = (s1 - s0) / (z1 - z0), (s2 - s1) / (z2 - z1)
    curvature = (d12 - d01) / (z2 - z0)
    if curvature >= 0.0:
        return float(z1)  # no maximum through these three: keep the best sample
    zv = 0.5 * (z0 + z1) - d01 / (2.0 * curvature)
    return float(min(max(zv, min(z0, z2)), max(z0, z2)))


def peak(z_mm: np.ndarray, scores: np.ndarray) -> FocusPeak:
    """The sub-step peak (mm) of a focus sweep of scores at positions ``z_mm``, and its significance.

    A parabola through the best sample and its two neighbours (any spacing; samples may come unsorted)
    gives the sub-step position. Raises ValueError for fewer than 3 samples, mismatched lengths,
    repeated or non-finite positions and non-finite scores.
    """
    z = np.asarray(z_mm, dtype=float).ravel()
    s = np.asarray(scores, dtype=float).ravel()
    if z.size != s.size:
        raise ValueError(f"z_mm has {z.size} samples but scores has {s.size}")
    if z.size < 3:
        raise ValueError(f"a focus peak needs at least 3 samples, got {z.size}")
    if not (np.all(np.isfinite(z)) and np.all(np.isfinite(s))):
        raise ValueError("z_mm and scores must be finite")
    order = np.argsort(z, kind="stable")
    z, s = z[order], s[order]
    if np.any(np.diff(z) <= 0.0):
        raise ValueError("z_mm has repeated positions")
    k = int(np.argmax(s))
    median = float(np.median(s))
    spread = 1.4826 * float(np.median(np.abs(s - median)))
    # A noiseless floor has no spread; keep the figure finite and large instead of dividing by zero.
    spread = max(spread, 1e-9 * max(abs(float(s[k])), 1e-300))
    significance = (float(s[k]) - median) / spread
    if k == 0 or k == z.size - 1:
        return FocusPeak(z_mm=float(z[k]), significance=significance, at_sweep_end=True)
    return FocusPeak(z_mm=_vertex(z[k - 1 : k + 2], s[k - 1 : k + 2]), significance=significance)
