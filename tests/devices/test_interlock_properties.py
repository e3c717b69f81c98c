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
