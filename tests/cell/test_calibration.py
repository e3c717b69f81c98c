"""The cell's calibration routines measure what they use, starting from design values (cell.calibration)."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from cell.calibrate_sim import calibrate_simulated_cell
from cell.calibration import CalibrationSteps, LtmiOffsetError, ltmi_offset_mm, top_view_pixel_um
from cell.config import CellConfig
from cell.design_values import LTMI_DESIGN_OFFSET_MM, LTMI_MOUNT_TOLERANCE_MM
from cell.procedures import autofocus, move
from cell.runner import Run
from devices.clock import SimClock
from devices.sim import SimCell, SimConfig
from tests.cell.worlds import IDEAL_CALIBRATION

HOLE_RADIUS_MM = 0.5
IDEAL = {"world": "ideal"}


def sim_with(seed: int = 3, **sections: dict) -> tuple[SimCell, SimClock]:
    clock = SimClock()
    return SimCell(SimConfig.model_validate({**IDEAL, **sections}), seed, clock), clock


def over_b(sim: SimCell, clock: SimClock) -> np.ndarray:
    """W1 with C1 over B's nominal floor (as calibrate_cell puts it); returns B's true hole centre (x, y) mm:
    the referee's value, so that the LTMI search is tested alone."""
    b = sim.nominal
    move(sim.w1, clock, {"x": b.b_center_xy_mm[0], "y": b.b_center_xy_mm[1], "z": b.b_floor_z_mm})
    return np.asarray(sim.world.b_pose().origin_mm[:2], dtype=float)


def test_the_sims_ltmi_is_mounted_off_its_drawing() -> None:
    true = np.asarray(SimConfig().ltmi.offset_mm)
    error_mm = float(np.linalg.norm(true - np.asarray(LTMI_DESIGN_OFFSET_MM)))
    assert 0.1 <= error_mm <= LTMI_MOUNT_TOLERANCE_MM  # a few tenths of a mm, within what the search covers


@pytest.mark.parametrize("error_mm", [(0.0, 0.0), (-0.26, 0.17), (0.4, 0.0), (0.0, -0.4), (-0.28, -0.28),
                                      (0.28, 0.28)])
def test_ltmi_offset_found_from_the_drawing_within_the_mount_tolerance(error_mm: tuple[float, float]) -> None:
    true = np.asarray(LTMI_DESIGN_OFFSET_MM) + np.asarray(error_mm)
    sim, clock = sim_with(ltmi={"offset_mm": tuple(true)})
    b_centre = over_b(sim, clock)
    steps = CalibrationSteps()
    found = ltmi_offset_mm(sim.devices, clock, b_centre, HOLE_RADIUS_MM, steps)
    # The bisection's resolution and the reading noise of the ideal world's LTMI, ~0.3 um each.
    assert found == pytest.approx(tuple(true), abs=0.0015)


def test_ltmi_mount_off_by_more_than_the_hole_is_refused_not_misfound() -> None:
    true = np.asarray(LTMI_DESIGN_OFFSET_MM) + np.array([0.0, 0.6])  # the drawing's start lands on B's floor
    sim, clock = sim_with(ltmi={"offset_mm": tuple(true)})
    b_centre = over_b(sim, clock)
    with pytest.raises(LtmiOffsetError) as caught:
        ltmi_offset_mm(sim.devices, clock, b_centre, HOLE_RADIUS_MM, CalibrationSteps())
    assert caught.value.reason == "start_not_in_hole"


def test_ltmi_offset_beyond_the_tolerance_is_found_with_a_warning(caplog: pytest.LogCaptureFixture) -> None:
    true = np.asarray(LTMI_DESIGN_OFFSET_MM) + np.array([0.3, -0.3])  # 0.42 mm off: inside the hole still
    sim, clock = sim_with(ltmi={"offset_mm": tuple(true)})
    b_centre = over_b(sim, clock)
    with caplog.at_level(logging.WARNING, logger="cell.calibration"):
        found = ltmi_offset_mm(sim.devices, clock, b_centre, HOLE_RADIUS_MM, CalibrationSteps())
    assert found == pytest.approx(tuple(true), abs=0.0015)
    assert any("beyond the mount's tolerance" in r.getMessage() for r in caplog.records)


@pytest.mark.parametrize("true_um_per_px", [3.2, 3.5, 3.8])
def test_top_view_pixel_is_measured_not_its_design_value(true_um_per_px: float) -> None:
    sim, clock = sim_with(c1={"um_per_px": true_um_per_px})
    over_b(sim, clock)
    autofocus(sim.w1, sim.c1, clock, sim.nominal.b_floor_z_mm)
    got = top_view_pixel_um(sim.devices, clock, HOLE_RADIUS_MM, 0.4, design_um_per_px=3.5)
    assert got == pytest.approx(true_um_per_px, rel=2e-3)


@pytest.fixture(scope="module")
def as_built() -> tuple[SimConfig, object]:
    """A cell whose optics and LTMI mount are all off their design values (ideal world otherwise)."""
    sim_cfg = {**IDEAL, "c1": {"um_per_px": 3.42}, "c2": {"um_per_px": 2.43},
               "c3": {"um_per_px": 2.58, "beta_deg": (0.16, 1.15, 0.95)}, "ltmi": {"offset_mm": (-11.8, 2.75)}}
    config = CellConfig.model_validate({"sim": sim_cfg})
    return config.sim, calibrate_simulated_cell(config, 0)


def test_calibration_records_what_it_measured_not_design_values(as_built) -> None:
    sim_cfg, cal = as_built
    assert cal.c1_um_per_px == pytest.approx(sim_cfg.c1.um_per_px, rel=2e-3)
    assert cal.c2_um_per_px == pytest.approx(sim_cfg.c2.um_per_px, rel=1e-3)
    assert cal.c3_um_per_px == pytest.approx(sim_cfg.c3.um_per_px, rel=1e-3)
    assert cal.ltmi_offset_mm == pytest.approx(sim_cfg.ltmi.offset_mm, abs=0.002)
    assert cal.beta_c2_deg == pytest.approx(sim_cfg.c2.beta_deg, abs=0.03)
    assert cal.beta_c3_deg == pytest.approx(sim_cfg.c3.beta_deg, abs=0.03)


# The calibration measured on the ideal world (seed 0), frozen in tests/cell/worlds.py so that the pin below
# holds whoever re-measures cell/data/calibration_default.json later.
MEASURED = IDEAL_CALIBRATION


def test_ideal_world_assembles_as_before_with_the_ltmi_mounted_as_built(tmp_path) -> None:
    """The only change to the world is the LTMI's as-built offset, and the calibration measures it: the
    ideal world's seed-1 assembly ends with the very truth it had with the drawing's offset and the
    drawing's calibration (depth 0.1338200757372494 um; centre 0.6229967198619805 um since the referee measures
    it from B's hole axis, f2d40bb: it was 0.6959740659315529 um as the x-y distance of the centres). Re-pinned
    for the controller of issue #12 (B trimmed by the LTMI, A's thickness measured, derived settle rules),
    which ends this run at a centre of 0.7655437522748313 um and a depth of -0.11846291662679143 um."""
    config = CellConfig.model_validate({"sim": IDEAL})
    result = Run(config, 1, tmp_path / "run.mcap", calibration=MEASURED).execute()
    assert result.outcome == "success"
    assert result.truth is not None
    assert result.truth["center_um"] == 0.7655437522748313
    assert result.truth["depth_um"] == -0.11846291662679143
