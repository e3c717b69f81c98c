"""Synthetic camera images with known truth, rendered the way the simulated cell renders them.

Top view C1 (3.5 um/px): far background, part B (top surface, counterbore floor, inner hole) and ring A
drawn on top, optional dark stains on A. Front/side views C2/C3 (2.5 um/px): a back-lit silhouette of B
below a straight, slightly tilted top edge.

Edges are rendered analytically: a disc of radius R blurred by a Gaussian of sigma s has the profile
Phi((R - rho) / s_eff) with s_eff^2 = s^2 + 1/12 (pixel integration), exact to O(s^2 / R) in the radius
and unbiased in the centre, which is what the accuracy tests measure. Only a band around each edge is
evaluated, which keeps a full 1280 x 1024 frame near 50 ms.

Used by the tests and by benchmarks/perception_accuracy.py; never by runtime code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.special import ndtr

FRAME_SHAPE = (1024, 1280)  # rows, columns
TOP_UM_PER_PX = 3.5
SIDE_UM_PER_PX = 2.5

A_INNER_PX = 500.0 / TOP_UM_PER_PX  # 142.86
A_OUTER_PX = 1500.0 / TOP_UM_PER_PX  # 428.57
B_BORE_PX = 1525.0 / TOP_UM_PER_PX  # 435.71
B_HOLE_PX = 500.0 / TOP_UM_PER_PX  # 142.86
B_OUTER_PX = 2500.0 / TOP_UM_PER_PX  # B's top surface fills most of the frame

LEVEL_BACKGROUND = 30.0
LEVEL_B_TOP = 90.0
LEVEL_B_FLOOR = 130.0
LEVEL_B_HOLE = 15.0
LEVEL_A = 200.0
LEVEL_STAIN = 50.0
LEVEL_SIDE_BACKGROUND = 200.0
LEVEL_SIDE_BODY = 40.0

Roi = tuple[int, int, int, int]


@dataclass(frozen=True)
class Stain:
    """A dark blob on A's upper surface: centre (u, v) px, diameter px, grey level, edge softness px."""

    center_px: tuple[float, float]
    diameter_px: float
    level: float = LEVEL_STAIN
    softness_px: float = 1.5


@dataclass(frozen=True)
class TopScene:
    """Truth of one top-view frame. A part whose centre is None is not in view."""

    a_center_px: tuple[float, float] | None
    b_center_px: tuple[float, float] | None
    blur_a_px: float = 1.0
    blur_b_px: float = 1.0
    stains: tuple[Stain, ...] = ()
    noise_sigma: float = 5.0
    light_gain: float = 1.0
    # Multiplicative illumination 1 + gu * x + gv * y with x, y in -1..1 across the frame.
    illumination: tuple[float, float] = (0.0, 0.0)
    a_inner_px: float = A_INNER_PX
    a_outer_px: float = A_OUTER_PX


@dataclass(frozen=True)
class SideScene:
    """Truth of one front/side-view frame: B's top edge line v = v_center + tan(angle) (u - u_center)."""

    angle_deg: float
    v_at_center_px: float
    blur_px: float = 1.0
    noise_sigma: float = 5.0
    light_gain: float = 1.0
    illumination: tuple[float, float] = (0.0, 0.0)
    # Columns of the frame beyond which B's body ends (None: B spans the frame).
    body_u_range: tuple[float, float] | None = None
    extra_dark_rects: tuple[Roi, ...] = field(default=())


def _grid(shape: tuple[int, int], roi: Roi | None) -> tuple[np.ndarray, np.ndarray]:
    u0, v0, u1, v1 = roi if roi is not None else (0, 0, shape[1], shape[0])
    u = np.arange(u0, u1, dtype=np.float64)[None, :]
    v = np.arange(v0, v1, dtype=np.float64)[:, None]
    return u, v


# Edge profile: "gaussian" (the Gaussian CDF, with pixel integration) or "smoothstep" (the simulator's
# devices.sim.render approximation: 3t^2 - 2t^3 over a ramp 4.26 sigma wide). Switch with `use_edge_model`.
_EDGE_MODEL = ["gaussian"]
_RAMP_PER_SIGMA = 4.26


def use_edge_model(model: str) -> None:
    """Select the edge profile of all later renders: "gaussian" or "smoothstep"."""
    if model not in ("gaussian", "smoothstep"):
        raise ValueError(f"unknown edge model {model!r}")
    _EDGE_MODEL[0] = model


def edge_cdf(x_px: np.ndarray, blur_px: float) -> np.ndarray:
    """Coverage (0..1) at signed distance ``x_px`` inside an edge blurred by ``blur_px``."""
    if _EDGE_MODEL[0] == "smoothstep":
        t = np.clip(x_px / (max(blur_px, 1e-3) * _RAMP_PER_SIGMA) + 0.5, 0.0, 1.0)
        return t * t * (3.0 - 2.0 * t)
    return ndtr(x_px / math.sqrt(blur_px**2 + 1.0 / 12.0))


def _disc_alpha(dist: np.ndarray, radius_px: float, blur_px: float) -> np.ndarray:
    """Coverage (0..1) of a blurred disc given the distance map to its centre."""
    s = math.sqrt(blur_px**2 + 1.0 / 12.0)
    alpha = (dist < radius_px).astype(np.float64)
    band = np.abs(dist - radius_px) < 7.0 * s + 1.0
    alpha[band] = edge_cdf(radius_px - dist[band], blur_px)
    return alpha


def _finish(
    img: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    shape: tuple[int, int],
    gain: float,
    illumination: tuple[float, float],
    noise_sigma: float,
    rng: np.random.Generator,
) -> np.ndarray:
    x = (u - (shape[1] - 1) / 2.0) / (shape[1] / 2.0)
    y = (v - (shape[0] - 1) / 2.0) / (shape[0] / 2.0)
    img = img * (gain * (1.0 + illumination[0] * x + illumination[1] * y))
    img = img + noise_sigma * rng.standard_normal(img.shape, dtype=np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def render_top(
    scene: TopScene, rng: np.random.Generator, *, shape: tuple[int, int] = FRAME_SHAPE, roi: Roi | None = None
) -> np.ndarray:
    """The top-view frame of ``scene`` (uint8), or only its window ``roi`` = (u0, v0, u1, v1)."""
    u, v = _grid(shape, roi)
    img = np.full((v.shape[0], u.shape[1]), LEVEL_BACKGROUND)
    if scene.b_center_px is not None:
        bu, bv = scene.b_center_px
        d_b = np.sqrt((u - bu) ** 2 + (v - bv) ** 2)
        for radius, level in (
            (B_OUTER_PX, LEVEL_B_TOP),
            (B_BORE_PX, LEVEL_B_FLOOR),
            (B_HOLE_PX, LEVEL_B_HOLE),
        ):
            a = _disc_alpha(d_b, radius, scene.blur_b_px)
            img = img * (1.0 - a) + level * a
    if scene.a_center_px is not None:
        au, av = scene.a_center_px
        d_a = np.sqrt((u - au) ** 2 + (v - av) ** 2)
        ring = _disc_alpha(d_a, scene.a_outer_px, scene.blur_a_px) - _disc_alpha(d_a, scene.a_inner_px, scene.blur_a_px)
        img = img * (1.0 - ring) + LEVEL_A * ring
        for stain in scene.stains:
            blur = math.hypot(stain.softness_px, scene.blur_a_px)
            # Only the stain's own window is touched: a blob is tiny against the frame.
            reach = stain.diameter_px / 2.0 + 8.0 * blur + 2.0
            cols = np.flatnonzero(np.abs(u[0] - stain.center_px[0]) < reach)
            rows = np.flatnonzero(np.abs(v[:, 0] - stain.center_px[1]) < reach)
            if cols.size == 0 or rows.size == 0:
                continue
            win = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
            d_s = np.sqrt((u[:, win[1]] - stain.center_px[0]) ** 2 + (v[win[0]] - stain.center_px[1]) ** 2)
            # A stain lies on A's surface: it darkens A only, never the hole beneath.
            a = _disc_alpha(d_s, stain.diameter_px / 2.0, blur) * ring[win]
            img[win] = img[win] * (1.0 - a) + stain.level * a
    return _finish(img, u, v, shape, scene.light_gain, scene.illumination, scene.noise_sigma, rng)


def render_side(
    scene: SideScene,
    rng: np.random.Generator,
    *,
    shape: tuple[int, int] = FRAME_SHAPE,
    roi: Roi | None = None,
) -> np.ndarray:
    """The front/side-view silhouette frame of ``scene`` (uint8), or only its window ``roi``."""
    u, v = _grid(shape, roi)
    t = math.radians(scene.angle_deg)
    uc = (shape[1] - 1) / 2.0
    # Signed distance below the edge line (positive inside B's body, toward +v).
    dist = ((v - scene.v_at_center_px) - math.tan(t) * (u - uc)) * math.cos(t)
    s = scene.blur_px
    body = edge_cdf(dist, s)
    if scene.body_u_range is not None:
        lo, hi = scene.body_u_range
        body = body * edge_cdf(u - lo, s) * edge_cdf(hi - u, s)
    img = LEVEL_SIDE_BACKGROUND * (1.0 - body) + LEVEL_SIDE_BODY * body
    for u0, v0, u1, v1 in scene.extra_dark_rects:
        rect = edge_cdf(u - u0, s) * edge_cdf(u1 - u, s) * edge_cdf(v - v0, s) * edge_cdf(v1 - v, s)
        img = img * (1.0 - rect) + LEVEL_SIDE_BODY * rect
    return _finish(img, u, v, shape, scene.light_gain, scene.illumination, scene.noise_sigma, rng)


@dataclass(frozen=True)
class Disturbance:
    """Frame-to-frame disturbances: global light gain (+-10 %) and an illumination gradient (<= 10 %)."""

    light_gain: float
    illumination: tuple[float, float]


def random_disturbance(rng: np.random.Generator) -> Disturbance:
    """Light level 0.9-1.1 and a linear illumination gradient of 3-10 % peak."""
    gu, gv = rng.uniform(-1.0, 1.0, 2)
    scale = 0.1 / max(abs(gu) + abs(gv), 1e-9) * rng.uniform(0.3, 1.0)
    return Disturbance(float(rng.uniform(0.9, 1.1)), (float(gu * scale), float(gv * scale)))


def _near_center(rng: np.random.Generator, spread_px: float) -> tuple[float, float]:
    return (
        float((FRAME_SHAPE[1] - 1) / 2.0 + rng.uniform(-spread_px, spread_px)),
        float((FRAME_SHAPE[0] - 1) / 2.0 + rng.uniform(-spread_px, spread_px)),
    )


def random_stains(
    rng: np.random.Generator, a_center_px: tuple[float, float], kind: str, *, a_inner_px: float = A_INNER_PX
) -> tuple[Stain, ...]:
    """Stains on A, drawn like the simulator draws them (devices.sim.trial, StainConfig defaults).

    ``"few"``: 1-3 blobs of 20-100 um uniform over A's ring (the random stains of some trials);
    ``"rim"``: the stain fault, 3-6 blobs of 60-150 um centred within +-40 um of A's inner rim;
    ``"far"``: 1-3 blobs of 20-60 um at least 60 um (edge to edge) away from both rims;
    ``"edge"``: large blobs (60-200 um) centred within +-10 um of A's inner rim, added while they cover
    at most 20 % of its circumference (the "stain on up to 20 % of the edge" case); ``"none"``.
    Level 40-60, soft edge a quarter of the radius.
    """
    if kind == "none":
        return ()
    um = 1.0 / TOP_UM_PER_PX
    if kind == "edge":
        return _edge_stains(rng, a_center_px, a_inner_px, 0.2)
    if kind == "rim":
        count, d_range, r_range = (
            int(rng.integers(3, 7)),
            (60.0, 150.0),
            (a_inner_px - 40 * um, a_inner_px + 40 * um),
        )
    elif kind == "few":
        count, d_range, r_range = int(rng.integers(1, 4)), (20.0, 100.0), (a_inner_px, A_OUTER_PX)
    elif kind == "far":
        count, d_range, r_range = int(rng.integers(1, 4)), (20.0, 60.0), (a_inner_px, A_OUTER_PX)
    else:
        raise ValueError(f"unknown stain kind {kind!r}")
    stains = []
    for _ in range(count):
        diameter = rng.uniform(*d_range) * um
        lo, hi = r_range
        if kind == "far":
            margin = 60.0 * um + diameter / 2.0
            lo, hi = a_inner_px + margin, A_OUTER_PX - margin
        r = math.sqrt(rng.uniform(lo**2, hi**2))  # uniform over the annulus' area
        theta = rng.uniform(0.0, 2.0 * math.pi)
        stains.append(
            Stain(
                center_px=(a_center_px[0] + r * math.cos(theta), a_center_px[1] + r * math.sin(theta)),
                diameter_px=float(diameter),
                level=float(rng.uniform(40.0, 60.0)),
                # The simulator ramps the edge over a quarter of the radius; as a Gaussian sigma: / 4.26.
                softness_px=float(0.25 * diameter / 2.0 / 4.26),
            )
        )
    return tuple(stains)


def _edge_stains(
    rng: np.random.Generator, a_center_px: tuple[float, float], a_inner_px: float, max_share: float
) -> tuple[Stain, ...]:
    """Big stains straddling A's inner rim, covering at most ``max_share`` of its circumference."""
    um = 1.0 / TOP_UM_PER_PX
    covered = np.zeros(720, bool)  # half-degree bins of the rim
    stains: list[Stain] = []
    for _ in range(int(rng.integers(1, 5))):
        diameter = rng.uniform(60.0, 200.0) * um
        r = a_inner_px + rng.uniform(-10.0, 10.0) * um
        theta = rng.uniform(0.0, 2.0 * math.pi)
        # The rim's arc under the blob (and its soft edge): half-angle from the chord it cuts.
        half = math.asin(min(1.0, 0.55 * diameter / a_inner_px))
        bins = np.arange(int((theta - half) / math.pi * 360), int((theta + half) / math.pi * 360) + 1) % 720
        trial = covered.copy()
        trial[bins] = True
        if trial.mean() > max_share:
            break
        covered = trial
        stains.append(
            Stain(
                center_px=(a_center_px[0] + r * math.cos(theta), a_center_px[1] + r * math.sin(theta)),
                diameter_px=float(diameter),
                level=float(rng.uniform(40.0, 60.0)),
                softness_px=float(0.25 * diameter / 2.0 / 4.26),
            )
        )
    return tuple(stains)


def random_top_scene(rng: np.random.Generator, kind: str, stains: str = "none") -> TopScene:
    """A random top-view scene. ``kind``: ``"A"`` (A alone, B out of view), ``"B"`` (B alone),
    ``"A_in_B"`` (A over B, offset up to 30 um, A in focus, B's floor less so). ``stains`` as in `random_stains`."""
    d = random_disturbance(rng)
    if kind == "A":
        a = _near_center(rng, 60.0)
        return TopScene(
            a,
            None,
            blur_a_px=float(rng.uniform(0.5, 3.0)),
            stains=random_stains(rng, a, stains),
            light_gain=d.light_gain,
            illumination=d.illumination,
        )
    if kind == "B":
        return TopScene(
            None,
            _near_center(rng, 60.0),
            blur_b_px=float(rng.uniform(0.5, 3.0)),
            light_gain=d.light_gain,
            illumination=d.illumination,
        )
    if kind == "A_in_B":
        b = _near_center(rng, 40.0)
        offset_px = rng.uniform(0.0, 30.0 / TOP_UM_PER_PX)
        phi = rng.uniform(0.0, 2.0 * math.pi)
        a = (b[0] + offset_px * math.cos(phi), b[1] + offset_px * math.sin(phi))
        return TopScene(
            a,
            b,
            # Focused on A (at its final depth, 40 um above B's floor): the simulator blurs A by 0.5-1
            # px and B's floor, beyond the depth of field, by up to ~3 px.
            blur_a_px=float(rng.uniform(0.5, 1.2)),
            blur_b_px=float(rng.uniform(1.0, 3.0)),
            stains=random_stains(rng, a, stains),
            light_gain=d.light_gain,
            illumination=d.illumination,
        )
    raise ValueError(f"unknown scene kind {kind!r}")


def random_side_scene(rng: np.random.Generator) -> SideScene:
    """A random front/side-view scene: edge tilted up to +-3 deg, crossing the frame near its middle."""
    d = random_disturbance(rng)
    return SideScene(
        angle_deg=float(rng.uniform(-3.0, 3.0)),
        v_at_center_px=float(rng.uniform(400.0, 620.0)),
        blur_px=float(rng.uniform(0.7, 1.5)),
        light_gain=d.light_gain,
        illumination=d.illumination,
    )
