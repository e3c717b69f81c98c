"""`cell calibrate` on the simulated cell: the calibration routines run against a fresh simulated trial."""

from __future__ import annotations

from collections.abc import Callable

from cell.calibration import calibrate_cell
from cell.config import CellConfig
from cell.preparation import preparation_of
from devices.clock import SimClock
from devices.sim import SimCell
from perception.calibration import CellCalibration


def calibrate_simulated_cell(config: CellConfig, seed: int,
                             progress: Callable[[str], object] | None = None) -> CellCalibration:
    """Run every calibration routine on a simulated session (seed `seed`) and return what it measured."""
    clock = SimClock()
    sim = SimCell(config.sim, seed, clock)
    say = (lambda text: progress(f"calibrate: {text}\n")) if progress else None
    from cell.telecentric_routine import calibrate_views

    views = calibrate_views(sim, clock, progress=say)
    source = f"cell calibrate on the simulated cell ({config.sim.world} world), session seed {seed}"
    return calibrate_cell(sim.devices, clock, preparation_of(sim), config.process, views, source=source,
                          progress=say)
