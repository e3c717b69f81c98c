"""The cell's own final inspection: is the part assembled within the configured tolerances?

It judges only what the cell measured (`measured` from the tree's RecordMeasured: centre and depth errors
in um, attitude error in deg) against `process.accept_*`, and the gap that implies (the target glue gap
plus the depth error, um) against the glue's bonding range (`process.glue_bond_gap_min_um` to `_max_um`).
Real hardware has nothing else to go by; simulator truth is never consulted.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from behaviors.params import ProcessParams


def _finite(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, float | int):
        return None
    return float(value) if math.isfinite(value) else None


def inspect_part(measured: Mapping[str, Any] | None, process: ProcessParams) -> tuple[str, str]:
    """("success", "") if the measured part is within tolerance, else ("rejected", reason naming each
    figure that is not, or that was not measured)."""
    if not isinstance(measured, Mapping):
        return "rejected", "rejected: no final inspection"
    problems = []
    for key, bound in (("center_um", process.accept_center_um), ("depth_um", process.accept_depth_um),
                       ("attitude_deg", process.accept_attitude_deg)):
        value = _finite(measured.get(key))
        if value is None:
            problems.append(f"{key} not measured")
        elif abs(value) > bound:
            problems.append(f"{key} {value:.3f} beyond {bound:g}")
    depth_um = _finite(measured.get("depth_um"))
    if depth_um is not None:
        gap_um = process.glue_gap_um + depth_um
        if not process.glue_bond_gap_min_um <= gap_um <= process.glue_bond_gap_max_um:
            problems.append(f"gap {gap_um:.1f} um outside the glue's bonding range "
                            f"[{process.glue_bond_gap_min_um:g}, {process.glue_bond_gap_max_um:g}] um")
    if problems:
        return "rejected", "rejected: " + "; ".join(problems)
    return "success", ""
