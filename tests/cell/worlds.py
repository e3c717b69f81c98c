"""The ideal world for the cell tests that need it: one place to pin a test to it and to unpin it.

The default simulated world is the paper world (devices/sim/error_budget.py). A test goes on the ideal world
(exact parts, a quiet LTMI, rigid stages, a rated lamp) when it checks a mechanism under ideal conditions,
or when it needs an assembly to succeed and the controller cannot yet do it on the paper world: on seeds 2
and 4 it aborts the cure under a dim lamp (ReleaseVacuum, release_before_cure: issue #12). Such tests say so.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from cell.config import CellConfig
from perception.calibration import CellCalibration

IDEAL = CellConfig.model_validate({"sim": {"world": "ideal"}})
"""The default configuration on the ideal world."""

IDEAL_TOML = '[sim]\nworld = "ideal"\n'
"""A config file's text selecting the ideal world (for `cell ... --config`)."""


def ideal_config_file(folder: Path) -> Path:
    """`folder`/ideal.toml, a config file selecting the ideal world, written."""
    path = folder / "ideal.toml"
    path.write_text(IDEAL_TOML, encoding="utf-8")
    return path


IDEAL_CALIBRATION = CellCalibration(
    ltmi_offset_mm=(-12.2598876953125, 3.169921875),
    beta_c2_deg=(0.9088784803455565, 0.06088259766216131, -1.1250718722657584),
    beta_c3_deg=(0.15170862961084425, 1.166690865466318, 0.9580719217378844),
    J1=((0.9998155215574478, 0.025665303849198295), (0.022966252263145748, 0.9995561210877213)),
    J2=((0.9983868025057236, -0.009100175840390273), (0.009979645980352107, 1.0023491473567159)),
    c1_um_per_px=3.5062932552763106, c2_um_per_px=2.500223226889379, c3_um_per_px=2.5001510445911252,
    source="cell calibrate on the simulated cell (ideal world), session seed 0",
)
"""The calibration `cell calibrate` measured on the ideal world (seed 0, commit a9a0119), frozen: the shipped
default is re-measured on the paper world (commit 849ac80), and a pin of the ideal world's runs must not move
with it (tests/cell/test_calibration.py freezes the same one)."""


def ideal_calibrated_config_file(folder: Path) -> Path:
    """`folder`/ideal-calibrated.toml: the ideal world, run with IDEAL_CALIBRATION (written beside it)."""
    calibration = folder / "ideal-calibration.json"
    calibration.write_text(IDEAL_CALIBRATION.to_json(), encoding="utf-8")
    path = folder / "ideal-calibrated.toml"
    path.write_text(IDEAL_TOML + f"[run]\ncalibration_file = {str(calibration)!r}\n", encoding="utf-8")
    return path


Runner = Callable[[list[str]], tuple[int, str, str]]


def seed1_figures(run: Runner, config: Path, out: Path, *extra: str) -> tuple[float, float, float]:
    """(true centre um, true depth um, sim time s) of `cell run --seed 1 --config config --out out *extra`,
    run through `run`, which must exit 0."""
    code, text, _ = run(["run", "--seed", "1", "--json", "--config", str(config), "--out", str(out), *extra])
    assert code == 0
    result = json.loads(text)
    return result["truth"]["center_um"], result["truth"]["depth_um"], result["sim_time_s"]


def ideal_seed1_figures(folder: Path, run: Runner) -> tuple[float, float, float]:
    """seed1_figures of the ideal world with IDEAL_CALIBRATION, run now (the controller changes; the ideal
    world does not)."""
    return seed1_figures(run, ideal_calibrated_config_file(folder), folder / "ideal.mcap")
