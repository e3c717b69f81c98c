"""The paper world's imaging errors of the top view C1, drawn per trial (error source `imaging`).

What a real microscope adds to the ideal world's flat-shaded scene (devices.sim.error_budget.ImagingErrors
says where each magnitude comes from):
- textured, rough faces: A's upper face and B's top and floor carry a reflectance texture of their own
  (devices.sim.texture), fixed to the part, blurred with its defocus;
- uneven, drifting light: C1's ring light adds an unevenness of a per-trial shape to the fixed
  illumination field, and its level drifts linearly at a per-trial rate;
- stains of varying contrast: each stain's grey level is drawn within `stain_level` (the ideal world: all
  at [sim.stains] level).

Every draw comes from the source's own stream (SimCell.error_rng["imaging"]), split into one child per
purpose, so the stain count (the stain fault) changes neither the light nor the textures.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from devices.sim.config import SimConfig
from devices.sim.texture import SurfaceTexture
from devices.sim.trial import Stain


@dataclass(frozen=True)
class ImagingTrial:
    """One trial's imaging errors of C1 (`on` False: the ideal world's scene, nothing drawn).

    Attributes:
        on: the source acts (its scale > 0).
        stain_levels: each stain's grey level (8-bit, before light and illumination), in the order of the
            trial's stains.
        stain_contrasts: each stain's contrast, 1 - its level / A's level (the LTMI's dropout criterion).
        illumination: the extra unevenness, (rows, cols) float32 factor about 1 (fixed to C1), or None.
        light_drift_per_min: the light level's drift (share per minute of sim time).
        texture: the faces' reflectance texture (A and B read it half a tile apart: see
            devices.sim.views.TopView), or None.
    """

    on: bool
    stain_levels: tuple[float, ...]
    stain_contrasts: tuple[float, ...]
    illumination: np.ndarray | None = None
    light_drift_per_min: float = 0.0
    texture: SurfaceTexture | None = None

    def light_factor(self, t_s: float) -> float:
        """The drifting light level at `t_s` s of sim time after the cell's start (1 at the start, >= 0)."""
        return max(0.0, 1.0 + self.light_drift_per_min * t_s / 60.0)


def stain_contrasts(levels: Sequence[float], a_level: float) -> tuple[float, ...]:
    """Each stain's contrast against A's face: 1 - level / a_level (0: invisible, 1: black)."""
    return tuple(1.0 - lv / a_level for lv in levels)


def uneven_illumination(shape: tuple[int, int], unevenness: float, rng: np.random.Generator) -> np.ndarray:
    """A smooth per-trial illumination factor (rows, cols) float32 within 1 +- `unevenness`.

    The shape of a slightly misaligned ring light: a tilt in a random direction plus an off-centre hot spot
    falling off quadratically, mixed in a random proportion; zero mean before scaling, peak |.| = 1.
    """
    theta, mix = float(rng.uniform(0.0, 2.0 * math.pi)), float(rng.uniform(0.0, 1.0))
    x0, y0 = (float(c) for c in rng.uniform(-0.5, 0.5, size=2))
    rows, cols = shape
    x = np.linspace(-1.0, 1.0, cols, dtype=np.float32)
    y = np.linspace(-rows / cols, rows / cols, rows, dtype=np.float32)
    # Separable: a sum of a function of x and one of y, added as an outer sum (one pass over the frame).
    fx = mix * math.cos(theta) * x - (1.0 - mix) * (x - x0) ** 2
    fy = mix * math.sin(theta) * y - (1.0 - mix) * (y - y0) ** 2
    field = (fx - fx.mean())[None, :] + (fy - fy.mean())[:, None]
    peak = float(np.max(np.abs(field)))
    out = (1.0 + unevenness * field / peak).astype(np.float32) if peak > 0.0 else np.ones(shape, np.float32)
    out.setflags(write=False)
    return out


def draw_imaging(cfg: SimConfig, rng: np.random.Generator, stains: Sequence[Stain]) -> ImagingTrial:
    """The trial's imaging errors: drawn from `rng` (the source's own stream) when the source is on."""
    a_level = cfg.c1.a_level
    if cfg.source_scale("imaging") == 0.0:
        levels = tuple(cfg.stains.level for _ in stains)
        return ImagingTrial(False, levels, stain_contrasts(levels, a_level))
    table = cfg.error_table("imaging")
    stain_rng, light_rng, texture_rng = rng.spawn(3)
    lo, hi = table.stain_level
    levels = tuple(float(v) for v in stain_rng.uniform(lo, hi, size=len(stains)))
    illumination = uneven_illumination(cfg.c1.shape, table.illumination_unevenness, light_rng)
    drift = float(light_rng.uniform(-table.light_drift_per_min, table.light_drift_per_min))
    texture = (SurfaceTexture(texture_rng, table.texture_contrast, table.texture_scale_um, cfg.c1.um_per_px)
               if table.texture_contrast > 0.0 else None)
    return ImagingTrial(True, levels, stain_contrasts(levels, a_level), illumination, drift, texture)
