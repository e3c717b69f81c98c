"""The operator's preparation facts of a simulated trial, in the form the tree takes them."""

from __future__ import annotations

from behaviors.context import Preparation
from devices.sim import SimCell


def preparation_of(sim: SimCell) -> Preparation:
    """Where the operator placed A and B (nominal, not truth): world mm."""
    n = sim.nominal
    return Preparation(a_center_xy_mm=(n.a_center_xy_mm[0], n.a_center_xy_mm[1]), a_top_z_mm=n.a_upper_z_mm,
                       b_center_xy_mm=(n.b_center_xy_mm[0], n.b_center_xy_mm[1]), b_floor_z_mm=n.b_floor_z_mm)
