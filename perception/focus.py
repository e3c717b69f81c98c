"""Focus measures of an image (higher = sharper) and the sub-step peak of a focus sweep.

Every measure is quadratic in the grey levels and divided by a squared mean level, so it is
dimensionless and does not change when the light level changes by a global factor (the cell's light
drifts by several per cent between frames, as much as a focus step changes the score). The sensor
noise's share is estimated in each image and subtracted, so that a blurred frame's score does not
rest on a noise floor that changes with the light.

Cost: a few ms for a 640 x 512 frame (the tree scores every second pixel of C1's 1280 x 1024 frames);
see benchmarks/perception_accuracy.py.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from perception.image_input import Roi, as_float_image, crop

# Scales of the local means that "variance" and "normalized_variance" take off, px (Gaussian sigma):
# wider than an in-focus edge, so the detail left is what blur removes, narrow enough that the measure
# keeps changing with blur near focus (a 15 px box made "normalized_variance" miss the focal plane by
# up to 2.6 um on 10 um sweeps; these: about 1 um at most).
_DETAIL_SIGMA_PX = 2.0
_CONTRAST_SIGMA_PX = 3.0
# "normalized_variance" divides by the local mean, but never by less than this share of the global mean:
# a dark hole's few grey levels would otherwise turn its noise into "contrast".
_CONTRAST_FLOOR = 0.7
_LOG_SIGMA_PX = 1.0
# The noise is estimated on every _NOISE_STRIDE-th pixel in each direction: enough samples, 1/9 the cost.
_NOISE_STRIDE = 3


def _impulse_response_norm2(fn: Callable[[np.ndarray], np.ndarray]) -> float:
    """Squared L2 norm of the linear filter ``fn`` as applied to an image: its white-noise gain."""
    delta = np.zeros((61, 61), np.float32)
    delta[30, 30] = 1.0
    return float(np.sum(fn(delta).astype(np.float64) ** 2))


def _log(img: np.ndarray) -> np.ndarray:
    out: np.ndarray = cv2.Laplacian(cv2.GaussianBlur(img, (0, 0), _LOG_SIGMA_PX), cv2.CV_32F, ksize=1)
    return out


def _detail(img: np.ndarray, sigma_px: float) -> tuple[np.ndarray, np.ndarray]:
    """The Gaussian local mean of ``img`` and the detail it leaves, img - local mean."""
    local: np.ndarray = cv2.GaussianBlur(img, (0, 0), sigma_px, borderType=cv2.BORDER_REFLECT)
    return local, img - local


_LOG_NORM2 = _impulse_response_norm2(_log)
_DETAIL_NORM2 = _impulse_response_norm2(lambda d: _detail(d, _DETAIL_SIGMA_PX)[1])
_CONTRAST_NORM2 = _impulse_response_norm2(lambda d: _detail(d, _CONTRAST_SIGMA_PX)[1])


def _noise_variance(img: np.ndarray) -> float:
    """Variance of the sensor noise, grey levels^2, from a robust Immerkaer estimate.

    The kernel (1, -2, 1) x (1, -2, 1) cancels smooth structure; it is evaluated on a sparse grid of
    pixels. Its responses are trimmed at 4 robust sigmas, which drops the few edge pixels (counted, they
    would make the estimate depend on focus), and their RMS is used rather than their median, which
    steps with the integer grey levels.
    """
    h, w = img.shape
    if min(h, w) < 3:
        return 0.0
    st = _NOISE_STRIDE if min(h, w) >= 10 * _NOISE_STRIDE else 1

    def at(dv: int, du: int) -> np.ndarray:
        return img[dv : h - 2 + dv : st, du : w - 2 + du : st]

    resp = (at(0, 0) + at(0, 2) + at(2, 0) + at(2, 2)) - 2.0 * (at(0, 1) + at(1, 0) + at(1, 2) + at(2, 1))
    resp += 4.0 * at(1, 1)
    r = resp.ravel()
    s0 = float(np.median(np.abs(r))) / 0.6745
    if s0 <= 0.0:
        s0 = float(np.sqrt(np.mean(r.astype(np.float64) ** 2)))
    kept = r[np.abs(r) < 4.0 * s0] if s0 > 0.0 else r
    # The kernel's squared L2 norm is 36.
    return float(np.mean(kept.astype(np.float64) ** 2)) / 36.0 if kept.size else 0.0


def _relative(signal: float, noise_term: float, mean: float) -> float:
    # Subtract the noise's share first: it does not scale with the light level, the signal does.
    return 0.0 if mean <= 1e-9 else float(max(signal - noise_term, 0.0) / (mean * mean))


def _variance(img: np.ndarray) -> float:
    # The variance of the fine detail (the image less its local mean over ~2 px) over the squared
    # global mean. A plain global variance is dominated by the scene's large dark and bright areas,
    # which blur hardly changes: it missed the focal plane by up to 15 um on 10 um sweeps.
    _, detail = _detail(img, _DETAIL_SIGMA_PX)
    return _relative(float(np.mean(detail * detail)), _DETAIL_NORM2 * _noise_variance(img), float(np.mean(img)))


def _normalized_variance(img: np.ndarray) -> float:
    # The detail relative to its own local mean (local, Weber contrast): a pixel's contrast counts the
    # same under dim and bright light, so uneven illumination does not weight one part of the image over
    # another, as it does in "variance" (global mean) and the gradient measures.
    mean = float(np.mean(img))
    if mean <= 1e-9:
        return 0.0
    local, detail = _detail(img, _CONTRAST_SIGMA_PX)
    inv = 1.0 / np.maximum(local, _CONTRAST_FLOOR * mean)
    contrast = detail * inv
    noise = _CONTRAST_NORM2 * _noise_variance(img) * float(np.mean(inv * inv))
    return float(max(float(np.mean(contrast * contrast)) - noise, 0.0))


def _tenengrad(img: np.ndarray) -> float:
    gx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3)
    # Each 3x3 Sobel kernel has squared L2 norm 12.
    return _relative(float(np.mean(gx * gx + gy * gy)), 24.0 * _noise_variance(img), float(np.mean(img)))


def _laplacian_variance(img: np.ndarray) -> float:
    # Laplacian of a Gaussian (sigma 1 px): a bare 3x3 Laplacian of this camera's frames is 90 % noise.
    lap = _log(img)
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

    Methods (all less the sensor noise's share, all invariant to a global gain; higher is sharper):

    - "variance": variance of the fine detail, the image less its Gaussian local mean (sigma 2 px),
      over the squared global mean: how much grey-level variation blur removes, light-invariant.
    - "normalized_variance": mean square of the same detail (sigma 3 px) divided pixel by pixel by the
      local mean (floored at 0.7 x the global mean): local contrast, which uneven illumination does not
      weight, unlike "variance" and the gradient measures (global mean).
    - "tenengrad": mean squared Sobel gradient / mean^2.
    - "laplacian_variance": variance of the Laplacian of a Gaussian (sigma 1 px) / mean^2.
    - "brenner": mean squared 2-px difference, both directions, / mean^2.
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
