"""`cell budget`: the rows' worlds, the JSON's keys, a budget with every source off, bad input."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from cell.budget import ALL, IDEAL, ROWS, budget_summary, row_config, row_summary
from cell.budget_report import markdown
from cell.config import load_config
from devices.sim.error_budget import ERROR_SOURCES
from tests.cell.cli_helpers import assert_one_error_line, run_cell

ROW_KEYS = {"trials", "successes", "center_um_p95", "depth_um_p95", "attitude_deg_p95"}
SENSOR_KEYS = {"ltmi_error_um_p95", "b_attitude_error_deg_p95", "a_center_error_um_p95", "b_center_error_um_p95"}


def test_each_row_runs_its_own_world() -> None:
    config = load_config(None)
    assert row_config(config, IDEAL).sim.world == "ideal"
    for source in ERROR_SOURCES:
        sim = row_config(config, source).sim
        assert (sim.world, sim.error_sources) == ("paper", (source,))
        assert [s for s in ERROR_SOURCES if sim.source_scale(s) > 0] == [source]
    assert row_config(config, ALL).sim.error_sources == ERROR_SOURCES
    assert (IDEAL, *ERROR_SOURCES, ALL) == ROWS
    with pytest.raises(ValueError, match="unknown budget row"):
        row_config(config, "gravity")


def _trial(outcome: str, center_um: float, depth_um: float = -1.0, attitude_deg: float = 0.1) -> dict[str, Any]:
    return {"outcome": outcome, "reason": None if outcome == "success" else "edge_untrusted",
            "truth": {"center_um": center_um, "depth_um": depth_um, "attitude_deg": attitude_deg}}


def test_a_row_takes_the_p95_of_the_true_errors_of_its_successes() -> None:
    row = row_summary([_trial("success", 1.0), _trial("success", 3.0, depth_um=-2.0), _trial("failed", 50.0)])
    assert row["trials"] == 3
    assert row["successes"] == 2
    assert row["center_um_p95"] == pytest.approx(1.0 + 0.95 * 2.0)  # the failure's 50 um is not an error
    assert row["depth_um_p95"] == pytest.approx(1.0 + 0.95 * 1.0)  # absolute depth errors
    assert row["failures_by_reason"] == {"edge_untrusted": 1}
    assert row_summary([_trial("failed", 5.0)])["center_um_p95"] is None


def test_the_summary_has_every_row_and_sensor_key_even_without_results() -> None:
    summary = budget_summary([], seed=1, trials=0, severity=1.0, wall_time_s=0.0)
    assert set(summary["ideal"]) >= ROW_KEYS
    assert set(summary["all"]) >= ROW_KEYS
    assert set(summary["sources"]) == set(ERROR_SOURCES)
    assert set(summary["sensors"]) >= SENSOR_KEYS
    assert "| ideal (reference) | 0/0 |" in markdown(summary)


@pytest.fixture(scope="module")
def budget_off(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path]:
    """`cell budget --trials 2 --workers 1 --severity 0 --json --out DIR`: every source off everywhere."""
    out = tmp_path_factory.mktemp("budget") / "out"
    from cell.cli import main

    # (no capsys in a module fixture: the figures are read from the budget.json it writes)
    code = main(["budget", "--trials", "2", "--workers", "1", "--severity", "0", "--json", "--out", str(out)])
    assert code == 0
    return json.loads((out / "budget.json").read_text(encoding="utf-8")), out


def test_the_budget_json_has_the_issues_keys(budget_off: tuple[dict[str, Any], Path]) -> None:
    summary, out = budget_off
    assert set(summary["sources"]) >= {"ltmi", "side_views", "parts", "motion", "vibration", "glue", "imaging"}
    for row in (summary["ideal"], summary["all"], *summary["sources"].values()):
        assert set(row) >= ROW_KEYS
        assert row["trials"] == 2
    assert set(summary["sensors"]) >= SENSOR_KEYS
    assert summary["severity"] == 0.0
    assert len(summary["trial_seeds"]) == 2
    assert len(list((out / "ideal").glob("trial-*.mcap"))) == 2  # the logs are kept with --out


def test_a_source_switched_off_everywhere_gives_the_ideal_figures(budget_off: tuple[dict[str, Any], Path]) -> None:
    summary, _ = budget_off
    ideal = {k: summary["ideal"][k] for k in ROW_KEYS}
    assert ideal["successes"] == 2  # the ideal world assembles
    for name, row in [*summary["sources"].items(), ("all", summary["all"])]:
        assert {k: row[k] for k in ROW_KEYS} == ideal, name


@pytest.mark.parametrize(("argv", "names"), [
    (["budget", "--trials", "0"], ["budget", "--trials"]),
    (["budget", "--severity", "6"], ["budget", "--severity", "[0, 5]"]),
    (["budget", "--severity", "nan"], ["budget", "--severity"]),
    (["budget", "--workers", "0"], ["budget", "--workers"]),
    (["budget", "--seed", "-1"], ["budget", "--seed"]),
    (["budget", "--config", "/nonexistent/cell.toml"], ["budget", "cell.toml"]),
])
def test_bad_input_gives_one_error_line(argv: list[str], names: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run_cell(argv, capsys)
    assert code == 2
    assert out == ""
    assert_one_error_line(err, *names)


def test_an_out_that_is_a_file_or_not_empty_is_refused_before_any_trial(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a_file = tmp_path / "file"
    a_file.write_text("x", encoding="utf-8")
    code, _, err = run_cell(["budget", "--out", str(a_file)], capsys)
    assert code == 2
    assert_one_error_line(err, "budget: --out", "not a directory")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "other.txt").write_text("keep me", encoding="utf-8")
    code, _, err = run_cell(["budget", "--out", str(tmp_path / "full")], capsys)
    assert code == 2
    assert_one_error_line(err, "budget: --out", "not empty")
    assert (tmp_path / "full" / "other.txt").read_text(encoding="utf-8") == "keep me"
