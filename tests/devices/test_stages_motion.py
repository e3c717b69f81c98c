"""The motion error source on the simulated stages: profile, settling, backlash, crosstalk, drift, and the
physics' contract (true_speed bounds the true speed until next_change_ns)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from devices.clock import NS_PER_S, SimClock
from devices.protocols import DeviceError
from devices.sim import SimCell
from devices.sim.config import SimConfig
from devices.sim.error_budget import ERROR_SOURCES, MotionErrors
from devices.sim.motion import Profile, Ring
from devices.sim.stages import SimStage

START = {"x": 0.0, "y": 0.0, "z": 0.0}
PAPER = SimConfig()


def motion_stage(errors: MotionErrors | None = None, *, seed: int = 1, drifts: bool = False,
                 axes: str = "w1") -> tuple[SimStage, SimClock]:
    clock = SimClock()
    cfg = PAPER.w1 if axes == "w1" else PAPER.w5
    start = START if axes == "w1" else dict.fromkeys(cfg.axes(), 0.0)
    stage = SimStage("s", cfg.axes(), start, clock, np.random.default_rng(seed),
                     motion=errors or MotionErrors(), motion_rng=np.random.default_rng(100 + seed), drifts=drifts)
    return stage, clock


def quiet(**update: float) -> MotionErrors:
    """A table with every error off but the ones named (acceleration stays: it is the stage's)."""
    base = {"ring_um": 0.0, "backlash_um": 0.0, "crosstalk_um_per_mm": 0.0, "drift_um_per_min": 0.0}
    return MotionErrors(**{**base, **update})


def wait(stage: SimStage, clock: SimClock, step_s: float = 0.001, limit_s: float = 60.0) -> float:
    waited = 0.0
    while stage.is_moving():
        clock.advance(step_s)
        waited += step_s
        assert waited < limit_s
    return waited


# --- the profile ---
def test_long_move_is_a_trapezoid_short_one_a_triangle() -> None:
    long = Profile.plan(2.0, 1.0, 2.0)
    assert long.peak_speed == 1.0
    assert long.duration_s == pytest.approx(2.0 + 0.5)  # d/v + v/a
    assert long.share(0.5) == pytest.approx(0.25 / 2.0)  # a t^2 / 2 at the end of the ramp
    assert long.share(1.25) == pytest.approx(0.5)
    short = Profile.plan(0.002, 1.0, 2.0)  # 2 um: never reaches the speed
    assert short.peak_speed == pytest.approx(math.sqrt(0.002 * 2.0))
    assert short.duration_s == pytest.approx(2.0 * math.sqrt(0.002 / 2.0))
    assert short.share(short.duration_s / 2) == pytest.approx(0.5)
    shares = [long.share(t) for t in np.linspace(0.0, long.duration_s, 200)]
    assert shares == sorted(shares)
    assert shares[0] == 0.0
    assert shares[-1] == 1.0
    for profile in (long, short):
        ts = np.linspace(0.0, profile.duration_s, 401)
        travelled = np.array([profile.share(t) for t in ts]) * profile.distance
        for k in range(len(ts) - 1):  # the bound at t holds for every later step
            later = np.abs(np.diff(travelled[k:])) / np.diff(ts[k:])
            assert np.all(later <= profile.speed_bound(ts[k]) * (1 + 1e-9) + 1e-12)


def test_two_mm_take_longer_than_at_constant_speed_and_land_on_the_target() -> None:
    stage, clock = motion_stage(quiet())
    stage.move_to({"x": 2.0})
    clock.advance(1.0)
    assert stage.position()["x"] == pytest.approx(0.75)  # 0.25 mm ramp, 0.5 s cruise
    clock.advance(1.49)
    assert stage.is_moving()
    clock.advance(0.02)
    assert not stage.is_moving()
    assert stage.position()["x"] == 2.0
    assert abs(stage.true_position()["x"] - 2.0) < 3e-3  # the 0.3 um repeatability


def test_rotary_axis_accelerates_in_deg_per_s2() -> None:
    stage, clock = motion_stage(quiet(), axes="w5")
    stage.move_to({"theta_x": 2.0})
    assert wait(stage, clock) == pytest.approx(2.5, abs=0.002)


# --- settling ---
def test_landing_rings_and_on_target_waits_for_the_window() -> None:
    errors = quiet(ring_um=0.5)
    stage, clock = motion_stage(errors)
    stage.move_to({"x": 1.0})
    clock.advance(1.5)  # the profile's end
    landing = stage.true_position(clock.now_ns() + 10 * NS_PER_S)["x"]  # after the ring
    assert stage.is_moving()
    ring_s = errors.ring_decay_s * math.log(errors.ring_um / errors.on_target_window_um)
    offsets = []
    while stage.is_moving():
        clock.advance(0.001)
        offsets.append((stage.true_position()["x"] - landing) * 1000.0)
    assert clock.now_ns() / NS_PER_S == pytest.approx(1.5 + ring_s, abs=0.002)
    assert max(offsets) == pytest.approx(0.5 * math.exp(-0.25 / errors.ring_hz / errors.ring_decay_s), rel=0.05)
    assert min(offsets) < -0.1  # it swings back past the landing
    assert stage.position()["x"] == 1.0  # the controller's count never rings


def test_ring_grows_with_the_moves_peak_speed() -> None:
    errors = quiet(ring_um=0.5)
    stage, clock = motion_stage(errors)
    stage.move_to({"x": 0.002})  # a 2 um servo step: peak 0.063 mm/s, ring 0.03 um, within the window
    clock.advance(0.063)
    assert stage.is_moving()
    clock.advance(0.001)  # the profile's 63.2 ms
    assert not stage.is_moving()


def test_ring_is_a_bounded_continuous_offset() -> None:
    ring = Ring(-0.5e-3, 2 * math.pi * 20.0, 0.08)
    assert ring.offset(0.0) == 0.0
    assert ring.offset(0.0125) < 0.0  # an overshoot in the move's direction (negative here)
    ts = np.linspace(0.0, 0.5, 2001)
    speeds = np.abs(np.diff([ring.offset(t) for t in ts])) / np.diff(ts)
    assert np.all(speeds <= [ring.speed_bound(t) for t in ts[:-1]])
    assert ring.within_s(0.1e-3) == pytest.approx(0.08 * math.log(5.0))


# --- backlash ---
def test_a_reversal_loses_the_backlash_a_repeat_does_not() -> None:
    stage, clock = motion_stage(quiet(backlash_um=1.0), seed=3)
    assert stage._motion is not None
    lost_mm = stage._motion.backlash["x"]
    assert 0.0 < lost_mm <= 1e-3
    rigid = SimStage("s", PAPER.w1.axes(), START, SimClock(), np.random.default_rng(3))  # same landings
    errors = []
    for goal in (1.0, 0.5, 0.8):
        stage.move_to({"x": goal})
        wait(stage, clock)
        rigid.move_to({"x": goal})
        errors.append(stage.true_position()["x"] - rigid.true_position(10**12)["x"])
    assert errors[0] == pytest.approx(0.0, abs=1e-12)  # the trial starts as after a move up
    assert errors[1] == pytest.approx(lost_mm, abs=1e-12)  # down: the carriage lags, above
    assert errors[2] == pytest.approx(0.0, abs=1e-12)  # up again: the play taken up the other way


def test_rotary_axes_have_no_backlash() -> None:
    stage, _ = motion_stage(axes="w5")
    assert stage._motion is not None
    backlash = stage._motion.backlash
    assert backlash["theta_x"] == backlash["theta_y"] == backlash["theta_z"] == 0.0
    assert backlash["z"] > 0.0


# --- crosstalk ---
def test_an_axis_moves_with_the_others_displacement_and_comes_back() -> None:
    stage, clock = motion_stage(quiet(crosstalk_um_per_mm=1.0), seed=5)
    assert stage._motion is not None
    c_yx = stage._motion.crosstalk("y", "x")
    assert 0.0 < abs(c_yx) <= 1e-3
    y0 = stage.true_position()["y"]
    stage.move_to({"x": 3.0})
    wait(stage, clock)
    assert stage.true_position()["y"] - y0 == pytest.approx(3.0 * c_yx, abs=1e-12)
    assert stage.position()["y"] == 0.0  # the reported position does not know
    stage.move_to({"x": 0.0})
    wait(stage, clock)
    assert stage.true_position()["y"] == pytest.approx(y0, abs=1e-12)


# --- drift ---
def test_w4_drifts_linearly_in_time_in_nm_steps() -> None:
    stage, clock = motion_stage(quiet(drift_um_per_min=0.2), drifts=True)
    assert stage._motion is not None
    rates = stage._motion.drift.rate_per_s
    assert all(0.0 < abs(r) <= 0.2e-3 / 60.0 for r in rates.values())
    before = stage.true_position()
    clock.advance(60.0)
    after = stage.true_position()
    for axis in "xyz":
        assert after[axis] - before[axis] == pytest.approx(rates[axis] * 60.0, abs=1e-6)
    assert stage.position() == START
    assert not stage.is_moving()
    assert stage.true_speed(clock.now_ns()) == dict.fromkeys("xyz", 0.0)  # at rest between the steps
    step_ns = stage.next_change_ns(clock.now_ns())
    assert step_ns is not None
    jump = max(abs(stage.true_position(step_ns)[a] - after[a]) for a in "xyz")
    assert 0.0 < jump <= 1e-6 + 1e-12


def test_only_the_drifting_stage_drifts() -> None:
    stage, clock = motion_stage(quiet(drift_um_per_min=0.2))
    before = stage.true_position()
    clock.advance(600.0)
    assert stage.true_position() == before
    assert stage.next_change_ns(clock.now_ns()) is None


# --- the physics' contract ---
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_true_speed_bounds_the_true_motion_until_the_next_change(seed: int) -> None:
    stage, clock = motion_stage(MotionErrors(ring_um=2.0, drift_um_per_min=20.0), seed=seed, drifts=True)
    rng = np.random.default_rng(seed)
    for _ in range(6):
        goal = {a: float(rng.uniform(-1.0, 1.0)) if rng.random() < 0.7 else stage.target()[a] for a in "xyz"}
        goal["x"] = float(rng.choice([goal["x"], stage.target()["x"] + 0.001]))  # some 1-um steps
        stage.move_to(goal)
        t = clock.now_ns()
        end = t + round(float(rng.uniform(0.05, 3.0)) * NS_PER_S)
        while t < end:
            change = stage.next_change_ns(t)
            seg_end = min(end, change) if change is not None else end
            bound = stage.true_speed(t)
            p0 = stage.true_position(t)
            for u in np.linspace(t, seg_end, 7)[1:]:
                p = stage.true_position(int(u))
                dt = (int(u) - t) / NS_PER_S
                for a in "xyz":
                    # change points are jumps of the drift staircase (1 nm): allowed at the segment's end
                    slack = 1.01e-6 if int(u) == seg_end else 1e-12
                    assert abs(p[a] - p0[a]) <= bound[a] * dt * (1 + 1e-9) + slack
            t = seg_end
        clock.advance((end - clock.now_ns()) / NS_PER_S)


def test_next_change_covers_the_profile_and_the_ring() -> None:
    stage, clock = motion_stage(quiet(ring_um=0.5))
    stage.move_to({"x": 1.0})
    first = stage.next_change_ns(0)
    assert first == round(1.5 * NS_PER_S)  # the profile's end
    tail = stage.next_change_ns(first)
    assert tail is not None
    assert tail > first
    assert stage.true_speed(tail)["x"] == 0.0
    assert stage.next_change_ns(tail) is None


def test_stop_holds_where_the_stage_truly_is() -> None:
    stage, clock = motion_stage(seed=4)
    stage.move_to({"x": 2.0, "y": 1.0})
    clock.advance(0.8)
    truly = stage.true_position()
    stage.stop()
    assert not stage.is_moving()
    assert stage.true_position() == truly
    clock.advance(5.0)
    assert stage.true_position() == truly
    assert stage.target() == stage.position()


def test_stall_freezes_the_profile_and_timeout_holds_the_move_open() -> None:
    stage, clock = motion_stage(quiet())
    stage.schedule_stall(round(1.0 * NS_PER_S))
    stage.move_to({"x": 2.0})
    clock.advance(1.5)
    assert not stage.is_moving()
    assert stage.position()["x"] == pytest.approx(0.75)
    assert stage.true_speed(clock.now_ns())["x"] == 0.0
    with pytest.raises(DeviceError, match="stage_stalled"):
        stage.move_to({"x": 0.0})
    other, clock = motion_stage(quiet())
    other.schedule_timeout(0, 5.0)
    other.move_to({"x": 1.0})  # 1.5 s with the ramps
    clock.advance(6.4)
    assert other.is_moving()
    clock.advance(0.2)
    assert not other.is_moving()


# --- in the cell ---
def _trace(config: SimConfig, seed: int = 3) -> list[dict[str, float]]:
    """True positions of W1, W4, W5 along a few moves, sampled every 0.1 s."""
    clock = SimClock()
    cell = SimCell(config, seed, clock)
    out = []
    moves = [("w1", {"x": cell.w1.target()["x"] + 1.0}), ("w5", {"theta_x": 0.5}),
             ("w4", {"x": cell.w4.target()["x"] + 0.5}), ("w1", {"x": cell.w1.target()["x"]})]
    for name, goal in moves:
        cell.stage(name).move_to(goal)
        for _ in range(25):
            clock.advance(0.1)
            out.append({f"{s}.{a}": v for s in ("w1", "w4", "w5") for a, v in cell.stage(s).true_position().items()})
    return out


def test_motion_off_changes_nothing() -> None:
    """The ideal world, and the paper world with the motion source off, move the stages exactly as rigid
    stages do (the ideal world's draws and arithmetic)."""
    ideal = _trace(SimConfig(world="ideal"))
    others = _trace(SimConfig(error_sources=tuple(s for s in ERROR_SOURCES if s != "motion")))
    severity0 = _trace(SimConfig(severity=0.0))
    assert ideal == others == severity0
    cell = SimCell(SimConfig(world="ideal"), 3, SimClock())
    assert all(cell.stage(s)._motion is None for s in ("w1", "w4", "w5"))


def test_motion_on_draws_from_its_own_stream_only() -> None:
    """Switching motion on changes the stages' true paths, but none of the other sources' draws."""
    on = SimCell(SimConfig(error_sources=("motion",)), 3, SimClock())
    off = SimCell(SimConfig(world="ideal"), 3, SimClock())
    assert on.w4._motion is not None
    assert on.w4._motion.drift.step_ns > 0
    assert on.w1._motion is not None
    assert on.w1._motion.drift.step_ns == 0  # only W4 drifts against W1
    assert np.array_equal(on.trial.a_lower_center_mm, off.trial.a_lower_center_mm)
    assert on.trial.ltmi_bias_um == off.trial.ltmi_bias_um
    for source in ERROR_SOURCES:
        if source != "motion":
            assert on.error_rng[source].random() == off.error_rng[source].random()
    assert _trace(SimConfig(error_sources=("motion",))) != _trace(SimConfig(world="ideal"))
