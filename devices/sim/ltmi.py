"""The simulated laser triangulation sensor (LTMI) on W1: height of the topmost surface under its spot."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from devices.clock import NS_PER_S, Clock
from devices.protocols import DeviceError, LtmiReading
from devices.sim.config import LtmiConfig
from devices.sim.stages import SimStage
from devices.sim.trial import Stain
from devices.sim.world import World


def on_stain(stains: Sequence[Stain], local_mm: np.ndarray) -> bool:
    """True if A's local point (mm) lies on a stain (dark: the laser's return is too weak)."""
    return any(math.hypot(local_mm[0] - s.x_mm, local_mm[1] - s.y_mm) <= s.radius_mm for s in stains)


class SimLtmi:
    """An LTMI implementing `devices.protocols.Ltmi`.

    The spot is at world (W1.x + dx, W1.y + dy) with the true offset (dx, dy) of the config; the reading is
    z(surface) - W1.z + noise + the trial's bias, in mm, taken when read.

    Args:
        cfg: sensor constants.
        clock: the run's clock.
        rng: draws the noise.
        bias_um: this trial's bias.
        w1: the stage carrying C1 and the LTMI.
        world: the parts.
        stains: the stains on A's upper surface.
    """

    name = "ltmi"

    def __init__(self, cfg: LtmiConfig, clock: Clock, rng: np.random.Generator, bias_um: float, w1: SimStage,
                 world: World, stains: Sequence[Stain]) -> None:
        self._cfg, self._clock, self._rng, self._bias_um = cfg, clock, rng, bias_um
        self._w1, self._world, self._stains = w1, world, tuple(stains)
        self._reading_ns = round(cfg.reading_time_s * NS_PER_S)
        self._triggered_ns: int | None = None
        self._dropouts: list[int] = []
        self._dead_at_ns: int | None = None

    def schedule_dropout(self, at_ns: int) -> None:
        """The first reading read at or after `at_ns` comes back empty (reason "dropout")."""
        self._dropouts.append(at_ns)
        self._dropouts.sort()

    def schedule_dead(self, at_ns: int) -> None:
        """Every read at or after `at_ns` raises DeviceError "ltmi_dead"."""
        self._dead_at_ns = at_ns if self._dead_at_ns is None else min(self._dead_at_ns, at_ns)

    def trigger(self) -> None:
        """Start one reading; it is ready reading_time_s later."""
        self._triggered_ns = self._clock.now_ns()

    def reading_ready(self) -> bool:
        """True once the triggered reading can be read."""
        t = self._triggered_ns
        return t is not None and self._clock.now_ns() >= t + self._reading_ns

    def read(self) -> LtmiReading:
        """The triggered reading (height in mm above C1's focal plane, or None with a reason).

        Raises DeviceError "ltmi_dead", "not_triggered" or "not_ready".
        """
        now = self._clock.now_ns()
        if self._dead_at_ns is not None and now >= self._dead_at_ns:
            raise DeviceError(self.name, "ltmi_dead", "no response from the LTMI")
        if self._triggered_ns is None:
            raise DeviceError(self.name, "not_triggered", "read() without trigger()")
        if now < self._triggered_ns + self._reading_ns:
            wait_s = (self._triggered_ns + self._reading_ns - now) / NS_PER_S
            raise DeviceError(self.name, "not_ready", f"reading not ready for another {wait_s:.3f} s")
        self._triggered_ns = None
        noise_um = float(self._rng.normal(0.0, self._cfg.noise_sigma_um))  # drawn always: stable streams
        if self._dropouts and self._dropouts[0] <= now:
            self._dropouts.pop(0)
            return LtmiReading(None, now, "dropout")
        height_mm, reason = self._measure(noise_um)
        return LtmiReading(height_mm, now, reason)

    def spot_mm(self) -> tuple[float, float]:
        """Where the laser spot truly is now (world x, y in mm)."""
        w1 = self._w1.true_position()
        return w1["x"] + self._cfg.offset_mm[0], w1["y"] + self._cfg.offset_mm[1]

    def _measure(self, noise_um: float) -> tuple[float | None, str]:
        self._world.sync()
        x, y = self.spot_mm()
        hit = self._world.surface_under(x, y)
        if hit is None:
            return None, "no_surface"
        z_mm, surface, local = hit
        if surface == "a_upper" and on_stain(self._stains, local):
            return None, "stain"
        height_mm = z_mm - self._w1.true_position()["z"] + (noise_um + self._bias_um) / 1000.0
        if abs(height_mm) > self._cfg.range_mm:
            return None, "out_of_range"
        return height_mm, ""
