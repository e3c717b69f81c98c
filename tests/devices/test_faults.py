import numpy as np
import pytest

from devices.clock import SimClock
from devices.protocols import DeviceError
from devices.sim import KNOWN_FAULTS, FaultSpec, SimCell, SimConfig, parse_fault
from tests.devices.helpers import FLAT, a_center, oracle_insert, settle


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("stain", FaultSpec("stain")),
        ("ltmi-dropout@40", FaultSpec("ltmi-dropout", 40.0)),
        ("stage-stall@30:w4", FaultSpec("stage-stall", 30.0, "w4")),
        ("camera-drop@60:c1", FaultSpec("camera-drop", 60.0, "c1")),
        ("estop@100", FaultSpec("estop", 100.0)),
        ("vibration:c2", FaultSpec("vibration", 0.0, "c2")),
        ("light-change@12.5", FaultSpec("light-change", 12.5)),
    ],
)
def test_parse(spec: str, expected: FaultSpec) -> None:
    assert parse_fault(spec) == expected
    assert parse_fault(str(expected)) == expected


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("meteor", "unknown fault name 'meteor'; known names: camera-dead, camera-drop, estop"),
        ("stage-stall@soon", "expected a time in seconds"),
        ("stage-stall@-3", "non-negative"),
        ("stage-stall@nan", "non-negative"),
        ("stage-stall:c1", "cannot target 'c1'; allowed: w1, w4, w5"),
        ("estop:w4", "takes no device"),
        ("", "expected name"),
        ("stain@1@2", "expected name"),
    ],
)
def test_bad_specs_name_the_problem(spec: str, message: str) -> None:
    with pytest.raises(ValueError, match="Bad fault spec") as info:
        parse_fault(spec)
    assert repr(spec) in str(info.value)
    assert message in str(info.value)


def test_unknown_name_in_simcell_and_dataclass() -> None:
    with pytest.raises(ValueError, match="known names"):
        SimCell(SimConfig(), 1, SimClock(), faults=["meteor@3"])
    with pytest.raises(ValueError, match="Unknown fault name"):
        FaultSpec("meteor")


def test_every_known_fault_can_be_applied() -> None:
    for name in KNOWN_FAULTS:
        SimCell(SimConfig(), 1, SimClock(), faults=[name])


def frame(cam, clock):
    cam.trigger()
    clock.advance(0.05)
    return cam.read_frame()


def test_stain_fault_keeps_the_poses_and_straddles_the_inner_rim() -> None:
    plain = SimCell(SimConfig(), 3, SimClock())
    stained = SimCell(SimConfig(), 3, SimClock(), faults=["stain"])
    assert plain.truth_state() == stained.truth_state()
    assert 3 <= len(stained.trial.stains) <= 6
    for stain in stained.trial.stains:
        assert abs(np.hypot(stain.x_mm, stain.y_mm) - 0.5) <= 0.040 + 1e-12
        assert 0.030 <= stain.radius_mm <= 0.075


def test_stain_rate() -> None:
    stained = sum(bool(SimCell(SimConfig(), seed, SimClock()).trial.stains) for seed in range(200))
    assert 8 <= stained <= 35  # 10 % of 200


def test_light_change_steps_the_light_down() -> None:
    clock = SimClock()
    cell = SimCell(SimConfig(), 1, clock, faults=["light-change@1"])
    before = frame(cell.c1, clock).image.mean()
    clock.advance(1.0)
    after = frame(cell.c1, clock).image.mean()
    assert after / before == pytest.approx(0.85, abs=0.03)


def test_vibration_shakes_frames() -> None:
    def centroids(faults):
        clock = SimClock()
        cell = SimCell(SimConfig(), 2, clock, faults=faults)
        out = []
        for _ in range(8):
            img = frame(cell.c2, clock).image.astype(float)
            out.append(float(np.interp(-120.0, -img[:, 640], np.arange(img.shape[0]))))
        return np.array(out)

    calm = centroids([])
    shaken = centroids(["vibration:c2"])
    assert np.ptp(calm) < 0.6
    assert np.abs(shaken - calm).max() > 0.8


def test_ltmi_dropout_once_then_dead() -> None:
    clock = SimClock()
    cell = SimCell(SimConfig(), 1, clock, faults=["ltmi-dropout@1", "ltmi-dead@5"])
    clock.advance(1.0)
    reasons = []
    for _ in range(2):
        cell.ltmi.trigger()
        clock.advance(0.2)
        reasons.append(cell.ltmi.read().reason)
    assert reasons[0] == "dropout"
    assert reasons[1] != "dropout"
    clock.advance(4.0)
    cell.ltmi.trigger()
    clock.advance(0.2)
    with pytest.raises(DeviceError) as info:
        cell.ltmi.read()
    assert info.value.code == "ltmi_dead"


def test_camera_drop_and_dead_hit_the_named_camera() -> None:
    clock = SimClock()
    cell = SimCell(SimConfig(), 1, clock, faults=["camera-drop@1:c3", "camera-dead@2:c2"])
    frame(cell.c3, clock)
    clock.advance(1.0)
    with pytest.raises(DeviceError, match="frame_lost"):
        frame(cell.c3, clock)
    frame(cell.c3, clock)
    frame(cell.c2, clock)
    clock.advance(1.0)
    with pytest.raises(DeviceError, match="camera_dead"):
        frame(cell.c2, clock)
    frame(cell.c1, clock)


def test_stage_stall_and_timeout() -> None:
    clock = SimClock()
    # Rigid stages (the ideal world): the stall's position is W1's constant speed times its time.
    cell = SimCell(SimConfig(world="ideal"), 1, clock, faults=["stage-stall@1:w1", "stage-timeout@0"])
    cell.w1.move_to({"x": 5.0})
    clock.advance(3.0)
    assert cell.w1.position()["x"] == pytest.approx(4.0)
    with pytest.raises(DeviceError, match="stage_stalled"):
        cell.w1.move_to({"x": 0.0})
    cell.w4.move_to({"x": 9.0})  # default target of stage-timeout is w4
    clock.advance(5.5)
    assert cell.w4.is_moving()
    clock.advance(0.6)
    assert not cell.w4.is_moving()


def test_vacuum_loss_shifts_uncured_a() -> None:
    clock = SimClock()
    cell = SimCell(FLAT, 4, clock, faults=["vacuum-loss@60"])
    oracle_insert(cell, clock, gap_um=10.0)
    assert clock.now_s() < 60.0
    before = a_center(cell)
    clock.advance(60.0 - clock.now_s() + 0.1)
    assert not cell.vacuum.is_on()
    truth = cell.truth()
    assert truth["released_uncured"]
    assert 5.0 <= np.linalg.norm(a_center(cell) - before) * 1000.0 <= 20.0


def test_uv_failure() -> None:
    clock = SimClock()
    cell = SimCell(FLAT, 4, clock, faults=["uv-failure@3"])
    cell.uv.uv_on()
    clock.advance(2.0)
    assert cell.uv.is_on()
    clock.advance(20.0)
    assert not cell.uv.is_on()
    assert cell.uv.dose_s() == pytest.approx(3.0)
    cell.uv.uv_on()
    assert not cell.uv.is_on()
    assert not cell.truth()["cured"]


def test_estop_is_polled_by_time() -> None:
    cell = SimCell(SimConfig(), 1, SimClock(), faults=["estop@100", "estop@50"])
    assert not cell.estop_requested(49_999_999_999)
    assert cell.estop_requested(50_000_000_000)
    assert not SimCell(SimConfig(), 1, SimClock()).estop_requested(10**15)


def test_w4_settles_after_uv_failure() -> None:
    clock = SimClock()
    cell = SimCell(SimConfig(), 1, clock, faults=["uv-failure"])
    cell.w4.move_to({"x": 9.0})
    settle(clock, cell.w4)
    assert not cell.uv.is_on()
