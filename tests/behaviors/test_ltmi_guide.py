"""The LTMI guided by the top view (behaviors.ltmi_guide): on the simulated cell, and its named failures."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from behaviors.context import CellContext
from behaviors.imaging import GrabFrame
from behaviors.ltmi_guide import EDGE_INSET_UM, GuideView, RegisterSpot, guided_ltmi_point
from behaviors.measure import MeasureCircle
from behaviors.stages import guide_point
from behaviors.testing import make_context, tick_until_done, write_blackboard
from cell.calibration_store import load_calibration
from devices.clock import SimClock
from devices.fakes import FakeLtmi, fake_cell
from devices.protocols import DeviceError
from devices.sim import SimCell, SimConfig

VIEW_A = GuideView("a/center_mm", "top/frame", "w1/view_a", (0.5, 1.5))
CALIBRATION = load_calibration(None)  # the shipped one, measured on the paper world


@pytest.fixture(autouse=True)
def _clean_blackboard() -> None:
    py_trees.blackboard.Blackboard.clear()


def _read(key: str) -> object:
    client = py_trees.blackboard.Client(name="test-read")
    client.register_key(key=key, access=py_trees.common.Access.READ)
    return client.get(key)


def _over_a(seed: int, offset_error_mm: tuple[float, float] = (0.0, 0.0)) -> tuple[SimCell, CellContext]:
    """The paper world with W1 over A, focused (truth stands in for the autofocus), A's centre measured by
    the top view and W1's position then recorded: what the stage before the LTMI points leaves behind."""
    clock = SimClock()
    cell = SimCell(SimConfig(), seed, clock)
    cell.w1.move_to({"z": cell.truth_state()["a_center_z_mm"] + cell.config.parts.a_thickness_mm})
    while cell.w1.is_moving():
        clock.advance(0.1)
    dx, dy = CALIBRATION.ltmi_offset_mm
    cal = dataclasses.replace(CALIBRATION, ltmi_offset_mm=(dx + offset_error_mm[0], dy + offset_error_mm[1]))
    ctx = make_context(clock=clock, devices=cell.devices, calibration=cal)
    for leaf in (GrabFrame("GrabA", "c1", "top/frame"),
                 MeasureCircle("FindACentre", "top/frame", (0.425, 0.575), "a/center_px", "a/center_mm")):
        assert tick_until_done(leaf, ctx).status == Status.SUCCESS
    write_blackboard({"w1/view_a": dict(cell.w1.position())})
    return cell, ctx


def _guided(i: int, retries: int = 3) -> py_trees.behaviour.Behaviour:
    return guided_ltmi_point(f"MeasureP{i}", guide_point("a/center_mm", i, 1.0), f"a/p{i}", ("a/center_mm",),
                             retries, 1, VIEW_A)


@pytest.mark.parametrize(("seed", "i"), [(4, 2), (1, 1), (6, 3)])
def test_the_guided_spot_lands_on_the_point_across_the_bearing(seed: int, i: int) -> None:
    cell, ctx = _over_a(seed)
    result = tick_until_done(_guided(i), ctx)
    assert result.status == Status.SUCCESS, result.feedback
    plan = _read(f"guide/a/p{i}")
    registration_um = _read(f"guide/a/p{i}/registration_um")
    assert isinstance(plan, dict)
    assert isinstance(registration_um, float)
    target, into = np.asarray(plan["target_mm"]), np.asarray(plan["into_face"])
    error_um = (np.asarray(cell.ltmi.spot_mm()) - target) * 1000.0
    # Where the spot truly is now, along the bearing the rim registered it on: within the bracket's half
    # width and the spot's response at the rim (the open loop lands 17.6 um off on seed 4's P2).
    assert abs(float(error_um @ into)) <= 3.5
    # The point is recorded as the calibrated offset gives it: the very W1 position a later read returns to.
    x, y, _ = _read(f"a/p{i}")  # type: ignore[misc]
    assert (x, y) == pytest.approx(tuple(target + into * registration_um / 1000.0), abs=1e-4)  # W1 quantum
    # Each guiding step is logged: the rim in the top view, every W1 step and reading, the registration.
    kinds = [p["kind"] for topic, p in result.events if topic == "/perception"]
    assert kinds[-2:] == ["guide_edge", "ltmi_edge"]
    steps = [p["args"]["guide_into_face_um"] for topic, p in result.events
             if topic == "/device" and p["device"] == "w1" and "guide_into_face_um" in p["args"]]
    readings = [p for topic, p in result.events if topic == "/device" and p["command"] == "reading"]
    assert steps[0] == 40.0
    assert len(readings) == len(steps) + 1


def test_the_registration_takes_out_what_the_open_loop_leaves() -> None:
    """Seed 4's P2: W1's crosstalk over the long move puts the open-loop spot 17.6 um off along the bearing."""
    cell, ctx = _over_a(4)
    assert tick_until_done(_guided(2), ctx).status == Status.SUCCESS
    registration_um = _read("guide/a/p2/registration_um")
    assert isinstance(registration_um, float)
    assert registration_um < -12.0
    assert pytest.approx(4.8, abs=0.01) == EDGE_INSET_UM


@pytest.mark.parametrize(("error_mm", "reason"), [(-0.06, "ltmi_guide_no_face"), (0.06, "ltmi_guide_no_edge")])
def test_a_knocked_mount_fails_with_its_reason(error_mm: float, reason: str) -> None:
    """The calibrated offset 60 um off in x (a knocked mount): P3's rim lies along +x, so the spot starts 20 um
    beyond it (no reading at all) or 100 um inside it (never leaves the face within the raster's reach)."""
    _, ctx = _over_a(1, (error_mm, 0.0))
    result = tick_until_done(_guided(3, retries=1), ctx)
    assert (result.status, ctx.failures[-1].leaf, ctx.failures[-1].reason) == (
        Status.FAILURE, "RegisterSpot[MeasureP3]", reason)


def test_a_rim_the_top_view_does_not_show_fails_and_each_retry_probes_elsewhere() -> None:
    ctx = make_context(clock=SimClock())  # the fakes' top view is blank
    assert tick_until_done(GrabFrame("Grab", "c1", "top/frame"), ctx).status == Status.SUCCESS
    write_blackboard({"a/center_mm": (3.0, 2.0), "w1/view_a": {"x": 3.0, "y": 2.0, "z": 1.53}})
    attempts: list[int] = []

    def point(_leaf: object, attempt: int) -> tuple[float, float]:
        attempts.append(attempt)
        return 3.0 + math.cos(math.radians(20 * attempt)), 2.0 + math.sin(math.radians(20 * attempt))

    result = tick_until_done(guided_ltmi_point("MeasureP1", point, "a/p1", (), 3, 1, VIEW_A), ctx)
    assert result.status == Status.FAILURE
    assert [f.reason for f in ctx.failures] == ["guide_edge_not_seen"] * 3
    assert attempts == [0, 1, 2]


def test_a_non_finite_reading_on_the_raster_is_a_device_fault() -> None:
    clock = SimClock()
    ctx = make_context(clock=clock, devices=fake_cell(clock, ltmi=FakeLtmi([0.0, float("nan")], clock=clock)))
    write_blackboard({"plan": {"target_mm": (2.0, 2.0), "edge_mm": (1.5, 2.0), "into_face": (1.0, 0.0),
                               "edge": "outer", "attempt": 0}})
    with pytest.raises(DeviceError, match="bad_reading"):
        tick_until_done(RegisterSpot("Register", "plan", "reg"), ctx)
