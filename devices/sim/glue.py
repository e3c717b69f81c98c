"""UV lamp, vacuum sucker and the glue between A and B: dose, cure, bond, and the release interlock.

The paper world's glue (error source `glue`, devices.sim.error_budget GlueErrors), drawn per trial from its
own stream (SimCell.error_rng["glue"]) by `draw_glue`:
- the lamp's true intensity is nominal times 1 +- intensity_spread (never below MIN_INTENSITY of nominal),
  so the glue cures after cure_dose_s / (uv_intensity * that factor) s of exposure. The lamp has no
  sensor: its `dose_s` reports seconds at its rated intensity (uv_intensity), as a timer-driven lamp does,
  so a dim lamp reports a dose the glue has not received;
- the glue shrinks by the drawn share of its thickness, all at the cure moment (`World.shrink_bond`): before
  it sets, the liquid's shrinkage only draws in more glue around A's rim; the shrinkage of the set glue
  pulls the bonded A towards B's floor (the sucker's compliance is neglected against the bond's stiffness);
- when the vacuum lets the bonded A go (commanded or lost), A shifts by release_shift_um in a random
  direction in B's plane: the sucker's lateral preload released into the fresh bond.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from devices.clock import NS_PER_S, Clock
from devices.protocols import InterlockError
from devices.sim.config import GlueConfig
from devices.sim.error_budget import GlueErrors
from devices.sim.world import World

MIN_INTENSITY = 0.1
"""The lamp's intensity never drops below this share of nominal, even at a high severity (a lamp that
dim is a dead lamp, a fault of its own: `uv-failure`)."""
MAX_SHRINKAGE = 0.9
"""The glue never shrinks by more than this share of its thickness, even at a high severity."""


@dataclass(frozen=True)
class GlueDraw:
    """This trial's glue and lamp (the `glue` error source).

    Attributes:
        intensity: the lamp's true intensity over its rated one (1: nominal).
        shrinkage: share of the glue's thickness lost in the cure (0..MAX_SHRINKAGE).
        release_shift_b_mm: (3,) the bonded A's shift in B's frame when the vacuum lets it go, mm (z = 0).
    """

    intensity: float = 1.0
    shrinkage: float = 0.0
    release_shift_b_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))


def draw_glue(table: GlueErrors, rng: np.random.Generator) -> GlueDraw:
    """This trial's glue from `table` (magnitudes already scaled by the severity; zeros: the ideal glue).

    Always four draws, as unit shares scaled by the table, so a severity scales the same trial's errors."""
    u_intensity = rng.uniform(-1.0, 1.0)
    u_shrink, u_shift, direction = rng.random(), rng.random(), rng.uniform(0.0, 2.0 * math.pi)
    intensity = max(MIN_INTENSITY, 1.0 + table.intensity_spread * u_intensity)
    lo_pct, hi_pct = table.shrinkage_percent
    shrinkage = min(MAX_SHRINKAGE, (lo_pct + (hi_pct - lo_pct) * u_shrink) / 100.0)
    lo_um, hi_um = table.release_shift_um
    shift_mm = (lo_um + (hi_um - lo_um) * u_shift) / 1000.0
    shift = np.array([math.cos(direction), math.sin(direction), 0.0]) * shift_mm
    return GlueDraw(float(intensity), float(shrinkage), shift)


class Glue:
    """The glue on A's lower surface: UV dose, cure once the dose is reached, and a bond if the gap at that
    moment (vibration included) is within the bonding range; then the shrinkage, and the shift when the
    vacuum lets A go. An event source of the world (the cure happens at its exact time, whenever the world
    is next synced).

    Args:
        cfg: the glue's constants.
        world: the parts.
        draw: this trial's lamp intensity, shrinkage and release shift (default: the ideal glue).
    """

    def __init__(self, cfg: GlueConfig, world: World, draw: GlueDraw | None = None) -> None:
        self._cfg, self._world = cfg, world
        self.draw = draw if draw is not None else GlueDraw()
        self._intensity = cfg.uv_intensity * self.draw.intensity  # the glue's true one, relative to nominal
        self._dose_before_s = 0.0  # as the lamp reports it (at its rated intensity)
        self._true_dose_before_s = 0.0  # as the glue receives it
        self._on_since_ns: int | None = None
        self._shifted = False
        self.cured = False
        self.bonded = False
        self.cure_gap_um: float | None = None
        """The gap (um) the glue set at, vibration included, before its shrinkage."""
        world.add_event_source(self)

    def exposure_on(self, t_ns: int) -> None:
        if self._on_since_ns is None:
            self._on_since_ns = t_ns

    def exposure_off(self, t_ns: int) -> None:
        if self._on_since_ns is not None:
            self._dose_before_s = self.dose_s(t_ns)
            self._true_dose_before_s = self.true_dose_s(t_ns)
            self._on_since_ns = None

    def exposed(self) -> bool:
        return self._on_since_ns is not None

    def dose_s(self, t_ns: int) -> float:
        """Seconds of exposure at nominal intensity up to t_ns as the lamp reports them: exposure time
        times its rated intensity (uv_intensity); the lamp cannot know this trial's intensity."""
        if self._on_since_ns is None:
            return self._dose_before_s
        return self._dose_before_s + (t_ns - self._on_since_ns) / NS_PER_S * self._cfg.uv_intensity

    def true_dose_s(self, t_ns: int) -> float:
        """Seconds of exposure at nominal intensity the glue has truly received up to t_ns."""
        if self._on_since_ns is None:
            return self._true_dose_before_s
        return self._true_dose_before_s + (t_ns - self._on_since_ns) / NS_PER_S * self._intensity

    def next_event_ns(self) -> int | None:
        if self.cured or self._on_since_ns is None:
            return None
        remaining_s = max(0.0, self._cfg.cure_dose_s - self._true_dose_before_s) / self._intensity
        return self._on_since_ns + math.ceil(remaining_s * NS_PER_S)

    def fire(self, t_ns: int) -> None:
        """The glue cures now; it bonds A to B if the gap (vibration included) is within range, and shrinks."""
        self.cured = True
        gap_um = self._world.gap_um(vibrating=True)
        self.cure_gap_um = gap_um
        self.bonded = self._cfg.bond_gap_min_um <= gap_um <= self._cfg.bond_gap_max_um
        if self.bonded:
            self._world.attach_a_to_b()
            self._world.shrink_bond(self.draw.shrinkage)

    def let_go(self) -> None:
        """The vacuum lets go of A: a bonded A shifts by this trial's release shift in B's plane (once)."""
        if self.bonded and not self._shifted:
            self._shifted = True
            if np.any(self.draw.release_shift_b_mm):
                self._world.shift_a_on_b(self.draw.release_shift_b_mm)


class SimUvLamp:
    """The UV source implementing `devices.protocols.UvLamp`; the `uv-failure` fault kills it."""

    name = "uv"

    def __init__(self, glue: Glue, world: World, clock: Clock) -> None:
        self._glue, self._world, self._clock = glue, world, clock
        self._failed = False

    def uv_on(self) -> None:
        """Switch on (idempotent). After a lamp failure nothing happens (and is_on() stays False)."""
        self._world.sync()
        if not self._failed:
            self._glue.exposure_on(self._clock.now_ns())

    def uv_off(self) -> None:
        """Switch off (idempotent)."""
        self._world.sync()
        self._glue.exposure_off(self._clock.now_ns())

    def is_on(self) -> bool:
        """True while the lamp shines (False after a lamp failure)."""
        self._world.sync()  # a scheduled lamp failure may have happened since the last call
        return self._glue.exposed()

    def dose_s(self) -> float:
        """Seconds of exposure at nominal intensity delivered since the run started."""
        self._world.sync()
        return self._glue.dose_s(self._clock.now_ns())

    def fail(self, t_ns: int) -> None:
        """The lamp dies at t_ns (fault): off, and deaf to uv_on from now on."""
        self._glue.exposure_off(t_ns)
        self._failed = True


class SimVacuum:
    """The vacuum sucker on W4 implementing `devices.protocols.Vacuum`.

    The release-before-cure interlock lives here: `vacuum_off()` is refused while the glue is not cured.
    `force_release()` bypasses it (for the vacuum-loss fault): A then shifts and `released_uncured` is set.
    """

    name = "vacuum"

    def __init__(self, cfg: GlueConfig, glue: Glue, world: World, rng: np.random.Generator) -> None:
        self._cfg, self._glue, self._world, self._rng = cfg, glue, world, rng
        self._on = True  # the preparation left A held

    def vacuum_on(self) -> None:
        """Switch the suction on (idempotent). It does not pick A up again once A has been let go."""
        self._world.sync()
        self._on = True

    def vacuum_off(self) -> None:
        """Release A. Refused (InterlockError "release_before_cure") while the glue is not cured."""
        self._world.sync()
        if not self._on:
            return
        if not self._glue.cured:
            raise InterlockError(self.name, "release_before_cure",
                                 "vacuum_off refused: the glue is not cured (releasing now would shift A)")
        self._on = False
        self._glue.let_go()
        self._world.release_a(np.zeros(3), uncured=False)

    def is_on(self) -> bool:
        """True while the suction is on (False after a release or a vacuum loss)."""
        self._world.sync()  # a scheduled vacuum loss may have happened since the last call
        return self._on

    def force_release(self, t_ns: int | None = None) -> None:
        """Lose the vacuum regardless of the glue: an uncured A shifts by 5-20 um in a random direction."""
        self._world.sync()
        self._on = False
        lo_um, hi_um = self._cfg.release_shift_um
        # Drawn always, so the random stream does not depend on the cure state.
        shift_um, direction = self._rng.uniform(lo_um, hi_um), self._rng.uniform(0.0, 2.0 * math.pi)
        self._glue.let_go()
        if not self._world.a_held():
            return
        uncured = not self._glue.cured
        b = self._world.b_pose()
        # A slides along B's floor: the shift lies in B's plane.
        shift = b.rotation @ np.array([math.cos(direction), math.sin(direction), 0.0]) * shift_um / 1000.0
        self._world.release_a(shift if uncured else np.zeros(3), uncured=uncured, by_fault=True)
