"""Test helpers for the simulated cell: waiting on stages and an oracle that places A using truth."""

from __future__ import annotations

import numpy as np

from devices.clock import SimClock
from devices.protocols import Stage
from devices.sim import SimCell, SimConfig
from devices.sim.geometry import rot_xyz

FLAT = SimConfig.model_validate({"placement": {"a_tilt_max_deg": 0.0, "b_tilt_max_deg": 0.0}})
# The contact physics, reachable only with the step interlock out of the way (as a fault could do).
FLAT_NO_STEP_LIMIT = FLAT.model_copy(update={"machine": FLAT.machine.model_copy(update={"interlock_max_step_mm": 5.0})})
# The same on the ideal world (exact parts, rigid stages, a rated lamp): for the tests of a mechanism's own
# figures (a collision's tilt, the cure at the rated dose, an oracle's accuracy).
IDEAL = SimConfig(world="ideal")
FLAT_IDEAL = FLAT.model_copy(update={"world": "ideal"})
FLAT_IDEAL_NO_STEP_LIMIT = FLAT_NO_STEP_LIMIT.model_copy(update={"world": "ideal"})


def settle(clock: SimClock, *stages: Stage, step_s: float = 0.05, limit_s: float = 120.0) -> None:
    """Advance the clock until no stage moves."""
    waited = 0.0
    while any(s.is_moving() for s in stages):
        clock.advance(step_s)
        waited += step_s
        assert waited < limit_s, "stage did not settle"


def a_center(cell: SimCell) -> np.ndarray:
    s = cell.truth_state()
    return np.array([s["a_center_x_mm"], s["a_center_y_mm"], s["a_center_z_mm"]])


def b_center(cell: SimCell) -> np.ndarray:
    s = cell.truth_state()
    return np.array([s["b_center_x_mm"], s["b_center_y_mm"], s["b_center_z_mm"]])


def move_a_to(cell: SimCell, clock: SimClock, goal_mm: np.ndarray, axes: str = "xyz") -> None:
    """Command W4 (through its true misalignment) so A's lower centre goes to `goal_mm` on `axes`."""
    M = rot_xyz(cell.config.machine.w4_axes_rotation_deg)
    delta_w4 = np.linalg.solve(M, np.asarray(goal_mm) - a_center(cell))
    target = cell.w4.target()
    goal = {axis: target[axis] + float(delta_w4["xyz".index(axis)]) for axis in axes}
    cell.w4.move_to(goal)
    settle(clock, cell.w4)


def oracle_insert(cell: SimCell, clock: SimClock, gap_um: float) -> None:
    """Put A over B's centre, then lower it to `gap_um` above the floor (x-y first, then z)."""
    b = b_center(cell)
    above = b + np.array([0.0, 0.0, 0.5])
    move_a_to(cell, clock, above)
    move_a_to(cell, clock, b + np.array([0.0, 0.0, gap_um / 1000.0]), axes="z")
    # One refinement: the first z move lands with the repeatability error and small axis coupling.
    move_a_to(cell, clock, b + np.array([0.0, 0.0, gap_um / 1000.0]), axes="xyz")
