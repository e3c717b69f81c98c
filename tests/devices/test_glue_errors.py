"""The paper world's glue (error source `glue`): the lamp's intensity, the shrinkage, the shift at release."""

from __future__ import annotations

import math

import numpy as np
import pytest

from devices.clock import NS_PER_S, SimClock
from devices.sim.cell import SimCell
from devices.sim.config import SimConfig
from devices.sim.error_budget import GlueErrors
from devices.sim.geometry import angle_between_deg
from devices.sim.glue import MIN_INTENSITY, GlueDraw, draw_glue
from tests.devices.helpers import FLAT, oracle_insert

GLUE_ONLY = FLAT.model_copy(update={"error_sources": ("glue",)})
IDEAL = FLAT.model_copy(update={"world": "ideal"})


def _inserted(cfg: SimConfig, seed: int) -> tuple[SimCell, SimClock]:
    clock = SimClock()
    cell = SimCell(cfg, seed, clock)
    oracle_insert(cell, clock, 10.0)
    cell.world.sync()
    return cell, clock


def _cure(cell: SimCell, clock: SimClock, exposure_s: float) -> None:
    cell.uv.uv_on()
    clock.advance(exposure_s)
    cell.uv.uv_off()
    cell.world.sync()


def test_the_ideal_glue_draws_the_same_and_changes_nothing() -> None:
    rng = np.random.default_rng(1)
    draw = draw_glue(GlueErrors().scaled(0.0), rng)
    assert (draw.intensity, draw.shrinkage) == (1.0, 0.0)
    assert np.array_equal(draw.release_shift_b_mm, np.zeros(3))
    # Always four draws, on or off, so a severity never shifts the stream.
    on = np.random.default_rng(1)
    draw_glue(GlueErrors(), on)
    assert rng.bit_generator.state == on.bit_generator.state


def test_intensity_stays_within_its_spread_and_never_below_a_tenth() -> None:
    table = GlueErrors()
    intensities = [draw_glue(table, np.random.default_rng(s)).intensity for s in range(300)]
    assert min(intensities) >= 1.0 - table.intensity_spread
    assert max(intensities) <= 1.0 + table.intensity_spread
    assert min(intensities) < 0.85  # spread over the range
    assert max(intensities) > 1.15
    harsh = [draw_glue(table.scaled(5.0), np.random.default_rng(s)).intensity for s in range(300)]
    assert min(harsh) == MIN_INTENSITY


def test_shrinkage_and_shift_within_their_ranges() -> None:
    table = GlueErrors()
    for seed in range(100):
        draw = draw_glue(table, np.random.default_rng(seed))
        assert table.shrinkage_percent[0] / 100 <= draw.shrinkage <= table.shrinkage_percent[1] / 100
        shift_um = float(np.linalg.norm(draw.release_shift_b_mm)) * 1000.0
        assert table.release_shift_um[0] - 1e-9 <= shift_um <= table.release_shift_um[1] + 1e-9
        assert draw.release_shift_b_mm[2] == 0.0  # in B's plane


def test_the_cure_takes_the_dose_over_the_true_intensity_and_the_lamp_reports_rated_seconds() -> None:
    cell, clock = _inserted(GLUE_ONLY, 2)
    intensity = cell.glue.draw.intensity * GLUE_ONLY.glue.uv_intensity
    cure_s = GLUE_ONLY.glue.cure_dose_s / intensity
    cell.uv.uv_on()
    start_ns = clock.now_ns()
    assert cell.glue.next_event_ns() == start_ns + math.ceil(cure_s * NS_PER_S)
    clock.advance(cure_s - 0.05)
    cell.world.sync()
    assert not cell.glue.cured
    # The lamp has no sensor: it reports exposure time at its rated intensity.
    assert cell.uv.dose_s() == pytest.approx((cure_s - 0.05) * GLUE_ONLY.glue.uv_intensity)
    clock.advance(0.1)
    cell.world.sync()
    assert cell.glue.cured


def test_a_dim_lamp_leaves_the_rated_dose_uncured() -> None:
    seed = next(s for s in range(100) if SimCell(GLUE_ONLY, s, SimClock()).glue.draw.intensity < 0.9)
    cell, clock = _inserted(GLUE_ONLY, seed)
    _cure(cell, clock, GLUE_ONLY.glue.cure_dose_s * 1.05)  # a 5 % margin is not enough for this lamp
    assert cell.uv.dose_s() >= GLUE_ONLY.glue.cure_dose_s
    assert not cell.glue.cured


def test_the_glue_shrinks_the_gap_and_the_tilt_at_the_cure() -> None:
    # A tilted against B by a little (its rim stays clear of B's floor at a 10 um gap).
    cfg = GLUE_ONLY.model_copy(update={"placement": GLUE_ONLY.placement.model_copy(update={"a_tilt_max_deg": 0.2})})
    cell, clock = _inserted(cfg, 5)
    before_um = cell.world.gap_um()
    b = cell.world.b_pose()
    tilt_before = angle_between_deg(cell.world.a_pose().normal, b.normal)
    _cure(cell, clock, 20.0)
    assert cell.glue.bonded
    shrinkage = cell.glue.draw.shrinkage
    assert 0.02 <= shrinkage <= 0.04
    assert cell.glue.cure_gap_um == pytest.approx(before_um, abs=1e-9)  # set at the gap it was given
    assert cell.world.gap_um() == pytest.approx(before_um * (1.0 - shrinkage), rel=1e-9)
    tilt_after = angle_between_deg(cell.world.a_pose().normal, cell.world.b_pose().normal)
    assert math.tan(math.radians(tilt_after)) == pytest.approx(
        (1.0 - shrinkage) * math.tan(math.radians(tilt_before)), rel=1e-6)


def test_releasing_the_bonded_a_shifts_it_in_bs_plane_once() -> None:
    cell, clock = _inserted(GLUE_ONLY, 7)
    _cure(cell, clock, 20.0)
    before = cell.truth()
    a_before = cell.world.a_pose().origin_mm
    cell.vacuum.vacuum_off()
    cell.vacuum.force_release()  # a later loss lets go of nothing more
    a_after = cell.world.a_pose().origin_mm
    b = cell.world.b_pose()
    shift_b = b.rotation.T @ (a_after - a_before)
    assert shift_b == pytest.approx(cell.glue.draw.release_shift_b_mm, abs=1e-12)
    assert cell.truth()["gap_um"] == pytest.approx(before["gap_um"], abs=1e-9)
    assert 0.1 <= float(np.linalg.norm(shift_b)) * 1000.0 <= 0.5


def test_the_ideal_glue_cures_at_the_rated_dose_and_keeps_the_gap() -> None:
    cell, clock = _inserted(IDEAL, 7)
    assert (cell.glue.draw.intensity, cell.glue.draw.shrinkage) == (GlueDraw().intensity, GlueDraw().shrinkage)
    assert not np.any(cell.glue.draw.release_shift_b_mm)
    gap_um = cell.world.gap_um()
    cell.uv.uv_on()
    assert cell.glue.next_event_ns() == clock.now_ns() + math.ceil(IDEAL.glue.cure_dose_s * NS_PER_S)
    clock.advance(IDEAL.glue.cure_dose_s + 0.1)
    cell.uv.uv_off()
    cell.vacuum.vacuum_off()
    assert cell.glue.bonded
    assert cell.world.gap_um() == gap_um
