"""Property tests of the device-layer interlocks: whatever sequence of commands a tree (or a bug) sends,
the simulated cell's devices never release A uncured, and never let A sink below B's counterbore floor;
a z approach toward B with x-y not aligned is refused."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from devices.clock import SimClock
from devices.protocols import DeviceError, InterlockError
from devices.sim import SimCell, SimConfig
from devices.sim.config import PlacementConfig

# W4 targets around the way from A's start to over B (W4 coordinates, mm): A starts 1.5 mm above and
# about 3.6 mm beside B; moving W4 by (-3, -2, -1.5) brings it roughly over and onto B.
W4_START = {"x": 10.0, "y": 10.0, "z": 5.0}
commands = st.lists(
    st.one_of(
        st.tuples(st.just("move"), st.floats(-3.4, 0.4), st.floats(-2.4, 0.4), st.floats(-1.7, 0.5)),
        st.tuples(st.just("vacuum_off")),
        st.tuples(st.just("vacuum_on")),
        st.tuples(st.just("uv_on")),
        st.tuples(st.just("uv_off")),
        st.tuples(st.just("wait"), st.floats(0.0, 6.0)),
    ),
    min_size=1, max_size=25,
)


def _apply(cell: SimCell, clock: SimClock, command: tuple) -> None:
    devices = cell.devices
    kind = command[0]
    try:
        if kind == "move":
            _, dx, dy, dz = command
            devices.w4.move_to({"x": W4_START["x"] + dx, "y": W4_START["y"] + dy, "z": W4_START["z"] + dz})
        elif kind == "wait":
            clock.advance(command[1])
        else:
            getattr(devices.vacuum if kind.startswith("vacuum") else devices.uv, kind)()
    except InterlockError:
        pass  # refused: that is the interlock doing its job
    except DeviceError:
        pass


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(1, 10_000), sequence=commands)
def test_no_command_sequence_releases_a_uncured_or_sinks_it_below_the_floor(seed: int, sequence: list) -> None:
    clock = SimClock()
    cell = SimCell(SimConfig(), seed, clock)
    for command in sequence:
        _apply(cell, clock, command)
        clock.advance(0.5)
        truth = cell.truth()
        assert not truth["released_uncured"]
        assert truth["gap_um"] >= -1e-6  # A's lower surface never below B's counterbore floor


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(1, 10_000), dz=st.floats(-1.7, -1.5))
def test_a_z_approach_with_xy_off_is_refused(seed: int, dz: float) -> None:
    """Straight down from A's start (3.6 mm beside B) to B's level: refused, and nothing moves."""
    clock = SimClock()
    cell = SimCell(SimConfig(), seed, clock)
    before = cell.devices.w4.target()
    with pytest.raises(InterlockError, match="z_before_xy"):
        cell.devices.w4.move_to({"z": W4_START["z"] + dz})
    assert cell.devices.w4.target() == before
    clock.advance(3.0)
    assert cell.truth()["collisions"] == 0


def _centred_over_b(cell: SimCell, clock: SimClock, gap_um: float) -> None:
    """Drive W4 (by truth, a few passes: W4's axes are slightly rotated) until A's lower-surface centre is
    over B's counterbore floor centre, `gap_um` above it."""
    w4 = cell.devices.w4
    for _ in range(4):
        state = cell.truth_state()
        target = w4.target()
        w4.move_to({"x": target["x"] - (state["a_center_x_mm"] - state["b_center_x_mm"]),
                    "y": target["y"] - (state["a_center_y_mm"] - state["b_center_y_mm"])})
        clock.advance(5.0)
    for _ in range(300):  # down in steps the step interlock allows
        gap = cell.truth()["gap_um"]
        if gap <= gap_um + 0.5:
            break
        w4.move_to({"z": w4.target()["z"] - min(0.009, (float(gap) - gap_um) / 1000.0)})
        clock.advance(1.0)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(1, 10_000), steps_um=st.lists(st.floats(-40.0, 40.0), min_size=1, max_size=12),
       xy_um=st.floats(-40.0, 40.0))
def test_near_contact_no_command_steps_further_than_one_servo_period(seed: int, steps_um: list[float],
                                                                     xy_um: float) -> None:
    """Within the step zone above B's floor, a W4 command lowering A by more than the step limit is
    refused (and moves nothing); so is an x-y move of more than the limit inside the counterbore. Steps
    within the limit may bring A down onto the floor, never through it."""
    clock = SimClock()
    # The ideal world: the allowance below is the ideal stage's landing error; with the paper world's motion
    # errors a step also carries backlash and crosstalk (up to ~1 um more), which the interlock, judging from
    # the commanded target, does not foresee (noted for issue #13).
    config = SimConfig(world="ideal", placement=PlacementConfig(a_tilt_max_deg=0.0, b_tilt_max_deg=0.0))
    limit_um = config.machine.interlock_max_step_mm * 1000.0
    zone_um = config.machine.interlock_step_zone_mm * 1000.0
    cell = SimCell(config, seed, clock)
    _centred_over_b(cell, clock, gap_um=zone_um - 2.0)
    w4 = cell.devices.w4
    for step_um in steps_um:
        gap_before = float(cell.truth()["gap_um"])
        before = w4.target()
        try:
            w4.move_to({"z": before["z"] + step_um / 1000.0})
        except InterlockError as error:
            assert error.code in {"step_too_large", "soft_limit"}  # noqa: PT017 - a refusal does not end the sequence
            assert w4.target() == before
            continue
        clock.advance(2.0)
        lowered_um = min(gap_before, zone_um) - float(cell.truth()["gap_um"])
        assert lowered_um <= limit_um + 1.0  # + the stage's landing error
    before = w4.target()
    if cell.truth_state()["a_center_z_mm"] < cell.truth_state()["b_center_z_mm"] + 0.06 and abs(xy_um) > limit_um:
        with pytest.raises(InterlockError, match="step_too_large"):
            w4.move_to({"x": before["x"] + xy_um / 1000.0})
        assert w4.target() == before
    # Small steps may still land A on the floor (that is a touch, not a plunge); never through it.
    assert cell.truth()["gap_um"] >= -1e-6
