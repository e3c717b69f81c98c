"""Subpixel, stain-robust measurement of one circle (A's rims, B's hole or counterbore) in an image.

Pipeline: coarse gradient voting on a downsampled image (`circle_coarse`), then at full resolution
subpixel edge candidates along rays from the coarse centre (`radial_edges`), a RANSAC choice among them
(so a stain's edge or a neighbouring rim is rejected, not averaged in), a geometric fit with iterative
trimming, and a second, narrower pass from the refined centre. Last, where a second edge runs within
~20 px on the circle's dark side (A over B: B's hole rim inside A's hole, B's counterbore rim outside
A's outer rim), the edge points merge with it and are pulled toward it; `circle_refine` then fits an
intensity model of the bright part occluding the other edge and the circle comes from that. All
coordinates are full-image px, (u, v) = (column, row), (0, 0) the centre of the top-left pixel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from perception.circle_coarse import coarse_circles
from perception.circle_fit import circle_residuals, circles_through_triples, fit_circle_geometric
from perception.circle_refine import FIT_RAYS, TwoEdgeFit, fit_two_edges
from perception.errors import PerceptionError
from perception.image_input import Roi, as_float_image, crop
from perception.radial_edges import DERIVATIVE_SIGMA_PX, RayEdges, edge_width_px, ray_edge_candidates

Polarity = Literal["any", "dark_inside", "bright_inside"]
EdgeModel = Literal["auto", "occluding", "single"]
EDGE_MODELS: tuple[str, ...] = get_args(EdgeModel)


def check_edge_model(edge_model: str) -> None:
    """ValueError unless `edge_model` is one of EDGE_MODELS."""
    if edge_model not in EDGE_MODELS:
        raise ValueError(f"edge_model must be one of {EDGE_MODELS}, got {edge_model!r}")
_POLARITY = {"any": 0, "dark_inside": 1, "bright_inside": -1}

# RANSAC: a candidate within this distance of a hypothesis supports it, px. Wide enough for the coarse
# centre's error in pass 1 to be absorbed by the hypothesis, narrow against a stain (>= ~5 px off).
_RANSAC_THRESHOLD_PX = 1.0
_RANSAC_HYPOTHESES = 256
# Trimming keeps points within max(3 robust sigma, this floor) px: the floor keeps the real
# non-circularity of a slightly tilted part (a few hundredths of a px) from being trimmed away.
_TRIM_FLOOR_PX = 0.2
_TRIM_SIGMAS = 3.0
# Range of the second pass's derivative scale, px: below 0.7 the sampled filter is too coarse, above 3
# neighbouring rims (A's outer rim is 7 px from B's counterbore) would merge.
_MIN_SIGMA_PX = 0.7
_MAX_SIGMA_PX = 3.0
# Half-width of the second pass's radial search window around the first fit, px.
_PASS2_HALF_WINDOW_PX = 4.0


@dataclass(frozen=True)
class CircleFit:
    """A measured circle.

    center_px: (u, v) in full-image px. radius_px: px. rms_px: RMS radial residual of the inlier edge
    points about the circle they fit, px. inlier_share: inlier rays / all rays cast (0..1; stains, a
    neighbouring rim or the image border lower it). n_points: inlier edge points used in the fit.
    model: "edge_peaks" (the circle through the edge points) or "occluding_edge" (a second edge ran
    close on the circle's dark side, and the circle comes from `circle_refine`'s intensity model of the
    bright part's edge in front of it; inlier_share is then the larger of the edge points' and the
    share of rays the model explains, rms_px and n_points stay those of the edge points).
    """

    center_px: tuple[float, float]
    radius_px: float
    rms_px: float
    inlier_share: float
    n_points: int
    model: str = "edge_peaks"


def _ransac(edges: RayEdges, r_lo: float, r_hi: float, rng: np.random.Generator) -> tuple[float, float, float]:
    """The hypothesis circle with the best truncated-squared-residual (MSAC) support over rays."""
    P = edges.points_px
    m = len(P)
    idx = rng.integers(0, m, (_RANSAC_HYPOTHESES, 3))
    hyp = circles_through_triples(P[idx[:, 0]], P[idx[:, 1]], P[idx[:, 2]])
    ok = np.isfinite(hyp).all(axis=1) & (hyp[:, 2] >= r_lo - 2.0) & (hyp[:, 2] <= r_hi + 2.0)
    if not ok.any():
        raise PerceptionError("no_circle", "no consistent circle among the edge points")
    hyp = hyp[ok]
    res = np.abs(np.hypot(P[None, :, 0] - hyp[:, 0:1], P[None, :, 1] - hyp[:, 1:2]) - hyp[:, 2:3])
    starts = np.r_[0, np.flatnonzero(np.diff(edges.ray)) + 1]
    # Each ray counts once, by its candidate nearest to the hypothesis.
    per_ray = np.minimum.reduceat(res, starts, axis=1)
    cost = np.minimum(per_ray, _RANSAC_THRESHOLD_PX) ** 2
    best = hyp[int(np.argmin(cost.sum(axis=1)))]
    return float(best[0]), float(best[1]), float(best[2])


def _nearest_per_ray(edges: RayEdges, circle: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """For each ray with candidates, the index of its candidate nearest the circle, and that residual."""
    res = circle_residuals(edges.points_px, circle)
    order = np.lexsort((np.abs(res), edges.ray))
    first = order[np.r_[True, np.diff(edges.ray[order]) != 0]]
    return first, res[first]


def _robust_fit(edges: RayEdges, start: tuple[float, float, float]) -> tuple[tuple[float, float, float], np.ndarray]:
    """Geometric fit with iterative trimming; returns the circle and the indices of the inlier points."""
    circle = start
    idx, res = _nearest_per_ray(edges, circle)
    inl = np.abs(res) < _RANSAC_THRESHOLD_PX
    for _ in range(10):
        if inl.sum() < 5:
            raise PerceptionError("no_circle", "too few edge points agree on one circle")
        circle = fit_circle_geometric(edges.points_px[idx[inl]], circle)
        idx, res = _nearest_per_ray(edges, circle)
        close = np.abs(res) < _RANSAC_THRESHOLD_PX
        if close.sum() < 5:
            raise PerceptionError("no_circle", "too few edge points agree on one circle")
        sigma = 1.4826 * float(np.median(np.abs(res[close])))
        new = np.abs(res) < max(_TRIM_SIGMAS * sigma, _TRIM_FLOOR_PX)
        if np.array_equal(new, inl):
            break
        inl = new
    return circle, idx[inl]


def _measure_pass(
    img: np.ndarray,
    center: tuple[float, float],
    window: tuple[float, float],
    n_rays: int,
    polarity: int,
    derivative_sigma_px: float,
    rng: np.random.Generator,
    start: tuple[float, float, float] | None = None,
) -> tuple[tuple[float, float, float], np.ndarray, RayEdges]:
    """One measuring pass: edge candidates in the radius window, RANSAC (unless a ``start`` circle is
    already known to be right), trimmed geometric fit."""
    r_lo, r_hi = window
    edges = ray_edge_candidates(img, center, r_lo, r_hi, n_rays, polarity, derivative_sigma_px)
    if len(edges.points_px) < 5:
        raise PerceptionError("no_circle", f"no edge found at radius {r_lo:.1f}-{r_hi:.1f} px")
    if start is None:
        start = _ransac(edges, r_lo, r_hi, rng)
    circle, inliers = _robust_fit(edges, start)
    return circle, inliers, edges


def _matched_sigma_px(edges: RayEdges, inliers: np.ndarray, radius_px: float, used_sigma_px: float) -> float:
    """A derivative scale matched to the edge's own blur: the least-noise choice (within limits).

    The derivative peak's width is the root sum of squares of the edge blur and the filter scale.
    """
    width = edge_width_px(edges, edges.ray[inliers], radius_px)
    if width is None:
        return used_sigma_px
    blur = math.sqrt(max(width**2 - used_sigma_px**2, 0.0))
    return float(np.clip(blur, _MIN_SIGMA_PX, _MAX_SIGMA_PX))


def _second_edge(
    img: np.ndarray, edges: RayEdges, inliers: np.ndarray, circle: tuple[float, float, float], sigma_px: float,
    *, coaxial: bool = False,
) -> TwoEdgeFit | None:
    """The occluding-edge refinement of `circle_refine` when a second edge runs close on the dark side.

    Stained rays are found and left out by `circle_refine` itself.
    """
    width = edge_width_px(edges, edges.ray[inliers], circle[2])
    blur = math.sqrt(max(width**2 - sigma_px**2, 0.0)) if width is not None else 1.0
    return fit_two_edges(img, circle, edges.polarity, blur, coaxial=coaxial)


def measure_circle(
    image: np.ndarray,
    radius_px_range: tuple[float, float],
    roi: Roi | None = None,
    *,
    polarity: Polarity = "any",
    n_rays: int = 360,
    min_inlier_share: float = 0.25,
    edge_model: EdgeModel = "auto",
) -> CircleFit:
    """Measure the circle whose radius lies in ``radius_px_range`` (px): centre and radius in px.

    ``roi`` = (u0, v0, u1, v1) restricts the search to image[v0:v1, u0:u1]; the result is always in
    full-image coordinates. ``polarity`` "dark_inside" (a hole: A's inner rim, B's hole), "bright_inside"
    (A's outer rim, B's counterbore floor against the top surface) or "any". Raises PerceptionError with
    reason "no_circle" when no circle of that radius is found, "radius_out_of_range" when the fitted
    radius leaves the range, "too_few_inliers" when less than ``min_inlier_share`` of the rays agree.

    ``edge_model`` "auto": when a second edge runs within ~20 px on the circle's dark side (B's hole rim
    or counterbore seen past A's rims), the circle is the bright part's edge as it occludes the other,
    from an intensity model of both (`circle_refine`; result ``model`` "occluding_edge"); otherwise, and
    always with "single", the circle through the subpixel edge points. "occluding": as "auto" where a
    second edge is expected (A over B), which may also be all but coaxial with the circle, merged into it
    all round (A centred over B's hole of its own radius): the model is tried then too, at the price of one
    more fit (a few ms) when there is no second edge.
    """
    r_lo, r_hi = (float(r) for r in radius_px_range)
    if not 0.0 < r_lo <= r_hi:
        raise ValueError(f"radius_px_range must be (lo, hi) with 0 < lo <= hi, got {radius_px_range}")
    if polarity not in _POLARITY:
        raise ValueError(f"polarity must be one of {sorted(_POLARITY)}, got {polarity!r}")
    check_edge_model(edge_model)
    if n_rays < 16:
        raise ValueError(f"n_rays must be at least 16, got {n_rays}")
    full = as_float_image(image)
    img, (u0, v0) = crop(full, roi)
    pol = _POLARITY[polarity]
    coarse = coarse_circles(img, r_lo, r_hi, pol)
    if not coarse or coarse[0].coverage < 0.3:
        raise PerceptionError("no_circle", f"no circle of radius {r_lo:.1f}-{r_hi:.1f} px in the image")
    c0 = coarse[0]
    # Fixed seed: the same image always gives the same answer (replays of a log must agree).
    rng = np.random.default_rng(0x5EED)
    margin = 2.0 * max(1.0, r_lo // 32) + 3.0
    window1 = (max(r_lo, c0.radius_px - margin), min(r_hi, c0.radius_px + margin))
    circle, inliers, edges = _measure_pass(img, c0.center_px, window1, n_rays, pol, DERIVATIVE_SIGMA_PX, rng)
    return _finish(img, (u0, v0), circle, inliers, edges, (r_lo, r_hi), n_rays, pol, rng, min_inlier_share,
                   edge_model)


def _finish(
    img: np.ndarray,
    origin: tuple[int, int],
    circle: tuple[float, float, float],
    inliers: np.ndarray,
    edges: RayEdges,
    radius_range: tuple[float, float],
    n_rays: int,
    pol: int,
    rng: np.random.Generator,
    min_inlier_share: float,
    edge_model: str,
) -> CircleFit:
    """Pass 2 (derivative scale matched to the edge's blur, narrow window) from a first pass's circle,
    the occluding-edge model if a second edge is close, and the checks."""
    r_lo, r_hi = radius_range
    if edge_model in ("auto", "occluding"):
        # A second edge close on the dark side? Then the model measures the circle, from this pass's on
        # (the second pass would only re-measure the edge points the model replaces).
        two = _second_edge(img, edges, inliers, circle, DERIVATIVE_SIGMA_PX, coaxial=edge_model == "occluding")
        if two is not None:
            inlier_res = circle_residuals(edges.points_px[inliers], circle)
            share = max(inlier_res.size / n_rays, two.n_rays / FIT_RAYS)
            return _checked(origin, (*two.center_px, two.radius_px), inlier_res, share, radius_range,
                            min_inlier_share, "occluding_edge")
    sigma2 = _matched_sigma_px(edges, inliers, circle[2], DERIVATIVE_SIGMA_PX)
    window2 = (max(r_lo, circle[2] - _PASS2_HALF_WINDOW_PX), min(r_hi, circle[2] + _PASS2_HALF_WINDOW_PX))
    # Pass 2 starts from pass 1's circle: the choice among candidates is made, only the measuring is redone.
    circle, inliers, edges = _measure_pass(img, (circle[0], circle[1]), window2, n_rays, pol, sigma2, rng, circle)
    inlier_res = circle_residuals(edges.points_px[inliers], circle)
    return _checked(origin, circle, inlier_res, inlier_res.size / n_rays, radius_range, min_inlier_share,
                    "edge_peaks")


def _checked(
    origin: tuple[int, int],
    circle: tuple[float, float, float],
    inlier_res: np.ndarray,
    share: float,
    radius_range: tuple[float, float],
    min_inlier_share: float,
    model: str,
) -> CircleFit:
    """The CircleFit in full-image coordinates, once radius and inlier share pass their checks."""
    r_lo, r_hi = radius_range
    cu, cv, radius = circle
    if not r_lo <= radius <= r_hi:
        raise PerceptionError("radius_out_of_range", f"fitted radius {radius:.2f} px outside {r_lo:.1f}-{r_hi:.1f} px")
    if share < min_inlier_share:
        raise PerceptionError("too_few_inliers", f"only {share:.0%} of the rays agree (need {min_inlier_share:.0%})")
    u0, v0 = origin
    return CircleFit(
        center_px=(cu + u0, cv + v0),
        radius_px=radius,
        rms_px=math.sqrt(float(np.mean(inlier_res**2))),
        inlier_share=share,
        n_points=int(inlier_res.size),
        model=model,
    )


def refine_circle(
    image: np.ndarray,
    center_px: tuple[float, float],
    radius_px: float,
    roi: Roi | None = None,
    *,
    polarity: Polarity = "any",
    n_rays: int = 360,
    search_px: float = 4.0,
    min_inlier_share: float = 0.25,
    edge_model: EdgeModel = "auto",
) -> CircleFit:
    """Measure a circle known to within ~``search_px``/2 (its centre ``center_px`` in full-image px and
    its radius ``radius_px``), e.g. from template matching: `measure_circle` without its search, from
    the edge points within ``search_px`` of the given circle on. Same result, errors and options."""
    if polarity not in _POLARITY:
        raise ValueError(f"polarity must be one of {sorted(_POLARITY)}, got {polarity!r}")
    check_edge_model(edge_model)
    if not radius_px > search_px > 0.0:
        raise ValueError(f"need radius_px > search_px > 0, got {radius_px}, {search_px}")
    img, (u0, v0) = crop(as_float_image(image), roi)
    start = (float(center_px[0]) - u0, float(center_px[1]) - v0, float(radius_px))
    rng = np.random.default_rng(0x5EED)
    window = (start[2] - search_px, start[2] + search_px)
    circle, inliers, edges = _measure_pass(
        img, start[:2], window, n_rays, _POLARITY[polarity], DERIVATIVE_SIGMA_PX, rng, start
    )
    radius_range = (start[2] - 2.0 * search_px, start[2] + 2.0 * search_px)
    return _finish(img, (u0, v0), circle, inliers, edges, radius_range, n_rays, _POLARITY[polarity], rng,
                   min_inlier_share, edge_model)
