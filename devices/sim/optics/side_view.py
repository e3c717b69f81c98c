"""C2's and C3's view: B's top edge as a back-lit silhouette, a straight edge at an angle.

A telecentric back light (a diffuser far behind B: uniform at any defocus) fills the field; B's body is
opaque and, lit only by stray light from the front, reads `body_level`. B's top edge is the occluding
contour at dz_um from the focal plane; it is blurred by that defocus's PSF (`psf`), composited over the
back light as in the top view (image = back * (1 - K*alpha) + K*(body alpha)), integrated, lit and exposed.
Angle as perception measures it: from the image u axis, positive toward +v; the body lies below the edge
(larger v), the edge's v at the centre column (cols - 1) / 2 is `v_at_center_px`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from devices.sim.optics import surfaces
from devices.sim.optics.psf import SIDE_OBJECTIVE, Objective, psf_kernel
from devices.sim.optics.sensor import SENSOR, Sensor, expose, integrate_pixels


@dataclass(frozen=True)
class SideScene:
    """The side view's frame shape (rows, cols), B's edge (angle deg, v px at the centre column, defocus
    um), the back light's and the body's levels, the light's gain and linear gradient (share at the frame's
    edge along u and v)."""

    shape: tuple[int, int]
    angle_deg: float
    v_at_center_px: float
    dz_um: float = 0.0
    background_level: float = 200.0
    body_level: float = 40.0
    light_gain: float = 1.0
    gradient: tuple[float, float] = (0.0, 0.0)


def side_radiance(scene: SideScene, objective: Objective = SIDE_OBJECTIVE) -> np.ndarray:
    """The noise-free image (float32 levels per pixel) the side camera forms of ``scene``."""
    s = objective.supersample
    body = surfaces.below_line(scene.shape, s, scene.angle_deg, scene.v_at_center_px)
    cover = cv2.filter2D(body, -1, psf_kernel(objective, scene.dz_um), borderType=cv2.BORDER_REPLICATE)
    # Uniform back light and body: one blurred coverage is the whole composite.
    subpx = np.float32(scene.background_level) + np.float32(scene.body_level - scene.background_level) * cover
    rows, cols = scene.shape
    x = (np.arange(cols, dtype=np.float32) - (cols - 1) / 2.0) / (cols / 2.0)
    y = (np.arange(rows, dtype=np.float32) - (rows - 1) / 2.0) / (rows / 2.0)
    light = np.float32(scene.light_gain) * (1.0 + scene.gradient[0] * x[None, :] + scene.gradient[1] * y[:, None])
    return integrate_pixels(subpx, s) * light


def render_side_view(scene: SideScene, rng: np.random.Generator, objective: Objective = SIDE_OBJECTIVE,
                     sensor: Sensor = SENSOR) -> np.ndarray:
    """The uint8 frame (rows, cols) the side camera reads of ``scene``: `side_radiance` exposed on ``sensor``."""
    return expose(side_radiance(scene, objective), rng, sensor)
