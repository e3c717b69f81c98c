"""The simulated LTMI with the paper world's `ltmi` source on and off: the ideal world unchanged, the source's
own stream, the readings' true errors."""

import numpy as np
import pytest

from devices.clock import SimClock
from devices.sim import SimCell, SimConfig
from devices.sim.cell import _STREAMS
from tests.devices.helpers import a_center, b_center
from tests.devices.test_ltmi import aim, read

IDEAL = SimConfig.model_validate({"world": "ideal"})
LTMI_ONLY = SimConfig.model_validate({"error_sources": ["ltmi"]})


def stream(seed: int, name: str) -> np.random.Generator:
    """A replica of the SimCell's child stream `name` for `seed`."""
    root = np.random.Generator(np.random.PCG64(seed))
    return root.spawn(len(_STREAMS))[_STREAMS.index(name)]


def points(cell: SimCell) -> list[tuple[np.ndarray, float | None]]:
    """Where the cell reads: A's ring (P1..P3-like), B's counterbore floor and B's top."""
    a, b = a_center(cell), b_center(cell)
    return [(a[:2] + np.array([1.0, 0.0]), None), (a[:2] + np.array([0.0, -1.0]), None),
            (b[:2] + np.array([0.0, 0.65]), float(b[2])), (b[:2] + np.array([0.0, 2.2]), float(b[2]))]


def test_the_source_off_leaves_the_ideal_ltmi_bit_for_bit() -> None:
    seed = 21
    clock = SimClock()
    cell = SimCell(IDEAL, seed, clock)
    noise = stream(seed, "ltmi")
    for xy, z in points(cell):
        aim(cell, clock, xy, z)
        reading = read(cell, clock)
        cell.world.sync()
        x, y = cell.ltmi.spot_mm()
        hit = cell.world.surface_under(x, y)
        assert hit is not None
        expected = hit[0] - cell.w1.true_position()["z"] + (
            float(noise.normal(0.0, IDEAL.ltmi.noise_sigma_um)) + cell.trial.ltmi_bias_um) / 1000.0
        assert reading.height_mm == expected  # exact: the same draws, the same arithmetic
    # The source's own stream was never drawn from.
    assert cell.error_rng["ltmi"].bit_generator.state == stream(seed, "errors_ltmi").bit_generator.state


def test_the_source_draws_only_from_its_own_stream() -> None:
    seed = 22
    cells = {}
    for name, cfg in (("off", IDEAL), ("on", LTMI_ONLY)):
        clock = SimClock()
        cell = SimCell(cfg, seed, clock)
        heights = []
        for xy, z in points(cell):
            aim(cell, clock, xy, z)
            heights.append(read(cell, clock).height_mm)
        cells[name] = (cell, heights)
    off, on = cells["off"][0], cells["on"][0]
    assert off.trial.ltmi_bias_um == on.trial.ltmi_bias_um
    assert np.array_equal(off.trial.a_lower_center_mm, on.trial.a_lower_center_mm)
    # The ideal noise stream advanced by the same draws; the readings differ by the source's errors.
    assert off.ltmi._rng.bit_generator.state == on.ltmi._rng.bit_generator.state
    assert cells["off"][1] != cells["on"][1]


def test_each_returned_reading_keeps_its_true_error() -> None:
    clock = SimClock()
    cell = SimCell(LTMI_ONLY, 23, clock)
    expected = []
    for xy, z in points(cell):
        aim(cell, clock, xy, z)
        reading = read(cell, clock)
        assert reading.reason == ""
        cell.world.sync()
        x, y = cell.ltmi.spot_mm()
        hit = cell.world.surface_under(x, y)
        assert hit is not None
        shape_mm = float(cell.world.surface_offset_um(hit[1], hit[2][None, :2])[0]) / 1000.0
        expected.append((reading.height_mm - (hit[0] + shape_mm - cell.w1.true_position()["z"])) * 1000.0)
    aim(cell, clock, np.array([7.5, 8.0]))  # off the parts (W1 within its limits): no reading, no record
    assert read(cell, clock).height_mm is None
    assert cell.ltmi.true_errors() == pytest.approx(expected, abs=1e-6)
    assert cell.ltmi.true_error_surfaces == ["a_upper", "a_upper", "b_floor", "b_top"]


def test_the_paper_ltmi_is_accurate_to_about_a_micrometre() -> None:
    # The paper (V.A): the LTMI's accuracy is about 1 um. Single readings where the cell reads, over trials.
    errors: list[float] = []
    for seed in range(30, 42):
        clock = SimClock()
        cell = SimCell(LTMI_ONLY, seed, clock)
        for xy, z in points(cell):
            aim(cell, clock, xy, z)
            read(cell, clock)
        errors += cell.ltmi.true_errors()
    p95 = float(np.percentile(np.abs(errors), 95))
    assert len(errors) == 48
    assert 0.7 < p95 < 2.0


def test_noise_per_reading_adds_in_quadrature() -> None:
    clock = SimClock()
    cell = SimCell(LTMI_ONLY, 24, clock)
    aim(cell, clock, a_center(cell)[:2] + np.array([0.0, 1.0]))
    heights = np.array([read(cell, clock).height_mm for _ in range(300)]) * 1000.0
    # Drift over the readings' minute is removed by a line fit; what remains is the noise.
    t = np.arange(len(heights))
    residual = heights - np.polyval(np.polyfit(t, heights, 1), t)
    expected = float(np.hypot(LTMI_ONLY.ltmi.noise_sigma_um, LTMI_ONLY.errors.ltmi.noise_sigma_um))
    assert residual.std() == pytest.approx(expected, rel=0.15)
