"""Sub-sample location of a sampled peak (edge gradients, correlation peaks, focus sweeps)."""

from __future__ import annotations

import numpy as np


def parabolic_offset(y_minus: np.ndarray, y_0: np.ndarray, y_plus: np.ndarray) -> np.ndarray:
    """Offset in samples (-0.5..0.5) of the vertex of the parabola through three equally spaced samples.

    Works element-wise; a flat triple (no curvature) gives 0.
    """
    ym, y0, yp = (np.asarray(a, dtype=float) for a in (y_minus, y_0, y_plus))
    denom = ym - 2.0 * y0 + yp
    with np.errstate(divide="ignore", invalid="ignore"):
        off = np.where(denom < 0.0, 0.5 * (ym - yp) / denom, 0.0)
    return np.clip(off, -0.5, 0.5)


def gaussian_offset(y_minus: np.ndarray, y_0: np.ndarray, y_plus: np.ndarray) -> np.ndarray:
    """Offset in samples (-0.5..0.5) of a peak, by a parabola through the logarithms of three samples.

    The gradient of a Gaussian-blurred step is a Gaussian, for which this is exact whatever the sampling
    phase; a plain parabola would lock the estimate toward the sample grid by up to a few hundredths of a
    sample, which is a bias, not noise (it does not average out along a nearly axis-aligned edge). Falls
    back to the plain parabola wherever a sample is not positive.
    """
    ym, y0, yp = (np.asarray(a, dtype=float) for a in (y_minus, y_0, y_plus))
    positive = (ym > 0.0) & (y0 > 0.0) & (yp > 0.0)
    logs = [np.log(np.where(positive, a, 1.0)) for a in (ym, y0, yp)]
    return np.where(positive, parabolic_offset(*logs), parabolic_offset(ym, y0, yp))
