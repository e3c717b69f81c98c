"""Leaves tested with scripted fakes through behaviors.testing (the way users test their own leaves)."""

from __future__ import annotations

import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from behaviors.glue import CheckCured, CureGlue, ReleaseVacuum
from behaviors.imaging import GrabFrame
from behaviors.ltmi import MeasureLtmiPoint
from behaviors.motion import MoveStage, move_by
from behaviors.params import ServoParams
from behaviors.safety import SafeStop
from behaviors.servo import ServoLoop, WaitPeriod, pid_servo
from behaviors.steps import DepthStep
from behaviors.testing import make_context, tick_until_done, write_blackboard
from devices.clock import SimClock
from devices.fakes import FakeCamera, FakeLtmi, FakeStage, fake_cell
from devices.protocols import DeviceError, InterlockError


@pytest.fixture(autouse=True)
def _clean_blackboard() -> None:
    py_trees.blackboard.Blackboard.clear()


def test_move_stage_sends_the_goal_once_and_waits_for_arrival() -> None:
    clock = SimClock()
    w4 = FakeStage("w4", ("x", "y", "z"), {"x": 10.0, "y": 10.0, "z": 5.0}, move_ticks=3)
    ctx = make_context(clock=clock, devices=fake_cell(clock, w4=w4))
    result = tick_until_done(MoveStage("Lift", "w4", move_by("w4", z=1.0)), ctx)
    assert result.status == Status.SUCCESS
    assert w4.called("move_to") == [{"z": 6.0}]
    assert result.ticks >= 3


def test_move_stage_times_out_and_stops_the_stage() -> None:
    clock = SimClock()
    w4 = FakeStage("w4", ("x", "y", "z"), {"x": 10.0, "y": 10.0, "z": 5.0}, move_ticks=10_000)
    ctx = make_context(clock=clock, devices=fake_cell(clock, w4=w4))
    result = tick_until_done(MoveStage("Lift", "w4", move_by("w4", z=1.0), timeout_s=2.0), ctx)
    assert (result.status, result.reason) == (Status.FAILURE, "stage_timeout")
    assert w4.called("stop")
    assert ctx.failures[-1].reason == "stage_timeout"


def test_grab_frame_retakes_one_lost_frame() -> None:
    clock = SimClock()
    image = np.full((8, 8), 7, np.uint8)
    camera = FakeCamera("c1", [DeviceError("c1", "frame_lost", "lost"), image], (8, 8), clock=clock,
                        frame_time_s=0.05)
    ctx = make_context(clock=clock, devices=fake_cell(clock, c1=camera))
    leaf = GrabFrame("Grab", "c1", "top/frame")
    assert tick_until_done(leaf, ctx).status == Status.SUCCESS
    assert len(camera.called("trigger")) == 2
    assert int(leaf.bb.get("top/frame").image[0, 0]) == 7


def test_grab_frame_lets_a_dead_camera_fault() -> None:
    clock = SimClock()
    camera = FakeCamera("c1", [DeviceError("c1", "camera_dead", "no signal")], (8, 8), clock=clock)
    ctx = make_context(clock=clock, devices=fake_cell(clock, c1=camera))
    with pytest.raises(DeviceError, match="camera_dead"):
        tick_until_done(GrabFrame("Grab", "c1", "top/frame"), ctx)


@pytest.mark.parametrize("image", [np.full((8, 8), np.nan), np.zeros((0, 8), np.uint8),
                                   np.zeros((8, 8, 3), np.uint8), np.full((8, 8), 7.0)])
def test_grab_frame_refuses_a_frame_that_is_no_uint8_image(image: np.ndarray) -> None:
    # NaN or empty images from a driver: a device fault naming the camera, never a crash in perception.
    clock = SimClock()
    camera = FakeCamera("c1", [image], (8, 8), clock=clock)
    ctx = make_context(clock=clock, devices=fake_cell(clock, c1=camera))
    with pytest.raises(DeviceError, match="c1: bad_frame: expected a non-empty 2-D uint8 image") as caught:
        tick_until_done(GrabFrame("Grab", "c1", "top/frame"), ctx)
    assert caught.value.code == "bad_frame"


@pytest.mark.parametrize("height_mm", [float("nan"), float("inf")])
def test_ltmi_point_refuses_a_non_finite_reading(height_mm: float) -> None:
    clock = SimClock()
    ctx = make_context(clock=clock, devices=fake_cell(clock, ltmi=FakeLtmi([height_mm], clock=clock)))
    with pytest.raises(DeviceError, match="ltmi: bad_reading: expected a finite height"):
        tick_until_done(MeasureLtmiPoint("P1", lambda _leaf, _attempt: (1.0, 2.0), "a/p1"), ctx)


def test_ltmi_point_guides_w1_by_the_calibrated_offset_and_returns_the_world_point() -> None:
    clock = SimClock()
    ctx = make_context(clock=clock, devices=fake_cell(clock, ltmi=FakeLtmi([0.012], clock=clock)))
    leaf = MeasureLtmiPoint("P1", lambda _leaf, _attempt: (1.0, 2.0), "a/p1")
    assert tick_until_done(leaf, ctx).status == Status.SUCCESS
    dx, dy = ctx.calibration.ltmi_offset_mm
    assert ctx.devices.w1.called("move_to") == [{"x": 1.0 - dx, "y": 2.0 - dy}]
    x, y, z = leaf.bb.get("a/p1")
    assert (x, y) == pytest.approx((1.0, 2.0))
    assert z == pytest.approx(1.53 + 0.012)  # W1 z (focal plane) + height above it


def test_ltmi_no_reading_fails_and_the_retry_probes_elsewhere() -> None:
    clock = SimClock()
    ctx = make_context(clock=clock, devices=fake_cell(clock, ltmi=FakeLtmi([None, 0.0], clock=clock)))
    attempts: list[int] = []

    def point(_leaf: object, attempt: int) -> tuple[float, float]:
        attempts.append(attempt)
        return (1.0 + attempt, 2.0)

    leaf = MeasureLtmiPoint("P1", point, "a/p1")
    retry = py_trees.decorators.Retry("Retry", leaf, 3)
    assert tick_until_done(retry, ctx).status == Status.SUCCESS
    assert attempts == [0, 1]
    assert ctx.failures[0].reason == "ltmi_no_reading"


def test_cure_then_release_only_after_the_dose() -> None:
    clock = SimClock()
    ctx = make_context(clock=clock)
    assert tick_until_done(CheckCured("Check"), ctx).reason == "not_cured"
    cure = tick_until_done(CureGlue("Cure"), ctx)
    assert cure.status == Status.SUCCESS
    assert cure.elapsed_s >= ctx.process.cure_time_s
    assert not ctx.devices.uv.is_on()
    assert tick_until_done(CheckCured("Check"), ctx).status == Status.SUCCESS
    assert tick_until_done(ReleaseVacuum("Release"), ctx).status == Status.SUCCESS
    assert not ctx.devices.vacuum.is_on()


def test_release_before_cure_is_refused_by_the_device() -> None:
    ctx = make_context()
    ctx.devices.vacuum.vacuum_on()
    with pytest.raises(InterlockError):
        tick_until_done(ReleaseVacuum("Release"), ctx)
    assert ctx.devices.vacuum.is_on()
    # A is still held: the runner's vacuum watchdog must go on watching, the safe stop must not lift from a
    # release that never happened, and the final state must not say the part was released.
    assert not ctx.part_released
    assert ctx.release_w4_z_mm is None


def test_depth_step_never_commands_a_gap_below_the_minimum() -> None:
    """A huge error (A far above target) with a huge gain must not drive A into contact."""
    ctx = make_context()
    servo = pid_servo("depth", ServoParams(kp=0.0, ki=5.0, period_s=1.0, tolerance=0.5, max_step=1000.0),
                      "um")
    target_z = 1.0
    write_blackboard({"depth/a_point": (0.0, 0.0, target_z + 0.050), "depth/target_z_mm": target_z})
    tick_until_done(DepthStep("Step", servo), ctx)
    commanded_um = (ctx.devices.w4.called("move_to")[-1]["z"] - 5.0) * 1000.0
    # the gap now is glue gap + 50 um; the step may take it down to min_gap_um, not further
    assert commanded_um == pytest.approx(-(50.0 + ctx.process.glue_gap_um - ctx.process.min_gap_um))


def test_servo_loop_gives_up_with_not_converged() -> None:
    ctx = make_context()
    servo = pid_servo("depth", ServoParams(kp=0.0, ki=1e-6, period_s=0.5, tolerance=0.1, max_step=1.0,
                                           max_periods=4), "um")
    write_blackboard({"depth/a_point": (0.0, 0.0, 2.0), "depth/target_z_mm": 1.0})
    period = py_trees.composites.Sequence("Period", memory=True,
                                          children=[WaitPeriod("Tick", servo), DepthStep("Step", servo)])
    result = tick_until_done(ServoLoop("Servo", period, servo), ctx)
    assert (result.status, result.reason) == (Status.FAILURE, "not_converged")
    assert servo.periods == 4
    assert result.elapsed_s == pytest.approx(3 * 0.5, abs=0.11)  # periods are period_s apart


def test_safe_stop_lifts_a_straight_up_keeps_vacuum_and_switches_uv_off() -> None:
    clock = SimClock()
    ctx = make_context(clock=clock)
    ctx.devices.vacuum.vacuum_on()
    ctx.devices.uv.uv_on()
    assert tick_until_done(SafeStop("Safe"), ctx).status == Status.SUCCESS
    w4 = ctx.devices.w4
    assert w4.called("stop")
    assert w4.called("move_to") == [{"z": 5.0 + ctx.process.lift_clear_mm}]  # z only, upwards
    assert ctx.devices.vacuum.is_on()
    assert not ctx.devices.uv.is_on()


def test_autofocus_with_a_sweep_too_short_for_a_peak_fails_instead_of_raising() -> None:
    from behaviors.focus import Autofocus

    ctx = make_context()
    leaf = Autofocus("FocusA", lambda leaf: 1.53, "a/focus_z_mm", half_range_mm=0.01, step_mm=0.04)
    result = tick_until_done(leaf, ctx)
    assert (result.status, result.reason) == (Status.FAILURE, "focus_not_found")
    assert "landed on 1 distinct z position" in result.feedback


def test_autofocus_merges_samples_that_landed_on_one_position() -> None:
    from behaviors.focus import distinct_samples

    z, scores = distinct_samples([1.5, 1.6, 1.6, 1.7000000001], [1.0, 2.0, 4.0, 1.0])
    assert z.tolist() == [1.5, 1.6, 1.7]
    assert scores.tolist() == [1.0, 3.0, 1.0]
