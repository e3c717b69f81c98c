"""`cell calibrate` on the simulated cell: the calibration routines run against a fresh simulated trial."""

from __future__ import annotations

from collections.abc import Callable

from behaviors.context import Preparation
from cell.calibration import calibrate_cell
from cell.config import CellConfig
from devices.clock import SimClock
from devices.sim import SimCell
from perception.calibration import CellCalibration


def preparation_of(sim: SimCell) -> Preparation:
    """The operator's preparation facts of a simulated trial, as the tree takes them."""
    n = sim.nominal
    return Preparation(a_center_xy_mm=(n.a_center_xy_mm[0], n.a_center_xy_mm[1]), a_top_z_mm=n.a_upper_z_mm,
                       b_center_xy_mm=(n.b_center_xy_mm[0], n.b_center_xy_mm[1]), b_floor_z_mm=n.b_floor_z_mm)


def calibrate_simulated_cell(config: CellConfig, seed: int,
                             progress: Callable[[str], object] | None = None) -> CellCalibration:
    """Run every calibration routine on a simulated session (seed `seed`) and return what it measured."""
    clock = SimClock()
    sim = SimCell(config.sim, seed, clock)
    say = (lambda text: progress(f"calibrate: {text}\n")) if progress else None
    from cell.telecentric_routine import calibrate_views

    beta_c2, beta_c3 = calibrate_views(sim, clock, progress=say)
    return calibrate_cell(sim.devices, clock, preparation_of(sim), config.process, beta_c2, beta_c3,
                          source=f"cell calibrate on the simulated cell, session seed {seed}", progress=say)
