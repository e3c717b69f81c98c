from collections.abc import Callable

import numpy as np
import pytest

from devices.clock import SimClock
from devices.fakes import FakeCamera, FakeLtmi, FakeStage, FakeUvLamp, FakeVacuum, fake_cell
from devices.protocols import Camera, DeviceError, InterlockError, Ltmi, LtmiReading, Stage, UvLamp, Vacuum
from devices.sim import SimCell, SimConfig
from devices.sim.stages import SimStage

PROTOCOLS = {"w1": Stage, "w4": Stage, "w5": Stage, "c1": Camera, "c2": Camera, "c3": Camera, "ltmi": Ltmi,
             "vacuum": Vacuum, "uv": UvLamp}


@pytest.mark.parametrize("make", [lambda c: fake_cell(c), lambda c: SimCell(SimConfig(), 1, c).devices],
                         ids=["fakes", "sim"])
def test_devices_implement_the_protocols(make: Callable) -> None:
    devices = make(SimClock())
    for name, protocol in PROTOCOLS.items():
        assert isinstance(getattr(devices, name), protocol), name


# --- the same stage behaviour, fake and simulated ---


def fake_stage(clock: SimClock) -> tuple[Stage, Callable[[], None]]:
    stage = FakeStage("w1", ("x", "y", "z"), {"x": 0.0, "y": 0.0, "z": 0.0}, move_ticks=3,
                      limits={"z": (-5.0, 10.0)})
    return stage, lambda: None


def sim_stage(clock: SimClock) -> tuple[Stage, Callable[[], None]]:
    stage = SimStage("w1", SimConfig().w1.axes(), {"x": 0.0, "y": 0.0, "z": 0.0}, clock,
                     np.random.default_rng(0))
    return stage, lambda: clock.advance(0.5)


@pytest.fixture(params=[fake_stage, sim_stage], ids=["fake", "sim"])
def stage_and_tick(request: pytest.FixtureRequest) -> tuple[Stage, Callable[[], None]]:
    return request.param(SimClock())


def test_stage_moves_and_reports(stage_and_tick) -> None:
    stage, tick = stage_and_tick
    stage.move_to({"x": 1.0})
    assert stage.target() == {"x": 1.0, "y": 0.0, "z": 0.0}
    polls = 0
    while stage.is_moving():
        tick()
        polls += 1
        assert polls < 100
    assert polls >= 1
    assert stage.position()["x"] == pytest.approx(1.0, abs=1e-9)
    stage.move_to({"y": 2.0})
    assert stage.target()["x"] == 1.0  # other axes keep their targets


def test_stage_refuses_limits_and_unknown_axes(stage_and_tick) -> None:
    stage, _ = stage_and_tick
    with pytest.raises(InterlockError) as info:
        stage.move_to({"z": 11.0})
    assert info.value.code == "soft_limit"
    assert stage.target()["z"] == 0.0
    with pytest.raises(ValueError, match="unknown axis"):
        stage.move_to({"theta_x": 1.0})


def test_stage_stop_is_idempotent(stage_and_tick) -> None:
    stage, _ = stage_and_tick
    stage.move_to({"x": 1.0})
    stage.stop()
    stage.stop()
    assert not stage.is_moving()
    assert stage.target() == stage.position()


# --- fakes ---


def test_fake_stage_records_calls_and_scripted_errors() -> None:
    stage = FakeStage("w4", ("x", "y", "z"), {"x": 1.0, "y": 2.0, "z": 3.0})
    stage.move_to({"x": 1.5})
    assert stage.calls[0] == ("move_to", {"x": 1.5})
    assert not stage.is_moving()
    assert stage.position()["x"] == 1.5
    stage.fail_next("move_to", DeviceError("w4", "stage_stalled", "scripted"))
    with pytest.raises(DeviceError, match="stage_stalled"):
        stage.move_to({"x": 2.0})
    stage.move_to({"x": 2.0})
    assert stage.called("move_to") == [{"x": 1.5}, {"x": 2.0}, {"x": 2.0}]


def test_fake_camera_serves_the_script_in_time() -> None:
    clock = SimClock()
    images = [np.full((4, 5), k, np.uint8) for k in range(2)]
    cam = FakeCamera("c1", [images[0], DeviceError("c1", "frame_lost", "scripted"), images[1]], (4, 5),
                     clock=clock, frame_time_s=0.05)
    cam.trigger()
    assert not cam.frame_ready()
    with pytest.raises(DeviceError, match="not_ready"):
        cam.read_frame()
    clock.advance(0.05)
    frame = cam.read_frame()
    assert (frame.seq, frame.t_ns, int(frame.image[0, 0])) == (0, 50_000_000, 0)
    cam.trigger()
    clock.advance(0.05)
    with pytest.raises(DeviceError, match="frame_lost"):
        cam.read_frame()
    cam.trigger()
    clock.advance(0.05)
    assert int(cam.read_frame().image[0, 0]) == 1
    cam.trigger()
    clock.advance(0.05)
    with pytest.raises(RuntimeError, match="only 3 frames"):
        cam.read_frame()
    assert [name for name, _ in cam.calls].count("trigger") == 4


def test_fake_camera_from_a_function() -> None:
    cam = FakeCamera("c2", lambda seq: np.full((2, 2), seq, np.uint8), (2, 2))
    for k in range(3):
        cam.trigger()
        assert cam.frame_ready()
        assert int(cam.read_frame().image[0, 0]) == k


def test_fake_ltmi_readings() -> None:
    reading = LtmiReading(None, 7, "stain")
    ltmi = FakeLtmi([0.012, None, reading, DeviceError("ltmi", "ltmi_dead", "scripted")])
    out = []
    for _ in range(3):
        ltmi.trigger()
        assert ltmi.reading_ready()
        out.append(ltmi.read())
    assert out[0].height_mm == 0.012
    assert (out[1].height_mm, out[1].reason) == (None, "no_surface")
    assert out[2] is reading
    ltmi.trigger()
    with pytest.raises(DeviceError, match="ltmi_dead"):
        ltmi.read()


def test_fake_vacuum_and_uv_interlock() -> None:
    clock = SimClock()
    devices = fake_cell(clock)
    with pytest.raises(InterlockError) as info:
        devices.vacuum.vacuum_off()
    assert info.value.code == "release_before_cure"
    assert devices.vacuum.is_on()
    devices.uv.uv_on()
    clock.advance(6.0)
    devices.uv.uv_off()
    devices.uv.uv_on()
    clock.advance(4.0)
    assert devices.uv.dose_s() == pytest.approx(10.0)
    devices.vacuum.vacuum_off()
    assert not devices.vacuum.is_on()
    assert isinstance(devices.uv, FakeUvLamp)
    assert "dose_s" in [name for name, _ in devices.uv.calls]


def test_fake_uv_scripted_and_broken() -> None:
    lamp = FakeUvLamp(broken=True)
    lamp.uv_on()
    assert not lamp.is_on()
    lamp.dose = 12.0
    assert lamp.dose_s() == 12.0
    vacuum = FakeVacuum()
    vacuum.vacuum_off()
    assert not vacuum.is_on()


def test_fake_cell_overrides() -> None:
    clock = SimClock()
    ltmi = FakeLtmi([0.5])
    devices = fake_cell(clock, ltmi=ltmi)
    assert devices.ltmi is ltmi
    assert devices.w4.position() == {"x": 10.0, "y": 10.0, "z": 5.0}
    with pytest.raises(TypeError, match="unknown devices"):
        fake_cell(clock, w9=ltmi)
