"""benchmarks/severity.py's pure parts on a made-up campaign (no campaign runs): the figures it collects from a
campaign's summary (built by the campaign's own `summarise`) and trials, its tables, its chart."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from benchmarks.severity import (
    _new_results,
    campaign_argv,
    chart,
    parse_args,
    rounded,
    severity_figures,
    tables,
)
from cell.campaign_stats import summarise


def _trial(outcome: str, reason: str | None = None, truth: tuple[float, float, float] | None = None,
           cycle_time_s: float | None = None, **flags: Any) -> dict[str, Any]:
    return {"outcome": outcome, "reason": reason, "cycle_time_s": cycle_time_s, "sim_time_s": 200.0,
            "truth": None if truth is None else {"center_um": truth[0], "depth_um": truth[1],
                                                 "attitude_deg": truth[2], **flags}}


def _campaign(trials: list[dict[str, Any]], severity: float) -> dict[str, Any]:
    """A campaign's `--json` summary as `cell campaign` builds it (its pooled part and the severity)."""
    return {**summarise(trials), "world": "paper", "profile": "optimised", "severity": severity}


TRIALS = [
    _trial("success", "", (1.0, -0.5, 0.10), 100.0),
    _trial("success", "", (2.0, 2.5, 0.20), 120.0),  # beyond the paper's 2 um of depth
    _trial("success", "", (3.5, 0.1, 0.05), 110.0),  # beyond 3 um of centre
    _trial("rejected", "rejected: depth -4.0 um beyond 2", (0.5, -4.0, 0.40), 130.0),
    _trial("aborted", "release_before_cure", (9.0, 8.0, 0.1), None, collisions=1, released_uncured=True),
    _trial("aborted", "release_before_cure", (1.0, 1.0, 0.1)),
    _trial("aborted", "step_too_large", (1.0, 30.0, 0.1)),
    _trial("error", "error:RuntimeError"),
]


def test_figures_count_outcomes_and_take_the_true_p95s() -> None:
    row = severity_figures(_campaign(TRIALS, 1.5), TRIALS)
    assert (row["severity"], row["trials"], row["successes"], row["rejected"], row["aborted"]) == (1.5, 8, 3, 1, 3)
    assert row["success_rate"] == pytest.approx(3 / 8)
    assert row["aborted_by_reason"] == {"release_before_cure": 2, "step_too_large": 1}
    assert row["other_failures"] == {"error: error:RuntimeError": 1}
    assert (row["collisions"], row["released_uncured"]) == (1, 1)
    assert row["within_paper"] == {"center_um": 2, "depth_um": 2, "attitude_deg": 3, "all": 1}
    assert row["truth_p95_successes"]["depth_um"] == pytest.approx(np.percentile([0.5, 2.5, 0.1], 95))
    assert row["reached_end"] == 4
    assert row["truth_p95_reached_end"]["depth_um"] == pytest.approx(np.percentile([0.5, 2.5, 0.1, 4.0], 95))
    assert row["truth_p95_reached_end"]["attitude_deg"] == pytest.approx(np.percentile([0.1, 0.2, 0.05, 0.4], 95))
    assert row["cycle_time_s_mean"] == pytest.approx(110.0)


def test_a_severity_without_success_has_no_errors_of_successes() -> None:
    trials = [_trial("aborted", "edge_untrusted", (1.0, 1.0, 0.1)), _trial("rejected", "rejected: x", (4, 3, 0.5))]
    row = severity_figures(_campaign(trials, 3.0), trials)
    assert row["successes"] == 0
    assert row["truth_p95_successes"] == {"center_um": None, "depth_um": None, "attitude_deg": None}
    assert row["truth_p95_reached_end"]["center_um"] == pytest.approx(4.0)
    assert row["cycle_time_s_mean"] is None


def test_a_summary_of_another_campaign_is_refused() -> None:
    with pytest.raises(ValueError, match="Expected 8 trial results"):
        severity_figures(_campaign(TRIALS, 1.0), TRIALS[:-1])
    with pytest.raises(ValueError, match="Expected 3 successes"):
        severity_figures(_campaign(TRIALS, 1.0), [*TRIALS[1:], _trial("aborted", "x")])


def test_tables_and_chart(tmp_path: Path) -> None:
    failing = [_trial("aborted", "edge_untrusted", (1.0, 1.0, 0.1))] * 8
    rows = [severity_figures(_campaign(TRIALS, k), TRIALS) for k in (0.5, 1.0)]
    rows.append(severity_figures(_campaign(failing, 3.0), failing))
    outcomes, accuracy = tables(rows)
    assert outcomes.row_count == accuracy.row_count == 3
    path = chart(rows, tmp_path / "severity.png", subtitle="made up")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert path.stat().st_size < 200_000


def test_campaign_command(tmp_path: Path) -> None:
    args = parse_args(["--severities", "0.5", "2", "--trials", "3", "--profile", "paper", "--config", "x.toml"])
    assert args.severities == [0.5, 2.0]
    argv = campaign_argv(2.0, args, tmp_path)
    assert argv[:9] == ["campaign", "--trials", "3", "--seed", "2026", "--workers", "2", "--severity", "2"]
    assert {"--json", "--profile", "paper", str(tmp_path), str(Path("x.toml").resolve())} <= set(argv)
    assert "--profile" not in campaign_argv(1.0, argparse.Namespace(trials=1, seed=1, workers=1, profile=None,
                                                                    config=None), tmp_path)
    with pytest.raises(SystemExit):
        parse_args(["--severities", "6"])


def test_trial_lines_being_written_are_not_read(tmp_path: Path) -> None:
    path = tmp_path / "trials.jsonl"
    assert _new_results(path, 0) == []
    path.write_text(json.dumps({"trial": 0}) + "\n" + json.dumps({"trial": 1}) + "\n" + '{"tri', encoding="utf-8")
    assert _new_results(path, 0) == [{"trial": 0}, {"trial": 1}]
    assert _new_results(path, 1) == [{"trial": 1}]


def test_rounded() -> None:
    assert rounded({"a": [1.234567, float("nan")], "b": 2, "c": None}) == {"a": [1.2346, None], "b": 2, "c": None}
