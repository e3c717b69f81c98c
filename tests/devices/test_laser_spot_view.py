"""The LTMI's laser spot in the top view C1: drawn where the laser truly points, on the surface it lights."""

from __future__ import annotations

import numpy as np
import pytest

from devices.clock import SimClock
from devices.sim import SimCell, SimConfig
from devices.sim.frame_conditions import FrameConditions
from devices.sim.geometry import Pose
from devices.sim.laser_spot import LaserSpot
from devices.sim.render import NoiseBank, paint_gaussian_spot
from devices.sim.views import TopView
from tests.devices.helpers import settle

NEAR_MOUNT = {"ltmi": {"offset_mm": [1.0, 0.0]}}
"""A test-only mount 1 mm from C1's axis: the spot lands on A's ring inside C1's field."""


def _frame(cell: SimCell, clock: SimClock) -> np.ndarray:
    cell.c1.trigger()
    clock.advance(cell.config.c1.frame_time_s)
    return cell.c1.read_frame().image


def _focus_on_a(cell: SimCell, clock: SimClock) -> None:
    state = cell.truth_state()
    cell.w1.move_to({"z": state["a_center_z_mm"] + cell.config.parts.a_thickness_mm})
    settle(clock, cell.w1)


def _bright_centroid_px(image: np.ndarray, threshold: int = 250) -> tuple[float, float]:
    rows, cols = np.nonzero(image >= threshold)
    assert rows.size > 0, "no bright spot in the frame"
    return float(cols.mean()), float(rows.mean())


def _scene(config: SimConfig) -> tuple[SimCell, np.ndarray]:
    """A cell (seed 1) with W1 focused on A and moved a little, and its C1 frame then."""
    clock = SimClock()
    cell = SimCell(config, 1, clock)
    _focus_on_a(cell, clock)
    cell.w1.move_to({"x": cell.w1.position()["x"] + 0.05, "y": cell.w1.position()["y"] - 0.03})
    settle(clock, cell.w1)
    return cell, _frame(cell, clock)


@pytest.mark.parametrize("world", ["ideal", "paper"])
def test_the_spot_is_drawn_where_the_ltmi_truly_points(world: str) -> None:
    cell, image = _scene(SimConfig.model_validate({**NEAR_MOUNT, "world": world}))
    # The same trial with the mount as built: every stream alike, the spot ~12.7 mm away, out of the field.
    _, without = _scene(SimConfig(world=world))
    spot = cell.ltmi.laser_spot()  # at the instant the frame was rendered (read)
    assert spot is not None
    assert spot.surface == "a_upper"
    true_w1 = cell.w1.true_position()
    assert (spot.x_mm, spot.y_mm) == pytest.approx(cell.ltmi.spot_mm(), abs=1e-12)
    assert spot.x_mm - true_w1["x"] == pytest.approx(1.0, abs=1e-9)
    rows, cols = cell.config.c1.shape
    um_per_px = cell.config.c1.um_per_px
    expected = ((cols - 1) / 2 + (spot.x_mm - true_w1["x"]) * 1000 / um_per_px,
                (rows - 1) / 2 + (spot.y_mm - true_w1["y"]) * 1000 / um_per_px)
    light = image.astype(float) - without.astype(float)
    assert light.min() >= 0.0
    assert light.max() > 40.0
    v, u = np.nonzero(light)
    weights = light[v, u]
    centroid = (float(np.sum(u * weights) / weights.sum()), float(np.sum(v * weights) / weights.sum()))
    # Where the LTMI truly points: W1's true position (its landing error included) plus the true offset; the
    # paper world's frames shake by a fraction of a pixel.
    assert centroid == pytest.approx(expected, abs=0.2 if world == "ideal" else 1.0)
    assert np.ptp(u) < 30
    assert np.ptp(v) < 30


def test_the_default_mount_never_puts_the_spot_in_the_top_view() -> None:
    """~12.7 mm from C1's axis on W1, against a 4.5 x 3.6 mm field: why the paper guides the LTMI instead."""
    config = SimConfig()
    rows, cols = config.c1.shape
    half_field_mm = (cols * config.c1.um_per_px / 2000.0, rows * config.c1.um_per_px / 2000.0)
    dx, dy = config.ltmi.offset_mm
    assert abs(dx) > 5 * half_field_mm[0]
    assert abs(dy) > half_field_mm[1]
    cell, _ = _scene(config)
    x_mm, y_mm = cell.ltmi.spot_mm()
    true_w1 = cell.w1.true_position()
    u = (cols - 1) / 2 + (x_mm - true_w1["x"]) * 1000 / config.c1.um_per_px
    v = (rows - 1) / 2 + (y_mm - true_w1["y"]) * 1000 / config.c1.um_per_px
    assert u < -2500
    assert v > rows + 300


def _top_view() -> TopView:
    config = SimConfig(world="ideal")
    return TopView(config.c1, config.parts, config.stains, NoiseBank(np.random.default_rng(0), config.c1.shape))


def _render(view: TopView, laser: LaserSpot | None, z_w1_mm: float) -> np.ndarray:
    b = Pose(np.zeros(3), np.eye(3))
    return view.render((0.0, 0.0, z_w1_mm), None, b, (), FrameConditions(), np.random.default_rng(1), laser=laser)


def test_a_defocused_spot_is_wider_and_dimmer_and_spreads_the_same_light() -> None:
    view = _top_view()
    spot = LaserSpot(1.8, 0.2, 0.06, "b_top", 30.0)  # on B's top, 1.8 mm right of C1's axis
    u, v = 639.5 + 1800 / 3.5, 511.5 + 200 / 3.5
    assert _bright_centroid_px(_render(view, spot, 0.06)) == pytest.approx((u, v), abs=0.3)  # focused: saturates

    def light(z_w1_mm: float) -> np.ndarray:
        return _render(view, spot, z_w1_mm).astype(float) - _render(view, None, z_w1_mm).astype(float)

    near, far = light(0.11), light(0.16)  # 50 and 100 um below the focal plane: neither saturates
    assert near.max() > 2 * far.max()
    window = np.s_[round(v) - 60:round(v) + 60, round(u) - 60:round(u) + 60]
    assert far[window].sum() == pytest.approx(near[window].sum(), rel=0.1)


def test_a_gaussian_spot_outside_the_image_changes_nothing() -> None:
    img = np.zeros((20, 30), np.float32)
    paint_gaussian_spot(img, -50.0, 10.0, 2.0, 100.0)
    assert not img.any()
    paint_gaussian_spot(img, 15.0, 10.0, 2.0, 100.0)
    assert img[10, 15] == pytest.approx(100.0)
    assert img.sum() == pytest.approx(100.0 * 2 * np.pi * 4.0, rel=1e-3)
