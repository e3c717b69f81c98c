"""What `cell budget` shows: the budget's table (rich, and Markdown for the README) from its summary."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from rich.console import Console
from rich.table import Table

from cell.campaign_stats import PAPER_BOUNDS

SENSOR_ROWS = (
    ("ltmi_error_um", "LTMI height (A's P1..P3, B's floor and top)", "um", "~1 (paper V.A)"),
    ("b_attitude_error_deg", "B's attitude from both side views, calibrated (3-D angle)", "deg", "~0.2 (paper V.B)"),
    ("a_center_error_um", "A's centre from the top view", "um", ""),
    ("b_center_error_um", "B's centre from the top view", "um", ""),
)
"""(key, what, unit, the paper's figure) of each sensor row."""


def _f(value: float | None, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def budget_rows(summary: dict[str, Any]) -> Iterator[tuple[str, dict[str, Any]]]:
    """(label, row) in the printed order: ideal, each source alone, all."""
    yield "ideal (reference)", summary["ideal"]
    yield from summary["sources"].items()
    yield "all sources", summary["all"]


def _cells(row: dict[str, Any]) -> list[str]:
    return [f"{row['successes']}/{row['trials']}", _f(row["center_um_p95"]), _f(row["depth_um_p95"]),
            _f(row["attitude_deg_p95"], 3)]


HEADERS = ("world", "success", "centre p95 um", "depth p95 um", "attitude p95 deg")
SENSOR_HEADERS = ("sensor", "error p95", "unit", "values", "not trusted", "paper")


def print_budget(summary: dict[str, Any], console: Console | None = None) -> None:
    """The budget table and the sensors table."""
    console = console or Console()
    bounds = f"paper: centre {PAPER_BOUNDS['center_um']} um, depth {PAPER_BOUNDS['depth_um']} um, " \
             f"attitude {PAPER_BOUNDS['attitude_deg']} deg"
    table = Table(*HEADERS, title=f"Error budget: {summary['trials']} trials per row, seed {summary['seed']}, "
                                  f"severity {summary['severity']:g}", caption=bounds)
    for label, row in budget_rows(summary):
        table.add_row(label, *_cells(row), end_section=label.startswith("ideal") or label == "imaging")
    console.print(table)
    sensors = summary["sensors"]
    side = Table(*SENSOR_HEADERS, title="Sensors against truth (paper world, every source on)")
    for key, what, unit, paper in SENSOR_ROWS:
        side.add_row(what, _f(sensors.get(f"{key}_p95"), 3), unit, str(sensors.get(f"{key}_n", 0)),
                     str(sensors.get(f"{key}_rejected", 0)), paper)
    console.print(side)
    if summary.get("interrupted"):
        console.print("[red]interrupted[/]: the figures cover the trials that finished")


def markdown(summary: dict[str, Any]) -> str:
    """The two tables as Markdown (the README's section)."""
    lines = ["| " + " | ".join(HEADERS) + " |", "|" + " --- |" * len(HEADERS)]
    for label, row in budget_rows(summary):
        lines.append("| " + " | ".join([label, *_cells(row)]) + " |")
    lines += ["", "| sensor | error p95 | values | not trusted | paper |", "| --- | --- | --- | --- | --- |"]
    sensors = summary["sensors"]
    for key, what, unit, paper in SENSOR_ROWS:
        lines.append(f"| {what} | {_f(sensors.get(f'{key}_p95'), 3)} {unit} | {sensors.get(f'{key}_n', 0)} | "
                     f"{sensors.get(f'{key}_rejected', 0)} | {paper or '-'} |")
    return "\n".join(lines) + "\n"
