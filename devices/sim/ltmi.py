"""The simulated laser triangulation sensor (LTMI) on W1: height of the topmost surface under its spot.

The ideal world's LTMI reads a point spot with a small noise and one bias per trial. With the paper world's
`ltmi` source on it reads a finite spot with the sensor's systematic errors, drift and more noise
(devices.sim.ltmi_model). Either way it keeps each returned reading's true error for the referee.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from devices.clock import NS_PER_S, Clock
from devices.protocols import DeviceError, LtmiReading
from devices.sim.config import LtmiConfig, SimConfig
from devices.sim.error_budget import LtmiErrors
from devices.sim.laser_spot import LaserSpot
from devices.sim.ltmi_model import LtmiErrorModel, paper_ltmi_errors
from devices.sim.stages import SimStage
from devices.sim.trial import Stain
from devices.sim.world import World


def on_stain(stains: Sequence[Stain], local_mm: np.ndarray) -> bool:
    """True if A's local point (mm) lies on a stain (dark: the laser's return is too weak)."""
    return any(math.hypot(local_mm[0] - s.x_mm, local_mm[1] - s.y_mm) <= s.radius_mm for s in stains)


class SimLtmi:
    """An LTMI implementing `devices.protocols.Ltmi`.

    The spot is at world (W1.x + dx, W1.y + dy) with the true offset (dx, dy) of the config; the reading is
    z(surface) - W1.z + noise + the trial's bias, in mm, taken when read. With `errors` (the paper world's
    `ltmi` source) the spot is finite and the sensor's errors are added (see devices.sim.ltmi_model).

    Truth (never reachable through the Ltmi protocol): `true_errors_um` holds, for each reading returned
    with a height, the reading minus the true height of the surface point at the spot's centre (plane plus
    shape), um; `true_error_surfaces` the surface each was on.

    Args:
        cfg: sensor constants.
        clock: the run's clock.
        rng: draws the noise.
        bias_um: this trial's bias.
        w1: the stage carrying C1 and the LTMI.
        world: the parts.
        stains: the stains on A's upper surface.
        errors: the paper world's LTMI errors for this trial, or None (the ideal world's LTMI).

    Attributes:
        stain_contrasts: each stain's contrast (1 - its level / A's level, in the order of `stains`), read by
            the finite spot; None: every stain fully dark.
    """

    name = "ltmi"

    def __init__(self, cfg: LtmiConfig, clock: Clock, rng: np.random.Generator, bias_um: float, w1: SimStage,
                 world: World, stains: Sequence[Stain], errors: LtmiErrorModel | None = None) -> None:
        self._cfg, self._clock, self._rng, self._bias_um = cfg, clock, rng, bias_um
        self._w1, self._world, self._stains = w1, world, tuple(stains)
        self._errors = errors
        self._start_ns = clock.now_ns()
        self.stain_contrasts: Sequence[float] | None = None
        self.true_errors_um: list[float] = []
        self.true_error_surfaces: list[str] = []
        self._reading_ns = round(cfg.reading_time_s * NS_PER_S)
        self._triggered_ns: int | None = None
        self._dropouts: list[int] = []
        self._dead_at_ns: int | None = None

    @staticmethod
    def paper_errors(config: SimConfig, rng: np.random.Generator) -> LtmiErrorModel | None:
        """The trial's `ltmi` error source drawn from its own stream `rng`, or None when the source is off."""
        return paper_ltmi_errors(config.error_table("ltmi"), config.source_scale("ltmi"), rng)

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
        # The paper world's extra noise comes from the source's own stream, also drawn for every reading.
        extra_noise_um = self._errors.draw_noise_um() if self._errors is not None else 0.0
        if self._dropouts and self._dropouts[0] <= now:
            self._dropouts.pop(0)
            return LtmiReading(None, now, "dropout")
        if self._errors is None:
            height_mm, reason = self._measure(noise_um)
        else:
            height_mm, reason = self._measure_spot(self._errors, noise_um + extra_noise_um, now)
        return LtmiReading(height_mm, now, reason)

    def true_errors(self) -> tuple[float, ...]:
        """Truth: every returned reading's error against the true height at the spot's centre, um, in order."""
        return tuple(self.true_errors_um)

    def spot_mm(self) -> tuple[float, float]:
        """Where the laser spot truly is now (world x, y in mm)."""
        w1 = self._w1.true_position()
        return w1["x"] + self._cfg.offset_mm[0], w1["y"] + self._cfg.offset_mm[1]

    def laser_spot(self) -> LaserSpot | None:
        """Truth: the laser's spot now, on the topmost surface under its centre (None over no surface), for
        the cameras to draw. Its size is the paper world's spot (the ideal world's reading is a point, but its
        light still makes a spot of the sensor's default size). Draws nothing from any stream."""
        self._world.sync()
        x, y = self.spot_mm()
        hit = self._world.surface_under(x, y)
        if hit is None:
            return None
        diameter = (self._errors.table.spot_diameter_um if self._errors is not None
                    else LtmiErrors().spot_diameter_um)
        return LaserSpot(x, y, hit[0], hit[1], diameter)

    def _measure(self, noise_um: float) -> tuple[float | None, str]:
        self._world.sync()
        x, y = self.spot_mm()
        hit = self._world.surface_under(x, y)
        if hit is None:
            return None, "no_surface"
        z_mm, surface, local = hit
        if surface == "a_upper" and on_stain(self._stains, local):
            return None, "stain"
        # The surface's shape (zero in the ideal world: z_mm + 0.0 is z_mm, bit for bit) under the point spot.
        z_mm = z_mm + float(self._world.surface_offset_um(surface, local[None, :2])[0]) / 1000.0
        w1_z = self._w1.true_position()["z"]
        height_mm = z_mm - w1_z + (noise_um + self._bias_um) / 1000.0
        if abs(height_mm) > self._cfg.range_mm:
            return None, "out_of_range"
        self._record(height_mm, z_mm - w1_z, surface)
        return height_mm, ""

    def _measure_spot(self, errors: LtmiErrorModel, noise_um: float, now_ns: int) -> tuple[float | None, str]:
        self._world.sync()
        contrasts = self.stain_contrasts if self.stain_contrasts is not None else (1.0,) * len(self._stains)
        run_time_s = (now_ns - self._start_ns) / NS_PER_S
        spot = errors.read(self._world, self.spot_mm(), self._stains, contrasts, run_time_s,
                           noise_um + self._bias_um)
        if spot.z_mm is None:
            return None, spot.reason
        w1_z = self._w1.true_position()["z"]
        height_mm = spot.z_mm - w1_z
        if abs(height_mm) > self._cfg.range_mm:
            return None, "out_of_range"
        self._record(height_mm, spot.true_z_mm - w1_z, spot.surface)
        return height_mm, ""

    def _record(self, height_mm: float, true_height_mm: float, surface: str) -> None:
        self.true_errors_um.append((height_mm - true_height_mm) * 1000.0)
        self.true_error_surfaces.append(surface)
