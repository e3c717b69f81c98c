"""C1's top view: A's ring over B's counterbore floor, top face and hole, each face blurred by the PSF of
its own defocus and composited in occlusion order, then integrated, lit and exposed.

Compositing, far to near: the image so far is covered by a nearer face in proportion to that face's
blurred coverage, and the face adds its blurred radiance: image = image * (1 - K*alpha) + K*(L alpha),
with K the face's PSF. A face's occluding rim is then blurred by its own defocus, the standard layered
model of defocus with occlusion (exact for a face in focus; for a face out of focus it misses only the
light that would reach the lens past the rim from behind, a sub-per-cent share at these NAs).

Geometry (SPEC 3): A's upper surface at dz_um from the focal plane (+ toward the lens), B's counterbore
floor at its own dz, B's top face `counterbore_depth_um` above the floor, B's hole a dark through-hole
(seen at the floor's depth: its rim is the floor's edge and nothing comes back from inside), and a far
background (the table, millimetres below: uniform at any defocus) where neither part is.
Levels are the grey level each face gives under the nominal light (the simulator's defaults: A 200, B's
floor 130, top 90, hole 15, background 30); light and illumination multiply after the blur (they vary
over millimetres, the PSF over micrometres).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from devices.sim.optics import surfaces
from devices.sim.optics.psf import C1_OBJECTIVE, MAX_DEFOCUS_UM, Objective, psf_kernel
from devices.sim.optics.sensor import SENSOR, Sensor, expose, integrate_pixels


@dataclass(frozen=True)
class PartA:
    """A, the ring: centre (u, v) px in the frame (the truth), radii um, its upper surface's defocus um."""

    center_px: tuple[float, float]
    inner_radius_um: float = 500.0
    outer_radius_um: float = 1500.0
    dz_um: float = 0.0
    level: float = 200.0
    texture_contrast: float = 0.06


@dataclass(frozen=True)
class PartB:
    """B, the groupware: centre (u, v) px of its hole and counterbore (coaxial), radii um, the floor's
    defocus um (its top face is counterbore_depth_um nearer the lens)."""

    center_px: tuple[float, float]
    hole_radius_um: float = 500.0
    counterbore_radius_um: float = 1525.0
    outer_radius_um: float = 4000.0
    counterbore_depth_um: float = 60.0
    floor_dz_um: float = 0.0
    floor_level: float = 130.0
    top_level: float = 90.0
    hole_level: float = 15.0
    texture_contrast: float = 0.06


@dataclass(frozen=True)
class Stain:
    """A round dark stain on A's upper surface: centre (u, v) px, diameter um, the grey level it reads
    under the nominal light, its soft rim as a share of its radius."""

    center_px: tuple[float, float]
    diameter_um: float
    level: float = 50.0
    softness: float = 0.25


@dataclass(frozen=True)
class TopScene:
    """What C1 sees: the frame's shape (rows, cols), the parts (either may be absent), stains on A, the
    far background's level, the faces' texture correlation length um, and the light: a global gain, a
    linear gradient (share at the frame's edge, along u and v) and a ring light's radial fall-off (share
    at the frame's corner)."""

    shape: tuple[int, int]
    a: PartA | None = None
    b: PartB | None = None
    stains: tuple[Stain, ...] = field(default_factory=tuple)
    background_level: float = 30.0
    texture_scale_um: float = 10.0
    light_gain: float = 1.0
    gradient: tuple[float, float] = (0.0, 0.0)
    falloff: float = 0.0


def _blur(image: np.ndarray, objective: Objective, dz_um: float) -> np.ndarray:
    kernel = psf_kernel(objective, float(np.clip(dz_um, -MAX_DEFOCUS_UM, MAX_DEFOCUS_UM)))
    # filter2D correlates; the PSF of a round pupil is point-symmetric, so that is the convolution.
    return cv2.filter2D(image, -1, kernel, borderType=cv2.BORDER_REPLICATE)


def _over(acc: np.ndarray, alpha: np.ndarray, radiance: np.ndarray, objective: Objective,
          dz_um: float) -> np.ndarray:
    """``acc`` seen behind a face of coverage ``alpha`` and radiance ``radiance`` at ``dz_um``."""
    blurred_light = _blur(np.ascontiguousarray(radiance * alpha, dtype=np.float32), objective, dz_um)
    if bool(np.all(alpha >= 1.0)):
        return blurred_light
    cover = _blur(np.ascontiguousarray(alpha, dtype=np.float32), objective, dz_um)
    return acc * (np.float32(1.0) - cover) + blurred_light


def _illumination(shape: tuple[int, int], scene: TopScene) -> np.ndarray:
    rows, cols = shape
    x = (np.arange(cols, dtype=np.float32) - (cols - 1) / 2.0) / (cols / 2.0)
    y = (np.arange(rows, dtype=np.float32) - (rows - 1) / 2.0) / (rows / 2.0)
    r2 = (x[None, :] ** 2 + y[:, None] ** 2) / 2.0  # 1 at the corners
    gx, gy = scene.gradient
    return np.float32(scene.light_gain) * (1.0 + gx * x[None, :] + gy * y[:, None] - scene.falloff * r2)


def top_radiance(scene: TopScene, rng: np.random.Generator, objective: Objective = C1_OBJECTIVE) -> np.ndarray:
    """The noise-free image (float32 levels per pixel, not quantised) C1 forms of ``scene``; the faces'
    textures are drawn from ``rng``."""
    s = objective.supersample
    shape = scene.shape
    um = objective.um_per_px
    acc = np.full((shape[0] * s, shape[1] * s), scene.background_level, np.float32)
    b = scene.b
    if b is not None:
        r = surfaces.radius_map(shape, s, b.center_px)
        footprint = surfaces.inside_circle(r, b.outer_radius_um / um, s)
        hole = surfaces.inside_circle(r, b.hole_radius_um / um, s)
        floor_tex = surfaces.texture(shape, s, rng, b.texture_contrast, scene.texture_scale_um, um)
        floor = b.floor_level * floor_tex * (1.0 - hole) + np.float32(b.hole_level) * hole
        acc = _over(acc, footprint, floor, objective, b.floor_dz_um)
        top = surfaces.annulus(r, b.counterbore_radius_um / um, b.outer_radius_um / um, s)
        top_tex = surfaces.texture(shape, s, rng, b.texture_contrast, scene.texture_scale_um, um)
        acc = _over(acc, top, np.float32(b.top_level) * top_tex, objective, b.floor_dz_um + b.counterbore_depth_um)
    a = scene.a
    if a is not None:
        r = surfaces.radius_map(shape, s, a.center_px)
        ring = surfaces.annulus(r, a.inner_radius_um / um, a.outer_radius_um / um, s)
        light = np.float32(a.level) * surfaces.texture(shape, s, rng, a.texture_contrast, scene.texture_scale_um, um)
        if scene.stains:
            spots = [(st.center_px[0], st.center_px[1], 0.5 * st.diameter_um / um, st.level, st.softness)
                     for st in scene.stains]
            light *= surfaces.stain_factor(shape, s, spots, a.level)
        acc = _over(acc, ring, light, objective, a.dz_um)
    return integrate_pixels(acc, s) * _illumination(shape, scene)


def render_top_view(scene: TopScene, rng: np.random.Generator, objective: Objective = C1_OBJECTIVE,
                    sensor: Sensor = SENSOR) -> np.ndarray:
    """The uint8 frame (rows, cols) C1 reads of ``scene``: `top_radiance` exposed on ``sensor``."""
    return expose(top_radiance(scene, rng, objective), rng, sensor)
