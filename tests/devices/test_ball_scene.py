"""The calibration-ball scene of the simulated cell: C2 and C3 see a ball on W1 through their true rotations."""

import numpy as np
import pytest
from pydantic import ValidationError

from devices.clock import SimClock
from devices.sim import SimCell, SimConfig
from perception import circles
from tests.devices.helpers import settle

CFG = SimConfig()
START = {"x": 3.0, "y": 2.0, "z": 1.53}  # the documented W1 position of the default mount
BALL_PX = 0.15 * 1000.0 / 2.5


def ball_cell(seed: int = 0, config: SimConfig = CFG) -> tuple[SimCell, SimClock]:
    clock = SimClock()
    cell = SimCell(config, seed, clock)
    cell.enable_ball_scene(True)
    cell.w1.move_to(START)
    settle(clock, cell.w1)
    return cell, clock


def grab(cell: SimCell, clock: SimClock, name: str) -> np.ndarray:
    cam = cell.camera(name)
    cam.trigger()
    clock.advance(0.05)
    return cam.read_frame().image


def ball_fit(image: np.ndarray) -> circles.CircleFit:
    return circles.measure_circle(image, (0.85 * BALL_PX, 1.15 * BALL_PX), polarity="dark_inside")


def views(cell: SimCell):  # the simulator's own projections (truth), to compare frames against
    return {"c2": cell._front, "c3": cell._side}


def test_default_mount_puts_the_ball_at_b_nominal_top_centre() -> None:
    cell, clock = ball_cell()
    top = np.array([0.0, 0.0, CFG.parts.b_counterbore_depth_mm])
    assert cell.ball_centre_mm() == pytest.approx(top, abs=0.002)  # W1's landing error only
    for name in ("c2", "c3"):
        fit = ball_fit(grab(cell, clock, name))
        assert fit.center_px == (pytest.approx(639.5, abs=1.0), pytest.approx(511.5, abs=1.0))
        assert fit.radius_px == pytest.approx(BALL_PX, abs=0.3)


def test_ball_is_a_dark_disc_on_the_back_light_and_b_is_not_drawn() -> None:
    cell, clock = ball_cell()
    image = grab(cell, clock, "c2").astype(float)
    assert np.median(image[490:530, 620:660]) == pytest.approx(40.0, abs=6.0)
    assert np.median(image[:, :300]) == pytest.approx(200.0, abs=10.0)
    assert np.median(image[-100:, :]) > 150.0  # B's dark body would fill the lower half
    cell.enable_ball_scene(False)
    assert not cell.ball_scene
    assert np.median(grab(cell, clock, "c2")[-100:, :]) < 80.0  # B is back


@pytest.mark.parametrize("name", ["c2", "c3"])
def test_ball_image_follows_w1_true_position_through_the_true_rotation(name: str) -> None:
    cell, clock = ball_cell(3)
    view = views(cell)[name]
    moves = [{"x": 3.4, "y": 2.0, "z": 1.53}, {"x": 3.0, "y": 1.6, "z": 1.53}, {"x": 2.6, "y": 2.4, "z": 1.93}]
    errors = []
    for target in moves:
        cell.w1.move_to(target)
        settle(clock, cell.w1)
        fit = ball_fit(grab(cell, clock, name))
        errors.append(np.subtract(fit.center_px, view.project_px(cell.ball_centre_mm())))
    assert np.abs(errors).max() < 0.3  # perception noise, vibration and illumination only
    # The truth the physics uses carries W1's landing error: it is not the reported position.
    reported = cell.w1.position()
    true = cell.w1.true_position()
    assert any(reported[a] != true[a] for a in "xyz")


def test_rotation_is_visible_in_the_ball_track() -> None:
    # Moving W1 along C2's optic axis (y) shifts C2's image by R[0, 1] and R[2, 1] only: the rotation.
    cell, clock = ball_cell(4)
    before = np.array(ball_fit(grab(cell, clock, "c2")).center_px)
    cell.w1.move_to({"y": START["y"] + 0.5})
    settle(clock, cell.w1)
    after = np.array(ball_fit(grab(cell, clock, "c2")).center_px)
    R = cell._front.rotation
    expected = np.array([R[0, 1], -R[2, 1]]) * 0.5 * 400.0
    assert after - before == pytest.approx(expected, abs=0.3)
    assert abs(expected[0]) > 3.0  # beta_z of C2 (-1.13 deg) moves the ball ~4 px


def test_radius_and_mount_offset_are_configurable() -> None:
    config = SimConfig.model_validate({"ball": {"radius_mm": 0.2, "mount_offset_mm": (-2.9, -2.0, -1.47)}})
    cell, clock = ball_cell(0, config)
    assert cell.ball_centre_mm() == pytest.approx([0.1, 0.0, 0.06], abs=0.002)
    fit = circles.measure_circle(grab(cell, clock, "c2"), (70.0, 90.0), polarity="dark_inside")
    assert fit.radius_px == pytest.approx(80.0, abs=0.3)
    assert fit.center_px[0] == pytest.approx(639.5 + 40.0, abs=1.5)
    with pytest.raises(ValidationError):
        SimConfig.model_validate({"ball": {"radius_mm": 0.0}})
    with pytest.raises(ValidationError):
        SimConfig.model_validate({"ball": {"diameter_mm": 1.0}})


def test_ball_frames_are_deterministic_per_seed() -> None:
    frames = []
    for _ in range(2):
        cell, clock = ball_cell(7)
        frames.append([grab(cell, clock, name) for name in ("c2", "c3")])
    for a, b in zip(*frames, strict=True):
        assert np.array_equal(a, b)


def test_scene_is_off_by_default() -> None:
    cell = SimCell(CFG, 0, SimClock())
    assert not cell.ball_scene
