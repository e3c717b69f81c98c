"""The serial-stage driver end to end over a real pseudo-terminal: encode, write, read, parse, ERR replies,
timeouts, garbage, and the same Stage behaviour as the simulator's and the fakes' stages."""

from __future__ import annotations

import math
import os
import select
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import py_trees
import pytest
from hypothesis import given
from hypothesis import strategies as st
from py_trees.common import Status

from behaviors.motion import MoveStage, move_by
from behaviors.testing import make_context, tick_until_done
from devices.clock import SimClock
from devices.drivers import stage_wire as wire
from devices.drivers.registry import DriverError
from devices.drivers.serial_link import FdLink
from devices.drivers.serial_stage import SerialStage, make_stage
from devices.drivers.stage_controller_sim import IDENTITY, StageControllerSim, sim_stage
from devices.fakes import FakeStage, fake_cell
from devices.protocols import DeviceError, InterlockError, Stage
from devices.sim.stages import SimStage

REPO = Path(__file__).resolve().parents[2]
FAST_TIMEOUT_S = 0.15  # for the tests that wait for a timeout on purpose
SAFE_TIMEOUT_S = 2.0  # for every other reply: generous, a loaded CI machine must not time out


@pytest.fixture
def clock() -> SimClock:
    return SimClock()


@pytest.fixture
def controller(clock: SimClock) -> Iterator[StageControllerSim]:
    with StageControllerSim(sim_stage("w1", clock)) as ctl:
        yield ctl
    assert ctl.error is None


def connect(ctl: StageControllerSim, clock: SimClock, **options: object) -> SerialStage:
    return make_stage({"port": ctl.port, "name": "w1", "timeout_s": SAFE_TIMEOUT_S, **options}, clock)


@pytest.fixture
def serial(controller: StageControllerSim, clock: SimClock) -> Iterator[SerialStage]:
    stage = connect(controller, clock)
    yield stage
    stage.close()


def times_out(stage: SerialStage, call: Callable[[], object]) -> DeviceError:
    """The DeviceError of `call()` with the stage's timeout cut short for it (and restored after)."""
    stage.timeout_s = FAST_TIMEOUT_S
    try:
        with pytest.raises(DeviceError) as info:
            call()
    finally:
        stage.timeout_s = SAFE_TIMEOUT_S
    return info.value


def settle(stage: Stage, clock: SimClock, *, step_s: float = 0.1, max_polls: int = 400) -> int:
    """Poll is_moving(), advancing the run clock, until the stage stands; the polls taken."""
    for polls in range(max_polls):
        if not stage.is_moving():
            return polls
        clock.advance(step_s)
    raise AssertionError(f"{stage.name} still moving after {max_polls} polls")


# --- the wire itself ------------------------------------------------------------------------------

def test_raw_dialogue_follows_the_grammar(controller: StageControllerSim) -> None:
    link = FdLink.open_port(controller.port)
    try:
        def ask(line: str) -> str:
            link.write_line(line, SAFE_TIMEOUT_S)
            return link.read_line(SAFE_TIMEOUT_S)

        assert ask("ID?") == IDENTITY
        assert ask("AXES?") == "x:mm y:mm z:mm"
        assert ask("MOV x 1.5 mm") == "OK"
        assert ask("TGT? x") == "x 1.500000 mm"
        assert ask("POS?") == "x 0.000000 mm y 0.000000 mm z 0.000000 mm"
        assert ask("MOVING?") == "1"
        assert ask("MOV x 1.5 deg").startswith("ERR UNIT ")
        assert ask("MOV q 1 mm").startswith("ERR AXIS ")
        assert ask("MOV x nan mm").startswith("ERR VALUE ")
        assert ask("MOV x 1e3 mm").startswith("ERR VALUE ")
        assert ask("MOV x 1.0").startswith("ERR SYNTAX ")
        assert ask("MOV x 99 mm").startswith("ERR LIMIT ")
        assert ask("POS? q").startswith("ERR AXIS ")
        assert ask("FLY").startswith("ERR SYNTAX ")
        assert ask("#42 TGT? x") == "#42 x 1.500000 mm"  # a tagged request gets a tagged reply
        assert ask("#43 MOV x 99 mm").startswith("#43 ERR LIMIT ")
        assert ask("STOP\r") == "OK"  # a CR before the LF is tolerated
        assert ask("MOVING?") == "0"
    finally:
        link.close()


def test_driver_encodes_values_with_units(serial: SerialStage, controller: StageControllerSim) -> None:
    serial.move_to({"x": 2.0, "y": -1.25})
    serial.is_moving()
    serial.stop()
    assert controller.received[-3:] == ["MOV x 2.000000 mm y -1.250000 mm", "MOVING?", "STOP"]
    assert controller.received[:2] == ["ID?", "AXES?"]  # the set-up handshake
    assert serial.identity == IDENTITY


def test_rotary_axes_travel_in_degrees(clock: SimClock) -> None:
    with StageControllerSim(sim_stage("w5", clock, axes=("theta_x", "z"))) as ctl:
        stage = make_stage({"port": ctl.port, "name": "w5", "timeout_s": SAFE_TIMEOUT_S}, clock)
        with stage:
            assert stage.axes == ("theta_x", "z")
            stage.move_to({"theta_x": 1.5})
            assert ctl.received[-1] == "MOV theta_x 1.500000 deg"
            settle(stage, clock)
            assert stage.position() == {"theta_x": 1.5, "z": 0.0}


@given(st.floats(min_value=-1e6, max_value=1e6, allow_nan=False))
def test_values_survive_the_wire(value: float) -> None:
    text = wire.format_value(value)
    assert wire.parse_value(text) == pytest.approx(value, abs=5e-7)
    assert "e" not in text
    assert text != "-0.000000"


@pytest.mark.parametrize("text", ["nan", "inf", "1e3", "", "1,5", "0x10", "--1", "1.2.3"])
def test_values_are_plain_decimals(text: str) -> None:
    with pytest.raises(wire.WireFormatError):
        wire.parse_value(text)


# --- motion through the driver ----------------------------------------------------------------------

def test_move_takes_run_time_and_arrives(serial: SerialStage, clock: SimClock) -> None:
    serial.move_to({"x": 2.0})
    assert serial.is_moving()
    clock.advance(1.0)
    assert serial.position()["x"] == pytest.approx(1.0)
    assert serial.target() == {"x": 2.0, "y": 0.0, "z": 0.0}
    clock.advance(1.01)
    assert not serial.is_moving()
    assert serial.position() == {"x": 2.0, "y": 0.0, "z": 0.0}


def test_stop_holds_the_stage_where_it_is(serial: SerialStage, clock: SimClock) -> None:
    serial.move_to({"y": -3.0})
    clock.advance(0.5)
    serial.stop()
    assert not serial.is_moving()
    assert serial.position()["y"] == pytest.approx(-0.5)
    assert serial.target() == serial.position()
    serial.stop()  # idempotent


def test_axis_subset(controller: StageControllerSim, clock: SimClock) -> None:
    with connect(controller, clock, axes=["z"]) as stage:
        assert stage.axes == ("z",)
        assert stage.controller_axes == ("x", "y", "z")
        assert stage.position() == {"z": 0.0}
        with pytest.raises(ValueError, match="unknown axis 'x'"):
            stage.move_to({"x": 1.0})


def test_bad_targets_are_refused_before_anything_is_sent(serial: SerialStage,
                                                         controller: StageControllerSim) -> None:
    sent = len(controller.received)
    with pytest.raises(ValueError, match="unknown axis"):
        serial.move_to({"q": 1.0})
    with pytest.raises(ValueError, match="finite"):
        serial.move_to({"x": math.inf})
    serial.move_to({})
    assert len(controller.received) == sent


# --- error replies ---------------------------------------------------------------------------------

def test_soft_limit_reply_is_an_interlock(serial: SerialStage, clock: SimClock) -> None:
    with pytest.raises(InterlockError) as info:
        serial.move_to({"x": 1.0, "z": 30.0})
    assert (info.value.device, info.value.code) == ("w1", "soft_limit")
    assert "LIMIT" in str(info.value)
    assert serial.target() == {"x": 0.0, "y": 0.0, "z": 0.0}  # refused whole: x did not move either
    assert not serial.is_moving()


def test_an_interlock_reply_keeps_its_reason(clock: SimClock) -> None:
    inner = sim_stage("w4", clock)

    def no_z_first(stage: SimStage, target: object) -> None:
        raise InterlockError(stage.name, "z_before_xy", "z before x-y alignment")

    inner.add_guard(no_z_first)
    with StageControllerSim(inner) as ctl, connect(ctl, clock) as stage:
        with pytest.raises(InterlockError) as info:
            stage.move_to({"z": 1.0})
        assert info.value.code == "z_before_xy"
        assert ctl.received[-1] == "MOV z 1.000000 mm"


def test_a_stalled_stage_reports_stall(clock: SimClock) -> None:
    inner = sim_stage("w4", clock)
    inner.schedule_stall(0)
    with StageControllerSim(inner) as ctl, connect(ctl, clock) as stage:
        with pytest.raises(DeviceError) as info:
            stage.move_to({"x": 1.0})
        assert info.value.code == "stage_stalled"
        assert not isinstance(info.value, InterlockError)


@pytest.mark.parametrize(("reply", "kind", "code"), [
    ("LIMIT x beyond 20 mm", InterlockError, "soft_limit"),
    ("INTERLOCK door_open the door is open", InterlockError, "door_open"),
    ("STALL y", DeviceError, "stage_stalled"),
    ("FAULT amplifier overheated", DeviceError, "controller_fault"),
    ("BUSY homing", DeviceError, "busy"),
    ("SYNTAX what", DeviceError, "protocol"),
    ("AXIS q", DeviceError, "protocol"),
    ("OVERLOAD x", DeviceError, "controller_error"),
])
def test_err_codes_map_to_errors(serial: SerialStage, controller: StageControllerSim, reply: str,
                                 kind: type[DeviceError], code: str) -> None:
    controller.inject(f"err:{reply}", command="MOV")
    with pytest.raises(kind) as info:
        serial.move_to({"x": 1.0})
    assert type(info.value) is kind
    assert info.value.code == code
    assert reply.split()[0] in str(info.value)
    assert serial.target()["x"] == 0.0  # the refused command was not executed


# --- timeouts, garbage, a broken line ----------------------------------------------------------------

def test_no_reply_is_a_timeout(serial: SerialStage, controller: StageControllerSim) -> None:
    controller.inject("drop")
    start = time.monotonic()
    error = times_out(serial, serial.position)
    assert time.monotonic() - start >= FAST_TIMEOUT_S
    assert (error.device, error.code) == ("w1", "timeout")
    assert "POS?" in str(error)
    assert serial.position() == {"x": 0.0, "y": 0.0, "z": 0.0}  # the next request is answered


def test_a_lost_reply_times_out_but_the_move_happened(serial: SerialStage, controller: StageControllerSim) -> None:
    controller.inject("mute", command="MOV")
    assert times_out(serial, lambda: serial.move_to({"x": 1.0})).code == "timeout"
    assert serial.target()["x"] == 1.0
    assert serial.is_moving()


def test_a_cut_off_reply_times_out(serial: SerialStage, controller: StageControllerSim) -> None:
    controller.inject("truncate", command="POS?")
    error = times_out(serial, serial.position)
    assert error.code == "timeout"
    assert "so far" in str(error)  # the partial line is in the message
    assert serial.position()["x"] == 0.0  # the stale partial line was dropped


def test_garbage_is_a_protocol_error(serial: SerialStage, controller: StageControllerSim) -> None:
    controller.inject("garble", command="MOVING?")
    with pytest.raises(DeviceError) as info:
        serial.is_moving()
    assert info.value.code == "protocol"
    assert serial.is_moving() is False


def test_a_late_reply_is_not_taken_for_the_next_one(serial: SerialStage, controller: StageControllerSim,
                                                    clock: SimClock) -> None:
    serial.move_to({"x": 1.0})
    controller.inject("late:0.3", command="TGT?")
    handled = controller.replies_sent
    assert times_out(serial, serial.target).code == "timeout"
    assert controller.wait_requests(handled + 1, timeout_s=5.0)  # the late reply has now been sent
    clock.advance(0.5)
    assert serial.position()["x"] == pytest.approx(0.5)  # not the stale TGT? reply (x 1.0)
    assert serial.target()["x"] == 1.0


def test_stale_replies_are_skipped_by_their_tag(serial: SerialStage, controller: StageControllerSim) -> None:
    # Two late replies are still on their way when the next request is sent: the driver reads past them.
    controller.inject("late:0.2", command="MOVING?", times=2)
    assert times_out(serial, serial.is_moving).code == "timeout"
    assert times_out(serial, serial.is_moving).code == "timeout"
    assert serial.position() == {"x": 0.0, "y": 0.0, "z": 0.0}
    assert controller.received[-3:] == ["MOVING?", "MOVING?", "POS? x y z"]


def test_an_untagged_reply_is_a_protocol_error(clock: SimClock) -> None:
    class Untagged(StageControllerSim):
        def _serve_line(self, raw: bytes) -> None:
            super()._serve_line(wire.split_tag(raw.decode())[1].encode())  # forgets the tag

    with Untagged(sim_stage("w1", clock)) as ctl, pytest.raises(DeviceError, match="untagged reply") as info:
        connect(ctl, clock)
    assert info.value.code == "protocol"


class _Scripted(StageControllerSim):
    """A controller answering some commands with a fixed (wrong) reply."""

    def __init__(self, stage: Stage, replies: dict[str, str]) -> None:
        super().__init__(stage)
        self.replies = replies

    def handle(self, line: str) -> str:
        command, _ = wire.split_words(line)
        return self.replies.get(command, super().handle(line))


@pytest.mark.parametrize(("command", "reply", "call"), [
    ("MOVING?", "2", "is_moving"),
    ("MOVING?", "yes", "is_moving"),
    ("POS?", "x 1.000000 mm", "position"),
    ("POS?", "x 1.0 deg y 0 mm z 0 mm", "position"),
    ("POS?", "x 1e3 mm y 0 mm z 0 mm", "position"),
    ("POS?", "x 1 mm y 0 mm z 0 mm q 0 mm", "position"),
    ("POS?", "OK", "position"),
    ("TGT?", "x 1 mm x 2 mm y 0 mm z 0 mm", "target"),
    ("STOP", "DONE", "stop"),
    ("STOP", "ERR lowercase code", "stop"),
    ("STOP", "ERR", "stop"),
])
def test_replies_of_the_wrong_shape_are_protocol_errors(clock: SimClock, command: str, reply: str,
                                                        call: str) -> None:
    with _Scripted(sim_stage("w1", clock), {command: reply}) as ctl, connect(ctl, clock) as stage:
        with pytest.raises(DeviceError) as info:
            getattr(stage, call)()
        assert info.value.code == "protocol"


def test_a_controller_in_the_wrong_unit_is_refused_at_set_up(clock: SimClock) -> None:
    with StageControllerSim(sim_stage("w1", clock), units={"x": "deg"}) as ctl:
        with pytest.raises(DeviceError, match="reports x in deg") as info:
            connect(ctl, clock)
        assert info.value.code == "protocol"


def test_a_silent_port_fails_at_set_up(clock: SimClock) -> None:
    master, slave = os.openpty()
    try:
        with pytest.raises(DeviceError) as info:
            make_stage({"port": os.ttyname(slave), "name": "w4", "timeout_s": FAST_TIMEOUT_S}, clock)
        assert (info.value.device, info.value.code) == ("w4", "timeout")
        assert "ID?" in str(info.value)
    finally:
        os.close(master)
        os.close(slave)


def test_the_controller_going_away_closes_the_link(clock: SimClock) -> None:
    ctl = StageControllerSim(sim_stage("w1", clock)).start()
    stage = connect(ctl, clock)
    try:
        ctl.close()
        with pytest.raises(DeviceError) as info:
            stage.position()
        assert info.value.code in ("link_closed", "timeout")  # Linux: EIO on a pty whose master is closed
        assert info.value.code == "link_closed" or sys.platform != "linux"
    finally:
        stage.close()
    stage.close()  # idempotent
    with pytest.raises(DeviceError, match="link_closed"):
        stage.position()


def test_a_missing_port_is_a_device_error(clock: SimClock, tmp_path: Path) -> None:
    with pytest.raises(DeviceError) as info:
        make_stage({"port": str(tmp_path / "ttyUSB9"), "name": "w4"}, clock)
    assert (info.value.device, info.value.code) == ("w4", "open_failed")


@pytest.mark.parametrize(("options", "message"), [
    ({}, "missing required options \\['port'\\]"),
    ({"port": "/dev/null", "speed": 9600}, "unknown options \\['speed'\\]"),
    ({"port": "/dev/null", "baud": 12345}, "'baud' must be one of"),
    ({"port": "/dev/null", "baud": "fast"}, "'baud' must be int"),
    ({"port": "/dev/null", "timeout_s": 0}, "'timeout_s' must be positive"),
    ({"port": "/dev/null", "axes": ["X!"]}, "'axes' must be a list of axis names"),
    ({"port": 3}, "'port' must be str"),
])
def test_bad_options_are_driver_errors(clock: SimClock, options: dict[str, object], message: str) -> None:
    with pytest.raises(DriverError, match=message):
        make_stage(options, clock)


def test_axes_the_controller_lacks_are_a_driver_error(controller: StageControllerSim, clock: SimClock) -> None:
    with pytest.raises(DriverError, match="missing \\['theta_z'\\]"):
        connect(controller, clock, axes=["x", "theta_z"])


def test_controller_sim_checks_its_fault_modes_and_stops_cleanly(clock: SimClock) -> None:
    ctl = StageControllerSim(sim_stage("w1", clock)).start()
    for bad in ("explode", "late:x", "err:lower case", "late:-1"):
        with pytest.raises(ValueError):  # noqa: PT011 - each raises its own message
            ctl.inject(bad)
    with pytest.raises(ValueError, match="command"):
        ctl.inject("drop", command="JUMP")
    ctl.close(timeout_s=2.0)
    ctl.close()
    assert not ctl._thread.is_alive()
    with pytest.raises(OSError):  # noqa: PT011 - the pty master is closed
        os.fstat(ctl._master)


# --- the same behaviour as the simulator's and the fakes' stages ---------------------------------------

@pytest.fixture(params=["fake", "sim", "serial"])
def any_stage(request: pytest.FixtureRequest, clock: SimClock) -> Iterator[Stage]:
    start = {"x": 0.0, "y": 0.0, "z": 0.0}
    if request.param == "fake":
        yield FakeStage("w1", ("x", "y", "z"), start, move_ticks=5,
                        limits={"x": (-20.0, 20.0), "y": (-20.0, 20.0), "z": (-20.0, 20.0)})
    elif request.param == "sim":
        yield sim_stage("w1", clock)
    else:
        with StageControllerSim(sim_stage("w1", clock)) as ctl, connect(ctl, clock) as stage:
            yield stage


def test_behaviour_is_a_stage(any_stage: Stage) -> None:
    assert isinstance(any_stage, Stage)
    assert any_stage.name == "w1"
    assert any_stage.axes == ("x", "y", "z")


def test_behaviour_move_arrives_and_keeps_other_targets(any_stage: Stage, clock: SimClock) -> None:
    any_stage.move_to({"x": 1.5, "y": -0.5})
    assert any_stage.is_moving()
    settle(any_stage, clock)
    any_stage.move_to({"z": 0.25})
    settle(any_stage, clock)
    assert any_stage.position() == pytest.approx({"x": 1.5, "y": -0.5, "z": 0.25})
    assert any_stage.target() == pytest.approx({"x": 1.5, "y": -0.5, "z": 0.25})


def test_behaviour_soft_limit_refuses_whole_move(any_stage: Stage, clock: SimClock) -> None:
    with pytest.raises(InterlockError) as info:
        any_stage.move_to({"x": 1.0, "y": 25.0})
    assert info.value.code == "soft_limit"
    assert any_stage.target() == {"x": 0.0, "y": 0.0, "z": 0.0}
    assert not any_stage.is_moving()


def test_behaviour_bad_targets_are_value_errors(any_stage: Stage) -> None:
    with pytest.raises(ValueError, match="unknown axis"):
        any_stage.move_to({"theta_q": 1.0})
    with pytest.raises(ValueError, match="finite"):
        any_stage.move_to({"x": math.nan})


def test_behaviour_stop_holds_still(any_stage: Stage, clock: SimClock) -> None:
    any_stage.move_to({"x": 2.0})
    any_stage.is_moving()
    clock.advance(0.5)
    any_stage.stop()
    assert not any_stage.is_moving()
    assert any_stage.target() == any_stage.position()
    any_stage.stop()
    assert not any_stage.is_moving()


# --- a leaf over the wire --------------------------------------------------------------------------------

def test_a_move_leaf_drives_the_serial_stage(clock: SimClock) -> None:
    py_trees.blackboard.Blackboard.clear()
    inner = sim_stage("w4", clock, start={"x": 10.0, "y": 10.0, "z": 5.0})
    with StageControllerSim(inner) as ctl, connect(ctl, clock, name="w4") as w4:
        ctx = make_context(clock=clock, devices=fake_cell(clock, w4=w4))
        result = tick_until_done(MoveStage("Lift", "w4", move_by("w4", z=1.0)), ctx)
        assert result.status == Status.SUCCESS
        assert result.elapsed_s == pytest.approx(1.0, abs=0.15)  # 1 mm at 1 mm/s of run time
        assert w4.position() == {"x": 10.0, "y": 10.0, "z": 6.0}
        assert "MOV z 6.000000 mm" in ctl.received
    py_trees.blackboard.Blackboard.clear()


# --- the controller as a program -------------------------------------------------------------------------

def test_the_controller_runs_as_a_program(clock: SimClock) -> None:
    proc = subprocess.Popen([sys.executable, "-m", "devices.drivers.stage_controller_sim", "--seconds", "20"],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        ready, _, _ = select.select([proc.stdout], [], [], 15.0)
        assert ready, "the controller did not print its port"
        port = proc.stdout.readline().strip()
        assert port.startswith("/dev/")
        with make_stage({"port": port, "name": "w1", "timeout_s": SAFE_TIMEOUT_S}, clock) as stage:
            stage.move_to({"x": 0.02})  # 20 ms of wall time at 1 mm/s
            deadline = time.monotonic() + 5.0
            while stage.is_moving():
                assert time.monotonic() < deadline, "the wall-clock stage did not arrive"
                time.sleep(0.01)
            assert stage.position()["x"] == pytest.approx(0.02)
        proc.terminate()
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        for stream in (proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()
