"""Human-readable output of `cell run`: a short rich table of outcome, stage times and errors."""

from __future__ import annotations

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from cell.runner import RunResult
from logs.replay import PAPER_STAGES_S


def print_run(result: RunResult, console: Console | None = None) -> None:
    """Print one run's outcome, its stage times next to the paper's, and measured vs true errors."""
    console = console or Console()
    colour = "green" if result.outcome == "success" else "red"
    # a log's path, a leaf's name or a reason may hold "[...]": printed as text, never as rich markup
    where = f": {result.failed_leaf}" if result.failed_leaf else ""
    console.print(f"[bold {colour}]{result.outcome}[/]" + (escape(f"{where}: {result.reason}")
                                                          if result.outcome != "success" else ""))
    state = result.final_state
    if state.get("unsafe"):
        console.print("[bold red]safe state NOT reached:[/] " + escape("; ".join(map(str, state["unsafe"]))))
    elif result.outcome != "success" and state:
        console.print(f"safe stop: stages stopped, UV off, A {state.get('a_clear_of_b_mm')} mm clear, "
                      f"vacuum {'on' if state.get('vacuum_on') else 'off'}")
    console.print(escape(f"{result.ticks} ticks, {result.sim_time_s:.1f} s simulated (paper ~276 s), "
                         f"{result.wall_time_s:.2f} s wall; log {result.log or '(none written)'}"))
    if result.log_error:
        console.print("[bold red]the log could not be written whole:[/] " + escape(result.log_error))
    stages = Table("stage", "sim s", "paper s", title="Stage times")
    for name, seconds in result.stages.items():
        paper = PAPER_STAGES_S.get(name)
        stages.add_row(name, f"{seconds:.1f}", f"{paper:.0f}" if paper else "")
    console.print(stages)
    errors = Table("error", "measured", "true", "paper bound", title="Final errors")
    truth = result.truth or {}
    for key, bound in (("center_um", 3.0), ("depth_um", 2.0), ("attitude_deg", 0.3)):
        measured = result.measured.get(key)
        true = truth.get(key)
        errors.add_row(key, f"{measured:.3f}" if measured is not None else "-",
                       f"{true:.3f}" if true is not None else "-", f"{bound}")
    console.print(errors)
    if truth:
        console.print(f"collisions {truth.get('collisions')}, released uncured {truth.get('released_uncured')}")
