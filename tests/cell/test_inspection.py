"""The final inspection: `success` only for a part measured within tolerance, `rejected` naming the rest."""

from __future__ import annotations

import pytest

from behaviors.params import ProcessParams
from cell.inspection import inspect_part

GOOD = {"center_um": 0.9, "depth_um": 0.3, "attitude_deg": 0.01}


def test_a_part_within_every_tolerance_is_a_success() -> None:
    assert inspect_part(GOOD, ProcessParams()) == ("success", "")


@pytest.mark.parametrize(("key", "value", "said"), [
    ("center_um", 3.2, "center_um 3.200 beyond 3"),
    ("depth_um", -2.5, "depth_um -2.500 beyond 2"),
    ("attitude_deg", 0.31, "attitude_deg 0.310 beyond 0.3"),
    ("center_um", float("nan"), "center_um not measured"),
    ("attitude_deg", None, "attitude_deg not measured"),
    ("depth_um", True, "depth_um not measured"),
])
def test_a_figure_outside_or_missing_rejects_the_part_and_is_named(key: str, value: object, said: str) -> None:
    outcome, reason = inspect_part({**GOOD, key: value}, ProcessParams())
    assert outcome == "rejected"
    assert said in reason


def test_a_gap_outside_the_glue_range_is_rejected_even_within_the_depth_tolerance() -> None:
    process = ProcessParams(glue_gap_um=24.0)
    outcome, reason = inspect_part({**GOOD, "depth_um": 1.5}, process)
    assert outcome == "rejected"
    assert "gap 25.5 um outside the glue's bonding range [2, 25] um" in reason
    assert inspect_part({**GOOD, "depth_um": 0.5}, process) == ("success", "")


def test_no_inspection_at_all_is_rejected() -> None:
    assert inspect_part(None, ProcessParams()) == ("rejected", "rejected: no final inspection")
    assert inspect_part({}, ProcessParams())[0] == "rejected"
