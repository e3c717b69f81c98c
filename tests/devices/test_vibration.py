"""Vibration of the cell's bodies (error source `vibration`): what it draws, and where the sensors see it."""

from __future__ import annotations

import numpy as np
import pytest

from devices.clock import NS_PER_S, SimClock
from devices.sim.cell import SimCell
from devices.sim.config import SimConfig
from devices.sim.error_budget import VibrationErrors
from devices.sim.vibration import BODIES, BURST_CHUNK_S, Vibration
from tests.devices.helpers import FLAT, oracle_insert

IDEAL = SimConfig(world="ideal")
VIBRATION_ONLY = SimConfig(error_sources=("vibration",))


def _ns(t_s: float) -> int:
    return round(t_s * NS_PER_S)


def test_quiet_vibration_is_off_and_zero() -> None:
    vib = Vibration.quiet()
    assert not vib.on
    assert np.array_equal(vib.displacement_um("w4", _ns(12.3)), np.zeros(3))


def test_steady_motion_has_its_rms_per_axis_and_no_bursts_when_their_rate_is_zero() -> None:
    table = VibrationErrors(burst_per_min=0.0)
    vib = Vibration(table, np.random.default_rng(3))
    t_ns = np.arange(0, 200 * NS_PER_S, NS_PER_S // 997)  # ~200 s at ~1 kHz, not locked to the sines
    for body in BODIES:
        d = np.array([vib.displacement_um(body, int(t)) for t in t_ns[:20000]])
        rms = np.sqrt(np.mean(d**2, axis=0))
        assert rms == pytest.approx([table.steady_um] * 3, rel=0.15)
    assert vib.burst_times_s(3600.0).size == 0


def test_bursts_come_at_their_rate_and_stay_within_their_peak() -> None:
    table = VibrationErrors(steady_um=0.0, burst_per_min=2.0)
    vib = Vibration(table, np.random.default_rng(5))
    times = vib.burst_times_s(7200.0)
    assert 200 < times.size < 280  # 240 expected in 2 h
    assert np.all(np.diff(times) >= 0.0)
    peak = max(float(np.linalg.norm(vib.displacement_um("w5", _ns(t + dt)))) for t in times[:40]
               for dt in np.linspace(0.0, 0.3, 61))
    # Overlapping bursts may add up; a single one never exceeds its envelope's peak.
    assert 0.3 * table.burst_um[0] < peak <= 3.0 * table.burst_um[1]
    # A body at rest before the first burst.
    quiet_before = times[0] - 1e-3
    assert np.array_equal(vib.displacement_um("w1", _ns(quiet_before)), np.zeros(3))


def test_the_motion_is_the_same_whatever_the_order_of_the_queries() -> None:
    table = VibrationErrors(burst_per_min=5.0)
    ahead, in_order = Vibration(table, np.random.default_rng(9)), Vibration(table, np.random.default_rng(9))
    late = _ns(3.5 * BURST_CHUNK_S + 0.123)
    first = ahead.displacement_um("c2", late)  # draws several chunks at once
    for t_s in np.linspace(0.0, 3.5 * BURST_CHUNK_S, 50):
        in_order.displacement_um("c2", _ns(float(t_s)))
    assert np.array_equal(first, in_order.displacement_um("c2", late))
    assert np.array_equal(ahead.displacement_um("w4", _ns(17.0)), in_order.displacement_um("w4", _ns(17.0)))


def test_severity_scales_the_same_motion() -> None:
    table = VibrationErrors()
    one, two = Vibration(table, np.random.default_rng(2)), Vibration(table.scaled(2.0), np.random.default_rng(2))
    for t_s in (0.5, 61.7, 300.2):
        assert two.displacement_um("w5", _ns(t_s)) == pytest.approx(2.0 * one.displacement_um("w5", _ns(t_s)))


def test_vibration_off_leaves_the_poses_rigid_and_draws_nothing() -> None:
    cell = SimCell(IDEAL, 1, SimClock())
    state = cell.error_rng["vibration"].bit_generator.state
    assert not cell.world.vibration.on
    a, b = cell.world.seen_poses("w1")
    rigid_a, rigid_b = cell.world.a_pose(), cell.world.b_pose()
    assert np.array_equal(a.origin_mm, rigid_a.origin_mm)
    assert np.array_equal(b.origin_mm, rigid_b.origin_mm)
    assert cell.error_rng["vibration"].bit_generator.state == state


def test_switching_vibration_on_changes_no_other_draw() -> None:
    ideal, shaken = SimCell(IDEAL, 4, SimClock()), SimCell(VIBRATION_ONLY, 4, SimClock())
    assert shaken.world.vibration.on
    # The rigid world (the trial, the stages, the parts) is the ideal world's, exactly.
    assert np.array_equal(ideal.world.a_pose().origin_mm, shaken.world.a_pose().origin_mm)
    assert np.array_equal(ideal.world.b_pose().rotation, shaken.world.b_pose().rotation)
    assert ideal.w4.true_position() == shaken.w4.true_position()
    assert np.array_equal(ideal.trial.b_floor_center_mm, shaken.trial.b_floor_center_mm)
    assert ideal.trial.ltmi_bias_um == shaken.trial.ltmi_bias_um


def test_sensors_see_the_parts_move_relative_to_their_own_body() -> None:
    cell = SimCell(VIBRATION_ONLY, 2, SimClock())
    world, vib = cell.world, cell.world.vibration
    a, b = world.seen_poses("w1")
    t = cell.clock.now_ns()
    assert np.allclose(a.origin_mm - world.a_pose().origin_mm, vib.relative_mm("w4", "w1", t))
    assert np.allclose(b.origin_mm - world.b_pose().origin_mm, vib.relative_mm("w5", "w1", t))
    _, b_front = world.seen_poses("c2")
    assert np.allclose(b_front.origin_mm - world.b_pose().origin_mm, vib.relative_mm("w5", "c2", t))
    # The LTMI's surfaces are the ones W1's head sees.
    surfaces = {name: pose for name, pose, _ in world.surfaces()}
    assert np.array_equal(surfaces["a_upper"].origin_mm, a.origin_mm)
    assert np.array_equal(surfaces["b_floor"].origin_mm, b.origin_mm)
    # Sub-micrometre to a micrometre or two: never more at severity 1.
    assert float(np.linalg.norm(a.origin_mm - world.a_pose().origin_mm)) * 1000.0 < 5.0


def test_the_glue_bonds_a_where_vibration_has_it_at_the_cure_moment() -> None:
    cfg = FLAT.model_copy(update={"error_sources": ("vibration",)})
    clock = SimClock()
    cell = SimCell(cfg, 3, clock)
    oracle_insert(cell, clock, 10.0)
    cell.world.sync()
    rigid_gap_um = cell.world.gap_um()
    cell.uv.uv_on()
    clock.advance(cfg.glue.cure_dose_s / cfg.glue.uv_intensity + 0.5)
    cell.world.sync()
    assert cell.glue.cured
    assert cell.glue.bonded
    assert cell.glue.cure_gap_um is not None
    # The bond froze the vibrated relative position: the gap now is the one the glue set at, not the rigid one.
    assert cell.world.gap_um() == pytest.approx(cell.glue.cure_gap_um, abs=1e-9)
    assert cell.glue.cure_gap_um != rigid_gap_um
    assert abs(cell.glue.cure_gap_um - rigid_gap_um) < 3.0
