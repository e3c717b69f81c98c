"""`--severity K` on `cell run`, `cell campaign` and `cell budget`: parsed, bounded, applied, recorded."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cell.cli import build_parser
from tests.cell.cli_helpers import assert_one_error_line, run_cell
from tests.cell.worlds import ideal_calibrated_config_file, ideal_seed1_figures, seed1_figures


@pytest.mark.parametrize("command", ["run", "campaign", "budget"])
@pytest.mark.parametrize(("text", "value"), [("0", 0.0), ("1", 1.0), ("2.5", 2.5), ("5", 5.0), ("1e-3", 0.001)])
def test_severity_parses_within_the_configs_bound(command: str, text: str, value: float) -> None:
    assert build_parser().parse_args([command, "--severity", text]).severity == value


@pytest.mark.parametrize("command", ["run", "campaign", "budget"])
def test_severity_defaults_to_the_configs(command: str) -> None:
    assert build_parser().parse_args([command]).severity is None


@pytest.mark.parametrize("command", ["run", "campaign", "budget"])
@pytest.mark.parametrize("text", ["-0.1", "5.01", "nan", "inf", "two", "", "1" * 60])
def test_a_bad_severity_is_one_error_line(command: str, text: str, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run_cell([command, "--severity", text], capsys)
    assert code == 2
    assert out == ""
    assert_one_error_line(err, command, "--severity", "[0, 5]")


def test_severity_on_the_ideal_world_changes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def run(args: list[str]) -> tuple[int, str, str]:
        return run_cell(args, capsys)

    config = ideal_calibrated_config_file(tmp_path)
    assert seed1_figures(run, config, tmp_path / "run.mcap", "--severity", "3") == ideal_seed1_figures(tmp_path, run)


def test_the_campaign_summary_records_the_severity(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "ideal.toml"
    config.write_text('[sim]\nworld = "ideal"\n', encoding="utf-8")
    code, out, _ = run_cell(["campaign", "--trials", "1", "--workers", "1", "--severity", "0.5", "--json",
                             "--config", str(config), "--out", str(tmp_path / "c")], capsys)
    assert code == 0
    summary = json.loads(out)
    assert (summary["severity"], summary["world"]) == (0.5, "ideal")
    assert json.loads((tmp_path / "c" / "summary.json").read_text(encoding="utf-8"))["severity"] == 0.5
