"""Template matching by normalized cross-correlation, with the confidence figures that say when to trust it.

`match` finds the template's centre in the image with subpixel precision (2-D quadratic fit to the NCC
peak) and reports the peak score, its peak-to-sidelobe ratio and the ratio of the best competing peak.
`ring_template` draws the model of A's inner circle that the fine-centre stage matches; the template
it returns knows its geometry (`RingTemplate`), and `match` then, by default:

- correlates over the ring only (`ring_template_mask`): A's hole shows whatever lies beneath (B's floor
  as a crescent, B's hole), which the template cannot know; only a 1.5 px band inside A's rim counts.
  That cut the pull of B's crescent from 1.2 px to ~0.5 px, but not to zero: the band still "looks"
  for the darkest place near the rim, which on the crescent's side is inside B's hole rim;
- refines the position from A's rim itself (`circles.refine_circle`, the occluding-edge model), starting
  at the correlation peak: the match locates A and judges the confidence, the rim measures it (0.03 px).

Coordinates: (u, v) = (column, row) px of the full image, (0, 0) the centre of the top-left pixel; a
template of width w and height h has its centre at ((w - 1) / 2, (h - 1) / 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.special import ndtr

from perception import circles
from perception.circles import EdgeModel
from perception.errors import PerceptionError
from perception.image_input import Roi, as_float_image, crop

# Defaults tuned on the synthetic top views of tests/perception (see benchmarks/perception_accuracy.py),
# for the ring mask: A's inner circle against `ring_template` scores >= 0.86 when A is there (alone or
# over B, blur up to 3 px), >= 0.73 with small stains >= 60 um from the rims; the stain fault and big
# stains on the rim score <= 0.64 (unmasked, all of these were >= 0.985: stains hardly showed); noise or
# a wrong scene scores well below 0.5.
DEFAULT_MIN_SCORE = 0.7
# A true match shows a PSR of ~9-10 in a +-60 px search region (masked; 2.3-2.8 unmasked, one broad
# hill). PSR only refuses surfaces with no peak at all.
DEFAULT_MIN_PSR = 1.5
DEFAULT_MAX_SECOND_PEAK_RATIO = 0.9
# Half-size of the zone around the main peak excluded from the sidelobe and second-peak searches, px.
DEFAULT_EXCLUSION_PX = 5
# Clean frames and stains >= 60 um from the rims give exactly 0; the stain fault (3-6 blobs of 60-150 um
# straddling A's inner rim) gave >= 0.0146 in 60 of 60 synthetic cases; a 20 um stain on the rim ~0.003.
# (The score refuses most stained frames now; this catches the rest.)
DEFAULT_MAX_ANOMALY_SHARE = 0.006
# The anomaly band: bright-side template pixels this far from its edges, px. The first 3 px are left
# out because there a sub-pixel or blur mismatch of the edge alone would look dark.
_BAND_PX = (3.0, 14.0)


# The band inside A's rim that the ring mask keeps, px: without any dark side the template is flat where
# it counts and its position undefined; wider bands let B's crescent pull more (3 px: 0.96 px p95).
RING_MASK_INSIDE_PX = 1.5
# A rim refinement that moves the match farther than this (px) disagrees with it: "ambiguous".
MAX_REFINE_SHIFT_PX = 2.0


@dataclass(frozen=True)
class Match:
    """Result of `match`.

    center_px: (u, v) of the template's centre in the full image, px.
    score: NCC (TM_CCOEFF_NORMED) at the peak, -1..1.
    psr: peak-to-sidelobe ratio, (peak - mean of the sidelobe) / its standard deviation, where the
    sidelobe is the correlation surface outside the exclusion zone around the peak.
    second_peak_ratio: best local maximum outside the exclusion zone / main peak (0 when there is none).
    ok: the match can be trusted; reason: "" when ok, else "low_score", "low_psr", "ambiguous" (a
    competing peak too close in height, or dark patches on the template's bright side near its edges:
    the position is then ambiguous between the template's edge and the patches' edges) or "at_border"
    (the peak is on the edge of the search region, the true one may lie outside).
    anomaly_share: share (0..1) of the template's bright side near its edges (3-14 px from them) where
    the image is darker than halfway to the template's dark level: a stain there pulls the match.
    refinement: how center_px was finished: "" (the correlation peak), "rim" (A's rim measured from the
    peak on: `circles.refine_circle`, its model "edge_peaks") or "occluding_rim" (its model
    "occluding_edge": a second rim, B's, ran close inside A's). ncc_center_px: the correlation peak's
    position (= center_px when not refined), px.
    """

    center_px: tuple[float, float]
    score: float
    psr: float
    second_peak_ratio: float
    ok: bool
    reason: str
    anomaly_share: float = 0.0
    refinement: str = ""
    ncc_center_px: tuple[float, float] | None = None


class RingTemplate(np.ndarray):
    """A `ring_template` image (float32 ndarray) that also carries its geometry, px: ``r_inner_px``,
    ``r_outer_px``. `match` uses it to mask A's hole and to measure A's rim from the match on."""

    r_inner_px: float
    r_outer_px: float

    def __array_finalize__(self, obj: object) -> None:
        # Views and copies keep the geometry (a slice's centre may differ: match checks the shape).
        self.r_inner_px = float(getattr(obj, "r_inner_px", 0.0))
        self.r_outer_px = float(getattr(obj, "r_outer_px", 0.0))


def ring_template_mask(r_inner_px: float, size_px: int, inside_px: float = RING_MASK_INSIDE_PX) -> np.ndarray:
    """The (size_px, size_px) uint8 support (1 = counts) of a ring template for `match`: everything but
    A's hole deeper than ``inside_px`` inside its rim at ``r_inner_px`` (centred like `ring_template`)."""
    if size_px < 3:
        raise ValueError(f"size_px must be at least 3, got {size_px}")
    if not 0.0 <= inside_px < r_inner_px:
        raise ValueError(f"need 0 <= inside_px < r_inner_px, got {inside_px}, {r_inner_px}")
    c = (size_px - 1) / 2.0
    x = np.arange(size_px) - c
    rho = np.hypot(x[None, :], x[:, None])
    return (rho >= r_inner_px - inside_px).astype(np.uint8)


def ring_template(
    r_inner_px: float,
    r_outer_px: float,
    size_px: int,
    blur_px: float = 1.0,
    dark: float = 15.0,
    bright: float = 200.0,
    outside: float | None = None,
) -> np.ndarray:
    """A (size_px, size_px) float32 model of A's inner circle: a dark disc of radius ``r_inner_px``
    inside a bright ring out to ``r_outer_px``, centred at ((size - 1) / 2, (size - 1) / 2), edges
    blurred by a Gaussian of ``blur_px``. Beyond ``r_outer_px`` the level is ``outside``, by default
    ``bright`` (A's ring goes on to its outer rim, far beyond the template). Grey levels are arbitrary
    units: NCC ignores gain and offset. The result is a `RingTemplate`: a plain float32 array that also
    knows its radii, which `match` uses (mask, rim refinement)."""
    if size_px < 3:
        raise ValueError(f"size_px must be at least 3, got {size_px}")
    if not 0.0 < r_inner_px < r_outer_px:
        raise ValueError(f"need 0 < r_inner_px < r_outer_px, got {r_inner_px}, {r_outer_px}")
    if dark == bright:
        raise ValueError("dark and bright must differ: a flat template matches nothing")
    outer_level = bright if outside is None else outside
    c = (size_px - 1) / 2.0
    x = np.arange(size_px) - c
    rho = np.hypot(x[None, :], x[:, None])
    s = math.sqrt(max(blur_px, 0.0) ** 2 + 1.0 / 12.0)  # + pixel integration
    inner = ndtr((r_inner_px - rho) / s)
    outer = ndtr((r_outer_px - rho) / s)
    img = outer_level + (bright - outer_level) * outer + (dark - bright) * inner
    ring = np.ascontiguousarray(img, dtype=np.float32).view(RingTemplate)
    ring.r_inner_px, ring.r_outer_px = float(r_inner_px), float(r_outer_px)
    return ring


def _quadratic_peak(R: np.ndarray, row: int, col: int) -> tuple[float, float]:
    """Subpixel (du, dv) of the maximum of the 2-D quadratic least-squares fit to the 3x3 around
    (row, col); falls back to two 1-D parabolas when the fit has no maximum nearby."""
    patch = R[row - 1 : row + 2, col - 1 : col + 2].astype(np.float64)
    y, x = np.mgrid[-1:2, -1:2]
    A = np.column_stack([np.ones(9), x.ravel(), y.ravel(), x.ravel() ** 2, (x * y).ravel(), y.ravel() ** 2])
    a, b, c, d, e, f = np.linalg.lstsq(A, patch.ravel(), rcond=None)[0]
    H = np.array([[2 * d, e], [e, 2 * f]])
    if np.linalg.det(H) > 0 and H[0, 0] < 0:
        du, dv = np.linalg.solve(H, [-b, -c])
        if abs(du) <= 1.0 and abs(dv) <= 1.0:
            return float(du), float(dv)
    du = dv = 0.0
    den_u = patch[1, 0] - 2 * patch[1, 1] + patch[1, 2]
    den_v = patch[0, 1] - 2 * patch[1, 1] + patch[2, 1]
    if den_u < 0:
        du = float(np.clip(0.5 * (patch[1, 0] - patch[1, 2]) / den_u, -0.5, 0.5))
    if den_v < 0:
        dv = float(np.clip(0.5 * (patch[0, 1] - patch[2, 1]) / den_v, -0.5, 0.5))
    return du, dv


def _sidelobe_figures(R: np.ndarray, row: int, col: int, exclusion_px: int) -> tuple[float, float]:
    """(psr, second_peak_ratio) of the correlation surface around its peak at (row, col)."""
    peak_value = float(R[row, col])
    outside = np.ones(R.shape, bool)
    outside[
        max(0, row - exclusion_px) : row + exclusion_px + 1,
        max(0, col - exclusion_px) : col + exclusion_px + 1,
    ] = False
    side = R[outside]
    if side.size < 2:
        psr = math.inf
    else:
        std = float(side.std())
        psr = (peak_value - float(side.mean())) / std if std > 0 else math.inf
    # Competing peaks: interior local maxima outside the exclusion zone. A hill that only falls toward
    # the surface's border has none.
    padded = np.pad(R, 1, constant_values=-np.inf)
    local_max = np.asarray(cv2.dilate(padded, np.ones((3, 3), np.uint8))[1:-1, 1:-1] <= R)
    local_max[0, :] = local_max[-1, :] = local_max[:, 0] = local_max[:, -1] = False
    cand = R[local_max & outside]
    second = float(cand.max()) if cand.size else 0.0
    ratio = max(second, 0.0) / peak_value if peak_value > 0 else 1.0
    return psr, ratio


def _bright_band(tpl: np.ndarray) -> np.ndarray:
    """Mask of the template's bright side within `_BAND_PX` of its edges."""
    lo, hi = float(tpl.min()), float(tpl.max())
    mid = 0.5 * (lo + hi)
    gx = cv2.Sobel(tpl, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(tpl, cv2.CV_32F, 0, 1, ksize=3)
    mag = np.hypot(gx, gy)
    edge = mag > 0.2 * float(mag.max())
    # Distance (px) of every pixel to the nearest edge pixel.
    dist = cv2.distanceTransform((~edge).astype(np.uint8), cv2.DIST_L2, 5)
    return (tpl > mid) & (dist >= _BAND_PX[0]) & (dist <= _BAND_PX[1])


def _anomaly_share(window: np.ndarray, tpl: np.ndarray, band: np.ndarray) -> float:
    """Share of ``band`` where ``window`` is darker than halfway between the levels that the
    least-squares affine fit window ~ a * tpl + b predicts for the template's bright and dark parts."""
    if not band.any():
        return 0.0
    t = tpl.ravel().astype(np.float64)
    w = window.ravel().astype(np.float64)
    A = np.column_stack([t, np.ones_like(t)])
    (a, b), *_ = np.linalg.lstsq(A, w, rcond=None)
    bright, dark = a * float(tpl.max()) + b, a * float(tpl.min()) + b
    if bright <= dark:
        return 1.0  # the image has the template's contrast reversed: nothing to trust
    return float(np.mean(window[band] < 0.5 * (bright + dark)))


def match(
    image: np.ndarray,
    template: np.ndarray,
    roi: Roi | None = None,
    *,
    min_score: float = DEFAULT_MIN_SCORE,
    min_psr: float = DEFAULT_MIN_PSR,
    max_second_peak_ratio: float = DEFAULT_MAX_SECOND_PEAK_RATIO,
    exclusion_px: int = DEFAULT_EXCLUSION_PX,
    max_anomaly_share: float = DEFAULT_MAX_ANOMALY_SHARE,
    mask: np.ndarray | str | None = "auto",
    refine: str = "auto",
    edge_model: EdgeModel = "auto",
) -> Match:
    """Find ``template`` in ``image`` (within ``roi`` = (u0, v0, u1, v1) if given): the subpixel
    position (px, full image) of the template's centre, with its NCC score and confidence figures.

    ``ok`` is False, with a ``reason``, when the peak lies on the search region's border
    ("at_border"), its score is below ``min_score`` ("low_score"), its PSR below ``min_psr``
    ("low_psr"), a competing peak reaches ``max_second_peak_ratio`` of it or more than
    ``max_anomaly_share`` of the template's bright side near its edges is dark in the image
    ("ambiguous": stains there pull an NCC match by up to a few px).

    ``mask``: the template pixels that count (uint8 or bool array of the template's shape, nonzero =
    counts), None (all) or "auto": `ring_template_mask` for a `RingTemplate`, else all. ``refine``
    "auto": for a `RingTemplate` whose match is ok, the position is measured from A's rim from the
    match on (`circles.refine_circle`; see ``Match.refinement``; if that fails the correlation peak is
    kept, if it moves more than `MAX_REFINE_SHIFT_PX` the match is "ambiguous"); "none": the correlation
    peak. ``edge_model`` is the rim refinement's (`circles.measure_circle`): "occluding" where A is
    matched over B. Raises ValueError when the search region is smaller than the template or either is flat.
    """
    if refine not in ("auto", "none"):
        raise ValueError(f"refine must be 'auto' or 'none', got {refine!r}")
    circles.check_edge_model(edge_model)
    ring = template if isinstance(template, RingTemplate) and template.r_inner_px > 0.0 else None
    img, (u0, v0) = crop(as_float_image(image), roi)
    tpl = as_float_image(np.asarray(template))
    th, tw = tpl.shape
    if img.shape[0] < th or img.shape[1] < tw:
        raise ValueError(f"search region {img.shape[1]}x{img.shape[0]} px is smaller than the template {tw}x{th}")
    if float(tpl.std()) == 0.0:
        raise ValueError("template is flat: NCC is undefined")
    support = _support(tpl, mask, ring)
    # Masked: zero-mean NCC over the support (OpenCV >= 4.x: means and norms over the mask only).
    R = (
        cv2.matchTemplate(img, tpl, cv2.TM_CCOEFF_NORMED)
        if support is None
        else cv2.matchTemplate(img, tpl, cv2.TM_CCOEFF_NORMED, mask=support)
    )
    # A flat image region gives NaN/inf in OpenCV's normalisation: no correlation there.
    R = np.where(np.isfinite(R), R, -1.0).astype(np.float32)
    flat_index = int(np.argmax(R))
    row, col = flat_index // R.shape[1], flat_index % R.shape[1]
    score = float(R[row, col])
    cu, cv = (tw - 1) / 2.0, (th - 1) / 2.0
    at_border = row in (0, R.shape[0] - 1) or col in (0, R.shape[1] - 1)
    du = dv = 0.0
    if not at_border:
        du, dv = _quadratic_peak(R, row, col)
    psr, second = _sidelobe_figures(R, row, col, exclusion_px)
    center = (u0 + col + du + cu, v0 + row + dv + cv)
    anomaly = _anomaly_share(img[row : row + th, col : col + tw], tpl, _bright_band(tpl))
    if at_border:
        reason = "at_border"
    elif score < min_score:
        reason = "low_score"
    elif psr < min_psr:
        reason = "low_psr"
    elif second >= max_second_peak_ratio or anomaly > max_anomaly_share:
        reason = "ambiguous"
    else:
        reason = ""
    refined, how = center, ""
    if ring is not None and refine == "auto" and reason == "":
        refined, how = _refine_on_rim(image, center, ring.r_inner_px, roi, edge_model)
        if math.dist(refined, center) > MAX_REFINE_SHIFT_PX:
            refined, how, reason = center, "", "ambiguous"
    return Match(
        center_px=refined,
        score=score,
        psr=psr,
        second_peak_ratio=second,
        ok=reason == "",
        reason=reason,
        anomaly_share=anomaly,
        refinement=how,
        ncc_center_px=center,
    )


def _refine_on_rim(
    image: np.ndarray, center: tuple[float, float], r_inner_px: float, roi: Roi | None, edge_model: EdgeModel
) -> tuple[tuple[float, float], str]:
    """A's inner rim measured from the match on: (centre px, refinement) or the match's own centre."""
    try:
        fit = circles.refine_circle(image, center, r_inner_px, roi, polarity="dark_inside", min_inlier_share=0.5,
                                    edge_model=edge_model)
    except PerceptionError:
        return center, ""
    return fit.center_px, "occluding_rim" if fit.model == "occluding_edge" else "rim"


def _support(tpl: np.ndarray, mask: np.ndarray | str | None, ring: RingTemplate | None) -> np.ndarray | None:
    """The uint8 support for cv2.matchTemplate, or None for the whole template."""
    if isinstance(mask, str):
        if mask != "auto":
            raise ValueError(f"mask must be an array, 'auto' or None, got {mask!r}")
        if ring is None:
            return None
        return ring_template_mask(ring.r_inner_px, tpl.shape[0]) if tpl.shape[0] == tpl.shape[1] else None
    if mask is None:
        return None
    m = np.asarray(mask)
    if m.shape != tpl.shape:
        raise ValueError(f"mask shape {m.shape} differs from the template's {tpl.shape}")
    support = (m != 0).astype(np.uint8)
    if not support.any():
        raise ValueError("mask is empty: nothing to correlate")
    return support
