"""UV lamp, vacuum sucker and the glue between A and B: dose, cure, bond, and the release interlock."""

from __future__ import annotations

import math

import numpy as np

from devices.clock import NS_PER_S, Clock
from devices.protocols import InterlockError
from devices.sim.config import GlueConfig
from devices.sim.world import World


class Glue:
    """The glue on A's lower surface: UV dose at nominal intensity, cure once the dose is reached, and a
    bond if the gap at that moment is within the bonding range. An event source of the world (the cure
    happens at its exact time, whenever the world is next synced).
    """

    def __init__(self, cfg: GlueConfig, world: World) -> None:
        self._cfg, self._world = cfg, world
        self._dose_before_s = 0.0
        self._on_since_ns: int | None = None
        self.cured = False
        self.bonded = False
        self.cure_gap_um: float | None = None
        world.add_event_source(self)

    def exposure_on(self, t_ns: int) -> None:
        if self._on_since_ns is None:
            self._on_since_ns = t_ns

    def exposure_off(self, t_ns: int) -> None:
        if self._on_since_ns is not None:
            self._dose_before_s = self.dose_s(t_ns)
            self._on_since_ns = None

    def exposed(self) -> bool:
        return self._on_since_ns is not None

    def dose_s(self, t_ns: int) -> float:
        """Seconds of exposure at nominal intensity delivered up to t_ns."""
        if self._on_since_ns is None:
            return self._dose_before_s
        return self._dose_before_s + (t_ns - self._on_since_ns) / NS_PER_S * self._cfg.uv_intensity

    def next_event_ns(self) -> int | None:
        if self.cured or self._on_since_ns is None:
            return None
        remaining_s = max(0.0, self._cfg.cure_dose_s - self._dose_before_s) / self._cfg.uv_intensity
        return self._on_since_ns + math.ceil(remaining_s * NS_PER_S)

    def fire(self, t_ns: int) -> None:
        """The glue cures now; it bonds A to B if the gap is within range."""
        self.cured = True
        gap_um = self._world.gap_um()
        self.cure_gap_um = gap_um
        self.bonded = self._cfg.bond_gap_min_um <= gap_um <= self._cfg.bond_gap_max_um
        if self.bonded:
            self._world.attach_a_to_b()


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
        if not self._world.a_held():
            return
        uncured = not self._glue.cured
        b = self._world.b_pose()
        # A slides along B's floor: the shift lies in B's plane.
        shift = b.rotation @ np.array([math.cos(direction), math.sin(direction), 0.0]) * shift_um / 1000.0
        self._world.release_a(shift if uncured else np.zeros(3), uncured=uncured, by_fault=True)
