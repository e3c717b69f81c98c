"""Per-frame disturbances of one camera: light level and vibration, with the light-change and vibration
faults as scheduled steps.
"""

from __future__ import annotations

import math

import numpy as np

from devices.clock import NS_PER_S
from devices.sim.config import DisturbanceConfig
from devices.sim.views import FrameConditions


class FrameDisturbance:
    """Draws the light factor and image offset (px) of each frame of one camera."""

    def __init__(self, cfg: DisturbanceConfig, rng: np.random.Generator) -> None:
        self._cfg, self._rng = cfg, rng
        self._light_steps: list[tuple[int, float]] = []
        self._shaking: list[tuple[int, int]] = []

    def add_light_step(self, at_ns: int, step: float) -> None:
        """From `at_ns` on the light is multiplied by (1 + step) (the light-change fault)."""
        self._light_steps.append((at_ns, step))

    def add_vibration(self, at_ns: int, duration_s: float) -> None:
        """From `at_ns`, for `duration_s`, a share of frames is shaken by 1-2 px (the vibration fault)."""
        self._shaking.append((at_ns, at_ns + round(duration_s * NS_PER_S)))

    def draw(self, t_ns: int) -> FrameConditions:
        """The conditions of a frame taken at `t_ns`."""
        cfg, rng = self._cfg, self._rng
        # Always the same six draws per frame, so a fault never shifts the random stream of later frames.
        jitter = rng.uniform(-cfg.light_jitter, cfg.light_jitter)
        du, dv = rng.normal(0.0, cfg.vibration_sigma_px, size=2)
        shake_u, shake_mag = rng.random(), rng.uniform(*cfg.vibration_fault_px)
        shake_dir = rng.uniform(0.0, 2.0 * math.pi)
        light = 1.0 + jitter
        for at_ns, step in self._light_steps:
            if t_ns >= at_ns:
                light *= 1.0 + step
        if any(t0 <= t_ns < t1 for t0, t1 in self._shaking) and shake_u < cfg.vibration_fault_share:
            du += shake_mag * math.cos(shake_dir)
            dv += shake_mag * math.sin(shake_dir)
        return FrameConditions(light=float(light), offset_px=(float(du), float(dv)))
