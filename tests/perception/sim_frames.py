"""Top-view frames rendered by the simulator itself (devices.sim.views.TopView), with their truth.

tests/perception/synth.py renders with the exact Gaussian edge; the simulator uses its own smoothstep
ramp, a vignetting illumination field and pre-drawn noise. This module puts parts at chosen poses in
front of the simulator's camera with its default configuration, so perception is also measured on the
frames the tree will see. Used by tests and benchmarks/perception_accuracy.py; never by runtime code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from devices.sim.config import PartsConfig, StainConfig, TopCameraConfig
from devices.sim.geometry import Pose, rot_x, rot_y
from devices.sim.render import NoiseBank
from devices.sim.trial import Stain
from devices.sim.views import FrameConditions, TopView

CAMERA = TopCameraConfig()
PARTS = PartsConfig()
STAINS = StainConfig()
MM_PER_PX = CAMERA.um_per_px / 1000.0
A_INNER_PX = PARTS.a_inner_radius_mm / MM_PER_PX


@dataclass(frozen=True)
class SimTopFrame:
    """A simulated C1 frame and the truth: centres (u, v) px of A's inner circle (its upper surface)
    and of B's hole (its floor), None when the part is not in the scene."""

    image: np.ndarray
    a_center_px: tuple[float, float] | None
    b_center_px: tuple[float, float] | None


def _tilt(rng: np.random.Generator, max_deg: float) -> np.ndarray:
    tx, ty = rng.uniform(-max_deg, max_deg, size=2)
    return rot_y(float(ty)) @ rot_x(float(tx))


def _stains(rng: np.random.Generator, kind: str) -> tuple[Stain, ...]:
    """As devices.sim.trial draws them: "few" (1-3 of 20-100 um anywhere on A), "rim" (the stain fault:
    3-6 of 60-150 um within +-40 um of A's inner rim), "none"."""
    if kind == "none":
        return ()
    r_in, r_out = PARTS.a_inner_radius_mm, PARTS.a_outer_radius_mm
    if kind == "few":
        count, diam, lo, hi = int(rng.integers(1, 4)), STAINS.diameter_um, r_in, r_out
    elif kind == "rim":
        spread = STAINS.fault_rim_spread_um / 1000.0
        count, diam, lo, hi = int(rng.integers(3, 7)), STAINS.fault_diameter_um, r_in - spread, r_in + spread
    else:
        raise ValueError(f"unknown stain kind {kind!r}")
    out = []
    for _ in range(count):
        r = math.sqrt(rng.uniform(lo**2, hi**2))
        phi = rng.uniform(0.0, 2.0 * math.pi)
        out.append(Stain(r * math.cos(phi), r * math.sin(phi), rng.uniform(*diam) / 2000.0))
    return tuple(out)


@dataclass(frozen=True)
class SimTopScene:
    """Poses (world mm, C1 over the origin), stains in A's frame and the in-focus z of C1 (mm)."""

    kind: str
    a: Pose | None
    b: Pose
    stains: tuple[Stain, ...]
    focus_z_mm: float


def random_sim_scene(
    rng: np.random.Generator, kind: str, stains: str = "none", *, max_offset_um: float = 30.0
) -> SimTopScene:
    """A random scene. ``kind`` "A" (A far above B: B out of view; focus on A's upper surface), "B"
    (B alone; focus on its floor) or "A_in_B" (A in B's counterbore at the 10 um glue gap, offset up to
    ``max_offset_um``; focus on A's upper surface). Tilts as the simulator draws them (A up to 1.5, B up
    to 2 deg); ``stains`` as `_stains`."""
    shift = rng.uniform(-0.2, 0.2, 2)  # where the parts sit relative to C1's axis, mm
    rot_b = _tilt(rng, 2.0)
    b = Pose(np.array([shift[0], shift[1], 0.0]), rot_b)
    a: Pose | None = None
    if kind == "A_in_B":
        r = (max_offset_um / 1000.0) * math.sqrt(rng.uniform())
        phi = rng.uniform(0.0, 2.0 * math.pi)
        # A's lower surface 10 um above B's floor, coaxial but for the offset, nearly parallel to it.
        a = Pose(b.to_world(np.array([r * math.cos(phi), r * math.sin(phi), 0.010])), _tilt(rng, 0.1) @ rot_b)
    elif kind == "A":
        a = Pose(np.array([shift[0], shift[1], 3.0]), _tilt(rng, 1.5))
        b = Pose(np.array([shift[0] + 50.0, shift[1], 0.0]), rot_b)  # out of view
    elif kind != "B":
        raise ValueError(f"unknown scene kind {kind!r}")
    focus = float((a.origin_mm + PARTS.a_thickness_mm * a.normal)[2]) if a is not None else float(b.origin_mm[2])
    return SimTopScene(kind, a, b, _stains(rng, stains) if a is not None else (), focus)


def render_sim(scene: SimTopScene, rng: np.random.Generator, *, dz_um: float = 0.0) -> SimTopFrame:
    """The frame of ``scene`` with C1's focal plane ``dz_um`` above the in-focus z, light within +-3 %,
    a vibration offset of ~0.1 px and the simulator's noise (a fresh noise bank per frame)."""
    view = TopView(CAMERA, PARTS, STAINS, NoiseBank(np.random.default_rng(rng.integers(2**32)), CAMERA.shape))
    cond = FrameConditions(light=float(rng.uniform(0.97, 1.03)), offset_px=tuple(rng.normal(0.0, 0.1, 2)))
    image = view.render((0.0, 0.0, scene.focus_z_mm + dz_um / 1000.0), scene.a, scene.b, scene.stains, cond, rng)
    rows, cols = CAMERA.shape
    uc, vc = (cols - 1) / 2.0 + cond.offset_px[0], (rows - 1) / 2.0 + cond.offset_px[1]

    def px(p: np.ndarray) -> tuple[float, float]:
        return (float(uc + p[0] / MM_PER_PX), float(vc + p[1] / MM_PER_PX))

    a = scene.a
    a_px = px(a.origin_mm + PARTS.a_thickness_mm * a.normal) if a is not None else None
    b_px = px(scene.b.origin_mm) if scene.kind != "A" else None
    return SimTopFrame(image, a_px, b_px)


def sim_top_frame(
    rng: np.random.Generator, kind: str, stains: str = "none", *, max_offset_um: float = 30.0
) -> SimTopFrame:
    """A random simulated top view in focus: `random_sim_scene` rendered by `render_sim`."""
    return render_sim(random_sim_scene(rng, kind, stains, max_offset_um=max_offset_um), rng)
