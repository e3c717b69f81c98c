"""Each error source switched off reproduces the ideal world bit for bit: the devices' readings, frames and
truth along a scripted sequence, and a whole assembly.

Each source's own tests check its device apart (tests/devices/test_*_errors.py, test_stages_motion.py,
test_side_edge.py, test_vibration.py, test_part_tolerances.py, test_imaging.py); here every device of one cell
is driven together, so that a source whose scale is 0 is seen to draw from no other stream and change no
other device.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from devices.clock import SimClock
from devices.sim import SimCell, SimConfig
from devices.sim.error_budget import ERROR_SOURCES, ErrorSource
from tests.cell.cli_helpers import run_cell
from tests.cell.worlds import IDEAL_CALIBRATION, IDEAL_TOML, ideal_seed1_figures, seed1_figures

IDEAL = SimConfig(world="ideal")


def _scripted(config: SimConfig, seed: int = 3) -> tuple[dict[str, Any], list[np.ndarray]]:
    """Move every stage, expose every camera, read the LTMI, cure and release: (what was read, the frames)."""
    clock = SimClock()
    cell = SimCell(config, seed, clock)
    d = cell.devices
    d.w1.move_to({"x": d.w1.position()["x"] + 0.2, "z": d.w1.position()["z"] + 0.01})
    d.w4.move_to({"x": 8.0, "y": 9.5})
    d.w5.move_to({"theta_x": 0.3, "theta_y": -0.2})
    clock.advance(3.0)
    frames = []
    for cam in (d.c1, d.c2, d.c3):
        cam.trigger()
    clock.advance(0.05)
    frames += [cam.read_frame().image for cam in (d.c1, d.c2, d.c3)]
    # The laser spot on A's ring, 1 mm from its centre (A moved with W4 by (-2, -0.5) mm from (3, 2); the spot
    # is offset from C1 on W1).
    offset = config.ltmi.offset_mm
    d.w1.move_to({"x": 2.0 - offset[0], "y": 1.5 - offset[1]})
    clock.advance(20.0)
    d.ltmi.trigger()
    clock.advance(0.2)
    reading = d.ltmi.read()
    d.uv.uv_on()
    clock.advance(11.0)
    d.uv.uv_off()
    seen = {"reading": (reading.height_mm, reading.reason), "dose_s": d.uv.dose_s(),
            "positions": (d.w1.position(), d.w4.position(), d.w5.position()),
            "truth": cell.truth(), "state": cell.truth_state()}
    return seen, frames


@pytest.fixture(scope="module")
def ideal_run() -> tuple[dict[str, Any], list[np.ndarray]]:
    return _scripted(IDEAL)


@pytest.mark.parametrize("config", [
    *(SimConfig(error_sources=(source,), severity=0.0) for source in ERROR_SOURCES),
    SimConfig(error_sources=()),
    SimConfig(world="ideal", severity=3.0),
], ids=[*(f"{source}-at-severity-0" for source in ERROR_SOURCES), "paper-with-no-source", "ideal-at-severity-3"])
def test_a_source_off_drives_the_devices_as_the_ideal_world(
        config: SimConfig, ideal_run: tuple[dict[str, Any], list[np.ndarray]]) -> None:
    seen, frames = _scripted(config)
    ideal_seen, ideal_frames = ideal_run
    assert seen == ideal_seen
    for frame, ideal_frame in zip(frames, ideal_frames, strict=True):
        np.testing.assert_array_equal(frame, ideal_frame)


@pytest.mark.parametrize("source", ERROR_SOURCES)
def test_a_source_on_changes_what_the_cell_sees(
        source: ErrorSource, ideal_run: tuple[dict[str, Any], list[np.ndarray]]) -> None:
    """The other side of the check above: each source, on alone, changes the scripted sequence."""
    seen, frames = _scripted(SimConfig(error_sources=(source,)))
    ideal_seen, ideal_frames = ideal_run
    assert seen != ideal_seen or any(not np.array_equal(f, g) for f, g in zip(frames, ideal_frames, strict=True))


def test_the_paper_world_at_severity_0_assembles_as_the_ideal_world(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`cell run --seed 1 --severity 0` on the default (paper) world: the ideal world's run, to the bit."""
    calibration = tmp_path / "ideal-calibration.json"
    calibration.write_text(IDEAL_CALIBRATION.to_json(), encoding="utf-8")
    config = tmp_path / "paper.toml"
    config.write_text(f"[run]\ncalibration_file = {str(calibration)!r}\n", encoding="utf-8")
    assert IDEAL_TOML not in config.read_text(encoding="utf-8")
    def run(args: list[str]) -> tuple[int, str, str]:
        return run_cell(args, capsys)

    assert seed1_figures(run, config, tmp_path / "run.mcap", "--severity", "0") == ideal_seed1_figures(tmp_path, run)
