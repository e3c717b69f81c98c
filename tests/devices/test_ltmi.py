import numpy as np
import pytest

from devices.clock import SimClock
from devices.protocols import DeviceError
from devices.sim import SimCell, SimConfig
from tests.devices.helpers import a_center, b_center, settle

# The LTMI's statistics and no-reading cases as the ideal world makes them (the paper world's `ltmi` source
# adds its own errors: tests/devices/test_ltmi_errors.py).
IDEAL = SimConfig(world="ideal")
OFFSET = np.array(IDEAL.ltmi.offset_mm)  # the laser's true offset from C1 (as built, commit 7100136)


def aim(cell: SimCell, clock: SimClock, point_xy: np.ndarray, z: float | None = None) -> None:
    """Put the laser spot on a world point with the TRUE offset (a perfectly calibrated cell)."""
    goal = {"x": float(point_xy[0] - OFFSET[0]), "y": float(point_xy[1] - OFFSET[1])}
    if z is not None:
        goal["z"] = z
    cell.w1.move_to(goal)
    settle(clock, cell.w1)


def read(cell: SimCell, clock: SimClock):
    cell.ltmi.trigger()
    assert not cell.ltmi.reading_ready()
    clock.advance(0.2)
    assert cell.ltmi.reading_ready()
    return cell.ltmi.read()


def test_height_of_a_on_its_ring() -> None:
    clock = SimClock()
    cell = SimCell(IDEAL, 11, clock)
    a = a_center(cell)
    s = cell.truth_state()
    n = np.array([s["a_normal_x"], s["a_normal_y"], s["a_normal_z"]])
    upper = a + 0.030 * n
    point = upper[:2] + np.array([1.0, 0.0])
    aim(cell, clock, point)
    reading = read(cell, clock)
    # Height of A's (tilted) upper plane at that point, above the focal plane W1.z.
    z_true = upper[2] - (n[0] * 1.0) / n[2]
    expected_mm = z_true - cell.w1.true_position()["z"]
    assert reading.reason == ""
    assert reading.height_mm == pytest.approx(expected_mm, abs=(0.5 + 5 * 0.3) / 1000.0)
    assert reading.t_ns == clock.now_ns()


def test_noise_and_bias_statistics() -> None:
    clock = SimClock()
    cell = SimCell(IDEAL, 12, clock)
    aim(cell, clock, a_center(cell)[:2] + np.array([0.0, 1.0]))
    heights = np.array([read(cell, clock).height_mm for _ in range(300)]) * 1000.0
    assert 0.25 < heights.std() < 0.35
    bias = cell.trial.ltmi_bias_um
    assert abs(bias) <= 0.5


@pytest.mark.parametrize(
    ("where", "reason"),
    [("hole", "no_surface"), ("off", "no_surface"), ("far", "out_of_range")],
)
def test_no_reading_cases(where: str, reason: str) -> None:
    clock = SimClock()
    cell = SimCell(SimConfig(), 13, clock)
    a, b = a_center(cell), b_center(cell)
    if where == "hole":
        aim(cell, clock, b[:2], z=b[2])  # B's through hole
    elif where == "off":
        aim(cell, clock, np.array([7.5, 8.0]))  # off every part, W1 within its +-20 mm with the as-built offset
    else:
        aim(cell, clock, a[:2] + np.array([1.0, 0.0]), z=2.5)
    reading = read(cell, clock)
    assert reading.height_mm is None
    assert reading.reason == reason


def test_counterbore_floor_and_top_surface_of_b() -> None:
    clock = SimClock()
    cell = SimCell(SimConfig.model_validate({"placement": {"b_tilt_max_deg": 0.0}}), 14, clock)
    b = b_center(cell)
    aim(cell, clock, b[:2] + np.array([1.0, 0.0]), z=b[2])
    floor = read(cell, clock)
    aim(cell, clock, b[:2] + np.array([2.0, 0.0]), z=b[2])
    top = read(cell, clock)
    assert top.height_mm - floor.height_mm == pytest.approx(0.060, abs=0.003)


def test_stain_gives_no_reading() -> None:
    clock = SimClock()
    cell = SimCell(IDEAL, 15, clock, faults=["stain"])
    stain = max(cell.trial.stains, key=lambda s: s.radius_mm)
    a = a_center(cell)
    s = cell.truth_state()
    # A's tilt is small: the stain's local x-y is within ~0.5 um of its world offset from A's centre.
    aim(cell, clock, a[:2] + np.array([stain.x_mm, stain.y_mm]) + np.array([s["a_normal_x"], s["a_normal_y"]])
        * 0.03)
    reading = read(cell, clock)
    assert (reading.height_mm, reading.reason) == (None, "stain")


def test_not_ready_and_not_triggered() -> None:
    clock = SimClock()
    cell = SimCell(SimConfig(), 16, clock)
    with pytest.raises(DeviceError) as info:
        cell.ltmi.read()
    assert info.value.code == "not_triggered"
    cell.ltmi.trigger()
    clock.advance(0.1)
    with pytest.raises(DeviceError) as info:
        cell.ltmi.read()
    assert info.value.code == "not_ready"
