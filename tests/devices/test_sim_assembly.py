"""An oracle assembly on the simulator (truth in place of perception): the physics allows the paper's
result, with the paper's order of steps. On the ideal world: the oracle cures for the rated dose's time,
which the paper world's dimmer lamps (its glue source) do not reach.
"""

import math

import numpy as np
import pytest

from devices.clock import SimClock
from devices.sim import SimCell
from devices.sim.views import camera_rotation
from tests.devices.helpers import IDEAL, b_center, move_a_to, settle


def view_angles_deg(cell: SimCell, n: np.ndarray) -> np.ndarray:
    """(phi_x, phi_y) of eqs (6)-(7): the normal as seen by C2 and C3."""
    n2 = camera_rotation(cell.config.c2.beta_deg) @ n
    n3 = camera_rotation(cell.config.c3.beta_deg) @ n
    return np.degrees([math.pi / 2 - math.atan(n2[0] / n2[2]), math.pi / 2 - math.atan(n3[1] / n3[2])])


def normals(cell: SimCell) -> tuple[np.ndarray, np.ndarray]:
    s = cell.truth_state()
    return (np.array([s["a_normal_x"], s["a_normal_y"], s["a_normal_z"]]),
            np.array([s["b_normal_x"], s["b_normal_y"], s["b_normal_z"]]))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_oracle_assembly_meets_the_paper(seed: int) -> None:
    clock = SimClock()
    cell = SimCell(IDEAL, seed, clock)
    # Stage I: B's attitude to A's through W5 with J1 = I (as the paper calibrated it).
    for _ in range(8):
        n_a, n_b = normals(cell)
        error = view_angles_deg(cell, n_b) - view_angles_deg(cell, n_a)
        target = cell.w5.target()
        cell.w5.move_to({"theta_x": target["theta_x"] - error[0], "theta_y": target["theta_y"] - error[1]})
        settle(clock, cell.w5)
    assert cell.truth()["attitude_deg"] < 0.05
    # Stage II: x-y first, then z, then a refinement.
    b = b_center(cell)
    move_a_to(cell, clock, b + np.array([0.0, 0.0, 0.3]))
    move_a_to(cell, clock, b + np.array([0.0, 0.0, 0.010]), axes="z")
    move_a_to(cell, clock, b + np.array([0.0, 0.0, 0.010]))
    truth = cell.truth()
    assert truth["collisions"] == 0
    assert truth["center_um"] < 3.0
    assert abs(truth["depth_um"]) < 2.0
    # Stage III: cure, release, lift.
    cell.uv.uv_on()
    clock.advance(10.5)
    cell.uv.uv_off()
    cell.vacuum.vacuum_off()
    cell.w4.move_to({"z": cell.w4.target()["z"] + 1.0})
    settle(clock, cell.w4)
    truth = cell.truth()
    assert truth["bonded"]
    assert truth["cured"]
    assert not truth["released_uncured"]
    assert truth["center_um"] < 3.0
    assert abs(truth["depth_um"]) < 2.0
    assert truth["attitude_deg"] < 0.3
