"""Test helpers for leaves, shipped in the package so users test their own leaves the same way.

    clock = SimClock()
    ctx = make_context(clock=clock)                    # scripted fakes of every device
    leaf = MoveStage("Lift", "w4", move_by("w4", z=1.0))
    result = tick_until_done(leaf, ctx)
    assert result.status == Status.SUCCESS
    assert ("move_to", {"z": 6.0}) in ctx.devices.w4.calls

Runtime code never imports this module (an import-linter contract checks it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import py_trees
from py_trees.common import Status

from behaviors.context import CellContext, Preparation
from behaviors.params import ControlParams, ProcessParams
from devices.clock import SimClock
from devices.fakes import fake_cell
from devices.protocols import CellDevices
from perception.calibration import CellCalibration

NOMINAL_CALIBRATION = CellCalibration(
    ltmi_offset_mm=(-12.0, 3.0), beta_c2_deg=(0.0, 0.0, 0.0), beta_c3_deg=(0.0, 0.0, 0.0),
    J1=((1.0, 0.0), (0.0, 1.0)), J2=((1.0, 0.0), (0.0, 1.0)), c1_um_per_px=3.5, c2_um_per_px=2.5,
    c3_um_per_px=2.5, source="behaviors.testing nominal",
)
NOMINAL_PREPARATION = Preparation(a_center_xy_mm=(3.0, 2.0), a_top_z_mm=1.53, b_center_xy_mm=(0.0, 0.0),
                                  b_floor_z_mm=0.0)


@dataclass
class TickResult:
    """How a leaf (or subtree) finished: its status, ticks taken, run time used, and the events logged."""

    status: Status
    ticks: int
    elapsed_s: float
    feedback: str
    reason: str
    events: list[tuple[str, dict[str, Any]]]


def make_context(*, clock: SimClock | None = None, devices: CellDevices | None = None,
                 calibration: CellCalibration | None = None, preparation: Preparation | None = None,
                 process: ProcessParams | None = None, control: ControlParams | None = None) -> CellContext:
    """A context with scripted fakes (or the devices given); events are collected in `ctx.events`."""
    clock = clock or SimClock()
    events: list[tuple[str, dict[str, Any]]] = []
    ctx = CellContext(
        devices=devices or fake_cell(clock), clock=clock, calibration=calibration or NOMINAL_CALIBRATION,
        preparation=preparation or NOMINAL_PREPARATION, process=process or ProcessParams(),
        control=control or ControlParams(), emit=lambda topic, payload: events.append((topic, payload)),
    )
    ctx.events = events  # type: ignore[attr-defined]
    return ctx


def write_blackboard(values: dict[str, Any]) -> None:
    """Seed blackboard keys a leaf reads (as the leaves before it in the tree would have)."""
    client = py_trees.blackboard.Client(name="test")
    for key, value in values.items():
        client.register_key(key=key, access=py_trees.common.Access.WRITE)
        client.set(key, value, overwrite=True)


def tick_until_done(behaviour: py_trees.behaviour.Behaviour, ctx: CellContext, *, dt_s: float = 0.1,
                    max_ticks: int = 10_000) -> TickResult:
    """Set up `behaviour` with `ctx` and tick it, advancing the clock by `dt_s` between ticks, until it
    returns SUCCESS or FAILURE (AssertionError if it is still running after `max_ticks`)."""
    for node in behaviour.iterate():
        node.setup(context=ctx)
    start_ns = ctx.clock.now_ns()
    for tick in range(1, max_ticks + 1):
        behaviour.tick_once()
        if behaviour.status in (Status.SUCCESS, Status.FAILURE):
            return TickResult(behaviour.status, tick, (ctx.clock.now_ns() - start_ns) / 1e9,
                              behaviour.feedback_message, str(getattr(behaviour, "reason", "")),
                              list(getattr(ctx, "events", [])))
        ctx.clock.advance(dt_s)
    raise AssertionError(f"{behaviour.name} still {behaviour.status.name} after {max_ticks} ticks")
