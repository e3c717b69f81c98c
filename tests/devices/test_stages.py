import numpy as np
import pytest

from devices.clock import SimClock
from devices.protocols import DeviceError, InterlockError
from devices.sim.config import SimConfig
from devices.sim.stages import SimStage, quantise


def make_stage(seed: int = 1, clock: SimClock | None = None) -> tuple[SimStage, SimClock]:
    clock = clock or SimClock()
    axes = SimConfig().w1.axes()
    stage = SimStage("w1", axes, {"x": 0.0, "y": 0.0, "z": 0.0}, clock, np.random.default_rng(seed))
    return stage, clock


def test_two_mm_take_two_seconds() -> None:
    stage, clock = make_stage()
    stage.move_to({"x": 2.0})
    assert stage.is_moving()
    clock.advance(1.0)
    assert stage.position()["x"] == pytest.approx(1.0)
    clock.advance(0.99)
    assert stage.is_moving()
    clock.advance(0.02)
    assert not stage.is_moving()
    assert stage.position()["x"] == 2.0
    assert stage.target() == {"x": 2.0, "y": 0.0, "z": 0.0}


def test_axes_move_simultaneously() -> None:
    stage, clock = make_stage()
    stage.move_to({"x": 1.0, "y": -3.0})
    clock.advance(1.5)
    pos = stage.position()
    assert pos["x"] == 1.0
    assert pos["y"] == pytest.approx(-1.5)
    clock.advance(1.6)
    assert not stage.is_moving()


def test_targets_are_quantised() -> None:
    stage, _ = make_stage()
    stage.move_to({"x": 0.12345678})
    assert stage.target()["x"] == pytest.approx(0.1235, abs=1e-12)
    assert quantise(1.00049, 1e-3) == 1.0


def test_repeatability_statistics() -> None:
    stage, clock = make_stage(seed=7)
    errors = []
    for i in range(400):
        goal = 1.0 if i % 2 == 0 else 0.0
        stage.move_to({"x": goal})
        clock.advance(1.1)
        errors.append(stage.true_position()["x"] - goal)
    err_um = np.asarray(errors) * 1000.0
    assert abs(err_um.mean()) < 0.06
    assert 0.25 < err_um.std() < 0.35


def test_soft_limit_refused_and_nothing_changes() -> None:
    stage, clock = make_stage()
    with pytest.raises(InterlockError, match=r"z target 11 outside soft limit \[-5, 10\]") as info:
        stage.move_to({"x": 1.0, "z": 11.0})
    assert info.value.code == "soft_limit"
    assert stage.target() == {"x": 0.0, "y": 0.0, "z": 0.0}
    assert not stage.is_moving()


def test_unknown_axis_and_nan_are_programming_errors() -> None:
    stage, _ = make_stage()
    with pytest.raises(ValueError, match="unknown axis"):
        stage.move_to({"theta_x": 1.0})
    with pytest.raises(ValueError, match="finite"):
        stage.move_to({"x": float("nan")})


def test_stop_freezes_where_it_is() -> None:
    stage, clock = make_stage()
    stage.move_to({"x": 2.0})
    clock.advance(0.5)
    stage.stop()
    stage.stop()
    assert not stage.is_moving()
    clock.advance(2.0)
    assert stage.position()["x"] == pytest.approx(0.5)
    assert stage.target()["x"] == pytest.approx(0.5)


def test_stall_freezes_and_refuses_later_moves() -> None:
    stage, clock = make_stage()
    stage.schedule_stall(round(1.0e9))
    stage.move_to({"x": 2.0})
    clock.advance(1.5)
    assert not stage.is_moving()
    assert stage.position()["x"] == pytest.approx(1.0)
    with pytest.raises(DeviceError) as info:
        stage.move_to({"x": 0.0})
    assert info.value.code == "stage_stalled"
    stage.stop()


def test_timeout_holds_one_move_open() -> None:
    stage, clock = make_stage()
    stage.schedule_timeout(0, 5.0)
    stage.move_to({"x": 1.0})
    clock.advance(5.9)
    assert stage.position()["x"] == 1.0
    assert stage.is_moving()
    clock.advance(0.2)
    assert not stage.is_moving()
    stage.move_to({"x": 0.0})
    clock.advance(1.01)
    assert not stage.is_moving()
