"""The config loader: defaults as SPEC.md, and a clear error naming the key for every bad input."""

from __future__ import annotations

from pathlib import Path

import pytest

from cell.config import CellConfig, ConfigError, load_config, with_overrides


def test_defaults_are_table_one() -> None:
    config = load_config(None)
    attitude, centre, depth = config.control.attitude, config.control.centre, config.control.depth
    assert (attitude.kp, attitude.ki, attitude.period_s) == (0.08, 0.35, 0.8)
    assert (centre.kp, centre.ki, centre.period_s) == (0.05, 0.38, 0.9)
    assert (depth.kp, depth.ki, depth.kd, depth.period_s) == (0.09, 0.29, 0.04, 1.1)
    assert attitude.n_settle == centre.n_settle == depth.n_settle == 5
    assert config.process.glue_gap_um == 10.0


def test_a_valid_file_changes_only_what_it_says(tmp_path: Path) -> None:
    path = tmp_path / "cell.toml"
    path.write_text("[control.centre]\nkp = 0.1\nki = 0.3\nperiod_s = 0.9\ntolerance = 0.5\nmax_step = 30.0\n")
    config = load_config(path)
    assert config.control.centre.kp == 0.1
    assert config.control.depth == CellConfig().control.depth


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ("[control.attitude]\nkp = -0.1\nki = 0.35\nperiod_s = 0.8\ntolerance = 0.02\nmax_step = 0.5\n",
         "control.attitude.kp"),
        ("[control.depth]\nkp = 0.1\nki = 0.3\nperiod_s = 1.1\ntolerance = 0.0\nmax_step = 20.0\n",
         "control.depth.tolerance"),
        ("[procces]\nglue_gap_um = 10\n", "procces"),
        ("[process]\nglue_gap = 10\n", "process.glue_gap"),
        ("[process]\nglue_gap_um = 'ten'\n", "process.glue_gap_um"),
        ("[process]\nguide_distance_mm = 2.0\n", "guide_distance_mm"),
        ("[run]\ntick_s = 0\n", "run.tick_s"),
        ("[process\n", "not valid TOML"),
    ],
)
def test_bad_config_names_the_problem(tmp_path: Path, text: str, named: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=named.replace(".", r"\.")):
        load_config(path)


def test_unreadable_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.toml")


def test_overrides_are_validated() -> None:
    assert with_overrides(CellConfig(), {"control.centre.kp": 0.2}).control.centre.kp == 0.2
    with pytest.raises(ConfigError, match="unknown config key"):
        with_overrides(CellConfig(), {"control.centre.kq": 0.2})
    with pytest.raises(ConfigError, match="control.centre.ki"):
        with_overrides(CellConfig(), {"control.centre.ki": -1.0})
