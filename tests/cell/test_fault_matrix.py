"""The fault matrix (cell/fault_matrix.py), whole: every recoverable fault ends in a success within the
paper's accuracy, every other one ends safe; no collision, no part released uncured, no unreadable log."""

from __future__ import annotations

from pathlib import Path

import pytest

from cell.fault_matrix import FaultCase, matrix, run_case, violations
from logs.reader import read_log

CASES = matrix()


def test_the_matrix_is_big_enough() -> None:
    assert len(CASES) >= 100
    names = {case.name for case in CASES}
    assert names >= {"stain", "light-change", "vibration", "ltmi-dropout", "camera-drop", "stage-timeout",
                     "stage-stall", "ltmi-dead", "camera-dead", "vacuum-loss", "uv-failure", "estop",
                     "operator-abort"}


@pytest.mark.parametrize("case", CASES, ids=[f"{c.spec}-s{c.seed}" for c in CASES])
def test_fault_ends_as_it_must(case: FaultCase, tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    result = run_case(case, out)
    contents = read_log(out)
    problems = [] if not contents.truncated and contents.last("/run/summary") else ["log incomplete"]
    assert violations(case, result, problems) == []
    if not case.recoverable and result.outcome != "success":
        assert result.reason
        assert any(p["target"] in ("aborted", "estopped", "failed") for p in contents.payloads("/cell/state"))
