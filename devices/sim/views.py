"""What the three cameras see: the scene of A and B drawn through each camera's orthographic model.

C1 (top, on W1): x = W1.x + (u - uc) * delta, y = W1.y + (v - vc) * delta, focal plane at z = W1.z; every
surface is blurred by its own defocus. C2 (front) and C3 (side) are fixed, rotated by their true
(paper-calibrated) angles against W1, and see B's back-lit silhouette, or, in the ball scene of the
telecentric calibration, the calibration ball's.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from devices.clock import NS_PER_S, Clock
from devices.sim.config import PartsConfig, StainConfig, TopCameraConfig
from devices.sim.frame_conditions import FrameConditions
from devices.sim.geometry import Pose
from devices.sim.imaging import ImagingTrial
from devices.sim.laser_spot import PEAK_LEVEL_ON_A, LaserSpot
from devices.sim.render import (
    NoiseBank,
    finish,
    illumination_field,
    paint_gaussian_spot,
    paint_ring,
    paint_spot_on_ring,
)
from devices.sim.texture import TILE_PX, PlacedTexture
from devices.sim.trial import Stain

MIN_TEXTURE_RMS_LEVELS = 0.5
"""A face's texture under this rms (grey levels) is drawn flat (imaging source)."""


def defocus_sigma_px(cfg: TopCameraConfig, dz_um: float) -> float:
    """Blur sigma (px) of a surface `dz_um` from C1's focal plane.

    Quadratic inside the depth of field (sigma_in_focus at 0, sigma_at_dof at the DOF edge), then linear
    growth per um beyond it, capped.
    """
    dof = cfg.depth_of_field_um
    a = abs(dz_um)
    if a <= dof:
        sigma = cfg.sigma_in_focus_px + (cfg.sigma_at_dof_px - cfg.sigma_in_focus_px) * (a / dof) ** 2
    else:
        sigma = cfg.sigma_at_dof_px + cfg.blur_px_per_um * (a - dof)
    return min(sigma, cfg.sigma_max_px)


class TopView:
    """Renders C1 frames: B's top (its outer disc), counterbore floor and hole, then A's ring and stains, and
    the LTMI's laser spot when it falls inside the field (in this cell's geometry it never does: see
    devices.sim.laser_spot).

    Args:
        imaging: the trial's imaging errors (paper world: textured faces, uneven and drifting light, each
            stain's level); None or off: the ideal world's flat-shaded scene.
        clock: the run's clock, for the light's drift (needed when `imaging` is on).
    """

    def __init__(
        self, cfg: TopCameraConfig, parts: PartsConfig, stains: StainConfig, noise: NoiseBank,
        imaging: ImagingTrial | None = None, clock: Clock | None = None,
    ) -> None:
        self._cfg, self._parts, self._noise = cfg, parts, noise
        self._stain_level, self._stain_softness = stains.level, stains.edge_softness
        self._illumination = illumination_field(cfg.shape, cfg.illumination_gradient)
        self._imaging = imaging if imaging is not None and imaging.on else None
        self._clock, self._start_ns = clock, clock.now_ns() if clock is not None else 0
        if self._imaging is not None and self._imaging.illumination is not None:
            # The ring light's unevenness on top of the fixed field: one product per trial, not per frame.
            field = self._illumination * self._imaging.illumination
            field.setflags(write=False)
            self._illumination = field

    def _textures(
        self, b_anchor: tuple[float, float], s_top: float, s_floor: float, a_anchor: tuple[float, float],
        s_a: float, k: float,
    ) -> tuple[PlacedTexture | None, PlacedTexture | None, PlacedTexture | None]:
        """B's top, B's floor and A's face textures placed in this frame (None: flat).

        A face so far out of focus that its texture's rms is under MIN_TEXTURE_RMS_LEVELS is drawn flat:
        below the 8-bit step and a tenth of the noise, it would cost a frame-sized product for nothing.
        """
        im, cfg = self._imaging, self._cfg
        if im is None:
            return None, None, None
        def placed(blur_px: float, level: float, anchor: tuple[float, float]) -> PlacedTexture | None:
            tex = im.texture
            if tex is None or tex.rms(blur_px) * level * k < MIN_TEXTURE_RMS_LEVELS:
                return None
            return PlacedTexture(tex.tile(blur_px), anchor)

        # One texture field serves both parts, so that one set of blur levels is computed per trial: A reads
        # it about the tile's centre, B half a tile (1.8 mm in x and in y) away from it. Both read the same
        # place of the field at a frame point only when their centres are exactly that far apart, so they
        # are two independent surfaces to anything this cell measures. B's top and floor are two faces of one
        # part: one anchor (its floor centre), each its own blur.
        b_shifted = (b_anchor[0] + TILE_PX / 2, b_anchor[1] + TILE_PX / 2)
        return (placed(s_top, cfg.b_top_level, b_shifted),
                placed(s_floor, cfg.b_floor_level, b_shifted),
                placed(s_a, cfg.a_level, a_anchor))

    def _paint_laser(self, img: np.ndarray, laser: LaserSpot, px: Callable[[np.ndarray], tuple[float, float]],
                     sigma: Callable[[np.ndarray], float]) -> None:
        """Add the laser's spot: a Gaussian of its own size widened by the lit surface's defocus (and the
        pixel's area), with the light of a focused spot on A's face spread over it, scaled by the lit
        surface's brightness against A's. The ring light's level does not dim it (its own source)."""
        cfg = self._cfg
        centre = np.array([laser.x_mm, laser.y_mm, laser.z_mm])
        u, v = px(centre)
        own_px = laser.diameter_um / 4.0 / cfg.um_per_px
        width_px = math.sqrt(own_px * own_px + sigma(centre) ** 2 + 1.0 / 12.0)
        focused_px = math.sqrt(own_px * own_px + cfg.sigma_in_focus_px ** 2 + 1.0 / 12.0)
        levels = {"a_upper": cfg.a_level, "b_floor": cfg.b_floor_level, "b_top": cfg.b_top_level}
        reflectance = levels.get(laser.surface, cfg.background_level) / cfg.a_level
        peak = PEAK_LEVEL_ON_A * reflectance * (focused_px / width_px) ** 2
        paint_gaussian_spot(img, u, v, width_px, peak)

    def _light_drift(self) -> float:
        if self._imaging is None or self._clock is None:
            return 1.0
        return self._imaging.light_factor((self._clock.now_ns() - self._start_ns) / NS_PER_S)

    def render(
        self,
        w1_mm: Sequence[float],
        a: Pose | None,
        b: Pose,
        stains: Sequence[Stain],
        cond: FrameConditions,
        rng: np.random.Generator,
        laser: LaserSpot | None = None,
    ) -> np.ndarray:
        """One (rows, cols) uint8 frame with C1 at world `w1_mm` = (x, y, z) and the parts at their poses;
        `laser`: the LTMI's spot where it truly is (None: over no surface, nothing lit)."""
        cfg, parts = self._cfg, self._parts
        rows, cols = cfg.shape
        mm_per_px = cfg.um_per_px / 1000.0
        uc, vc = (cols - 1) / 2.0 + cond.offset_px[0], (rows - 1) / 2.0 + cond.offset_px[1]
        x0, y0, z0 = w1_mm

        def px(p: np.ndarray) -> tuple[float, float]:
            return uc + (p[0] - x0) / mm_per_px, vc + (p[1] - y0) / mm_per_px

        def sigma(p: np.ndarray) -> float:
            return defocus_sigma_px(cfg, (p[2] - z0) * 1000.0)

        k = cond.light if self._imaging is None else cond.light * self._light_drift()
        img = np.full(cfg.shape, cfg.background_level * k, dtype=np.float32)
        top = b.origin_mm + parts.b_counterbore_depth_mm * b.normal
        floor = b.origin_mm
        s_top, s_floor = sigma(top), sigma(floor)
        upper = a.origin_mm + parts.a_thickness_mm * a.normal if a is not None else floor
        s_a = sigma(upper)
        tex_top, tex_floor, tex_a = self._textures(px(floor), s_top, s_floor, px(upper), s_a, k)
        paint_ring(img, *px(top), parts.b_outer_radius_mm / mm_per_px, None, s_top, cfg.b_top_level * k, tex_top)
        paint_ring(img, *px(floor), parts.b_counterbore_radius_mm / mm_per_px, None, s_floor,
                   cfg.b_floor_level * k, tex_floor)
        paint_ring(img, *px(floor), parts.b_hole_radius_mm / mm_per_px, None, s_floor, cfg.b_hole_level * k)
        if a is not None:
            au, av = px(upper)
            r_out, r_in = parts.a_outer_radius_mm / mm_per_px, parts.a_inner_radius_mm / mm_per_px
            paint_ring(img, au, av, r_out, r_in, s_a, cfg.a_level * k, tex_a)
            levels = self._imaging.stain_levels if self._imaging is not None else ()
            for i, stain in enumerate(stains):
                p = upper + a.rotation @ np.array([stain.x_mm, stain.y_mm, 0.0])
                su, sv = px(p)
                radius = stain.radius_mm / mm_per_px
                soft = self._stain_softness * radius
                level = levels[i] if i < len(levels) else self._stain_level
                paint_spot_on_ring(img, (su, sv, radius, soft), (au, av, r_out, r_in), s_a, level * k)
        if laser is not None:
            self._paint_laser(img, laser, px, sigma)
        return finish(img, self._illumination, self._noise.sample(rng, cfg.noise_sigma_levels))


# The side views live in devices.sim.side_view; re-exported here for the callers of this module.
from devices.sim.side_view import SideView, camera_rotation  # noqa: E402

__all__ = ["FrameConditions", "SideView", "TopView", "camera_rotation", "defocus_sigma_px"]
