"""What a campaign shows: the progress bar, the summary tables (rich and Markdown), the plots, the files.

Files in the campaign folder: `campaign.json` (the plan, written first: what `--resume` checks and
continues), `summary.json` (`cell campaign --json`), `summary.md`, `trials.jsonl` (one trial result per line,
appended as trials finish, rewritten in trial order with the summary), `plots/*.png` and the trial logs
(`trial-<i>-seed<s>.mcap`, in `point-<k>/` with a sweep). `open_folder` refuses a folder that holds anything
else, unless `--resume` (the same plan: the trials complete in `trials.jsonl` are kept, the others run) or
`--force` (the campaign's own outputs are deleted first; a folder with other files is still refused); while
a campaign runs, `campaign.json` is locked (a second campaign into the folder is refused).
The plots use matplotlib's object API (`Figure` + the Agg canvas), never pyplot.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import shutil
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from cell.campaign_plan import CampaignError, TrialSpec
from cell.campaign_stats import ERRORS, PAPER_BOUNDS, failure_key
from cell.campaign_stop import is_complete
from cell.campaign_trial import OnResult
from logs.replay import PAPER_STAGES_S, PAPER_TOTAL_S

UNITS = {"center_um": "um", "depth_um": "um", "attitude_deg": "deg"}
TITLES = {"center_um": "centre error", "depth_um": "depth error", "attitude_deg": "attitude error"}
PAPER_SUCCESS = "57/60 (95 %)"


def _f(value: float | None, digits: int = 3) -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}f}"


def _rate(summary: dict[str, Any]) -> str:
    rate = summary.get("success_rate")
    return f"{summary['successes']}/{summary['trials']}" + (f" ({100 * rate:.0f} %)" if rate is not None else "")


# --- progress ----------------------------------------------------------------------------------


@contextmanager
def progress_bar(total: int, stream: IO[str] | None = None, *, completed: int = 0,
                 label: str = "campaign") -> Iterator[OnResult]:
    """A rich progress bar on `stream` (stderr by default), named `label`, `completed` trials done before;
    yields the per-result callback."""
    import sys

    console = Console(file=stream or sys.stderr)
    counts = {"success": 0, "other": 0}
    columns = (TextColumn(f"[bold]{escape(label)}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.description}"), TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn())
    with Progress(*columns, console=console, transient=False) as progress:
        task = progress.add_task("", total=total, completed=completed)

        def advance(result: dict[str, Any]) -> None:
            counts["success" if result.get("outcome") == "success" else "other"] += 1
            text = f"[green]{counts['success']} ok[/]" + (f" [red]{counts['other']} not[/]" if counts["other"] else "")
            progress.update(task, advance=1, description=text)

        yield advance


# --- tables ------------------------------------------------------------------------------------


def _rows(summary: dict[str, Any]) -> list[tuple[str, str, str, str, str]]:
    """(quantity, mean, p95, max, paper) rows of one summary."""
    rows = [("success rate", _rate(summary), "", "", PAPER_SUCCESS)]
    for reason, count in summary["failures_by_reason"].items():
        rows.append((f"  failed: {reason}", str(count), "", "", ""))
    for key in ERRORS:
        s = summary["truth"][key]
        rows.append((f"true {TITLES[key]} ({UNITS[key]})", _f(s["mean"]), _f(s["p95"]), _f(s["max"]),
                     f"<= {PAPER_BOUNDS[key]}"))
    for key in ERRORS:
        s = summary["measured"][key]
        rows.append((f"measured {TITLES[key]} ({UNITS[key]})", _f(s["mean"]), _f(s["p95"]), _f(s["max"]), ""))
    rows.append(("within the paper's bounds", f"{summary['within_paper_bounds']}/{summary['successes']}", "", "", ""))
    rows.append(("collisions / released uncured", f"{summary['collisions']} / {summary['released_uncured']}",
                 "", "", ""))
    c = summary["cycle_time_s"]
    rows.append(("cycle time (sim s)", _f(c["mean"], 1), _f(c["p95"], 1), _f(c["max"], 1), f"~{PAPER_TOTAL_S:.0f}"))
    for stage, s in summary["stages_s"].items():
        paper = PAPER_STAGES_S.get(stage)
        rows.append((f"  {stage}", _f(s["mean"], 1), _f(s["p95"], 1), "", f"{paper:.0f}" if paper else ""))
    w = summary["wall_time_per_trial_s"]
    rows.append(("wall time per trial (s)", _f(w["mean"], 2), _f(w["p95"], 2), _f(w["max"], 2), ""))
    return rows


def summary_table(summary: dict[str, Any], title: str) -> Table:
    table = Table("", "mean", "p95", "max", "paper", title=title, title_justify="left")
    for row in _rows(summary):
        table.add_row(*row)
    return table


def comparison_table(points: Sequence[dict[str, Any]]) -> Table:
    """One line per sweep point: the figures to compare."""
    table = Table("point", "success", "centre p95 um", "depth p95 um", "attitude p95 deg", "cycle mean s",
                  title="Sweep", title_justify="left")
    for p in points:
        table.add_row(p["label"], _rate(p), _f(p["truth_p95"]["center_um"]), _f(p["truth_p95"]["depth_um"]),
                      _f(p["truth_p95"]["attitude_deg"]), _f(p["cycle_time_s_mean"], 1))
    return table


def _heading(summary: dict[str, Any]) -> str:
    text = (f"{summary['trials']} trials, seed {summary['seed']}, {summary['engine']} engine, "
            f"{summary['workers']} workers, profile {summary.get('profile')}: "
            f"{summary['campaign_wall_s']:.1f} s wall")
    if summary.get("trials_per_wall_minute"):
        text += f" ({summary['trials_per_wall_minute']:.1f} trials per minute)"
    if summary.get("interrupted"):
        text += f"; INTERRUPTED after {summary['trials']} of {summary['trials_planned']} trials"
    return text


def print_summary(summary: dict[str, Any], console: Console | None = None) -> None:
    """The tables of a campaign: one per sweep point, then the comparison of the points."""
    console = console or Console()
    console.print(_heading(summary))
    points = summary["points"]
    for point in points:
        title = "Campaign" if len(points) == 1 else f"Point {point['point']}: {point['label']}"
        console.print(summary_table(point, title))
    if len(points) > 1:
        console.print(comparison_table(points))
    for failure in summary["failures"][:20]:
        detail = failure.get("error") or f"{failure.get('failed_leaf') or '-'}: {failure.get('reason')}"
        detail = detail.splitlines()[0] if detail else ""
        detail = detail if len(detail) <= 100 else detail[:99] + "..."
        hint = f"  [dim]cell replay {failure['log']}[/]" if failure.get("log") and Path(failure["log"]).exists() else ""
        console.print(f"[red]trial {failure['trial']}[/] (point {failure['point']}, seed {failure['seed']}) "
                      f"{failure['outcome']}: {detail}{hint}", highlight=False)
    if len(summary["failures"]) > 20:
        console.print(f"... and {len(summary['failures']) - 20} more failures (summary.json)")


def markdown(summary: dict[str, Any]) -> str:
    lines = ["# Campaign", "", _heading(summary) + ".", ""]
    if summary["sweep"]:
        lines += ["Sweep: " + "; ".join(f"`{k}` = {', '.join(map(str, v))}" for k, v in summary["sweep"].items()),
                  "(every point runs the same trial seeds).", ""]
    points = summary["points"]
    for point in points:
        if len(points) > 1:
            lines += [f"## Point {point['point']}: `{point['label']}`", ""]
        lines += ["| | mean | p95 | max | paper |", "| --- | ---: | ---: | ---: | ---: |"]
        lines += ["| " + " | ".join(cell.replace("|", "/") for cell in row) + " |" for row in _rows(point)]
        lines.append("")
    if len(points) > 1:
        lines += ["## Comparison", "", "| point | success | centre p95 um | depth p95 um | attitude p95 deg | "
                  "cycle mean s |", "| --- | ---: | ---: | ---: | ---: | ---: |"]
        for p in points:
            lines.append(f"| `{p['label']}` | {_rate(p)} | {_f(p['truth_p95']['center_um'])} | "
                         f"{_f(p['truth_p95']['depth_um'])} | {_f(p['truth_p95']['attitude_deg'])} | "
                         f"{_f(p['cycle_time_s_mean'], 1)} |")
        lines.append("")
    if summary["failures"]:
        lines += ["## Failed trials", "", "| point | trial | seed | outcome | leaf | reason | log |",
                  "| ---: | ---: | ---: | --- | --- | --- | --- |"]
        for f in summary["failures"]:
            reason = (f.get("error") or f.get("reason") or "").replace("|", "/").replace("\n", " ")
            lines.append(f"| {f['point']} | {f['trial']} | {f['seed']} | {f['outcome']} | {f.get('failed_leaf') or ''} "
                         f"| {reason} | `{f['log']}` |")
        lines.append("")
    lines += ["Errors are absolute values over the successful trials; the paper's bounds: centre 3 um, depth 2 um, "
              "attitude 0.3 deg.", "", "Plots: " + ", ".join(f"[{p}](plots/{p})" for p in PLOTS), ""]
    return "\n".join(lines)


# --- plots -------------------------------------------------------------------------------------

PLOTS = ("error_center_um.png", "error_depth_um.png", "error_attitude_deg.png", "failures_by_cause.png",
         "cycle_time.png")


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    fig.savefig(path, format="png", dpi=100, bbox_inches="tight")
    return path


def _by_point(results: Sequence[dict[str, Any]], points: Sequence[dict[str, Any]]) -> list[tuple[str, list[Any]]]:
    return [(p["label"], [r for r in results if r["point"] == p["point"]]) for p in points]


def _histogram(groups: list[tuple[str, list[float]]], *, title: str, xlabel: str, bound: float | None,
               bound_label: str) -> Figure:
    fig = Figure(figsize=(6.4, 4.0))
    ax = fig.add_subplot()
    values = [v for _, vs in groups for v in vs]
    if values:
        hi = max(values + ([bound * 1.1] if bound is not None else []))
        lo = min(0.0, min(values))
        bins = [lo + (hi - lo) * i / 30 for i in range(31)] if hi > lo else 30
        single = len(groups) == 1
        for label, vs in groups:
            if vs:
                ax.hist(vs, bins=bins, histtype="bar" if single else "step", linewidth=1.5, label=label,
                        alpha=0.8 if single else 1.0)
    else:
        ax.text(0.5, 0.5, "no successful trials", ha="center", va="center", transform=ax.transAxes)
    if bound is not None:
        ax.axvline(bound, color="red", linestyle="--", label=bound_label)
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("trials")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.legend(fontsize="small")
    return fig


def write_plots(summary: dict[str, Any], results: Sequence[dict[str, Any]], folder: Path) -> list[Path]:
    """Histograms of the three true errors (paper bounds marked), failures by cause, cycle time."""
    folder.mkdir(parents=True, exist_ok=True)
    groups = _by_point(results, summary["points"])
    paths = []
    for key in ERRORS:
        data = [(label, [abs(float(r["truth"][key])) for r in rs if r.get("outcome") == "success" and r.get("truth")])
                for label, rs in groups]
        fig = _histogram(data, title=f"True {TITLES[key]} of the successful trials", xlabel=f"|{key}|",
                         bound=PAPER_BOUNDS[key], bound_label=f"paper: {PAPER_BOUNDS[key]} {UNITS[key]}")
        paths.append(_save(fig, folder / f"error_{key}.png"))
    paths.append(_save(_failures_figure(summary, results), folder / "failures_by_cause.png"))
    cycle = [(label, [float(r["sim_time_s"]) for r in rs if r.get("outcome") == "success"]) for label, rs in groups]
    fig = _histogram(cycle, title="Simulated cycle time of the successful trials", xlabel="sim s", bound=PAPER_TOTAL_S,
                     bound_label=f"paper: ~{PAPER_TOTAL_S:.0f} s")
    paths.append(_save(fig, folder / "cycle_time.png"))
    return paths


def _failures_figure(summary: dict[str, Any], results: Sequence[dict[str, Any]]) -> Figure:
    points = summary["points"]
    groups = _by_point(results, points)
    causes = list(summary["failures_by_reason"])
    fig = Figure(figsize=(6.4, 0.5 + 0.45 * max(3, len(causes) * max(1, len(points)) ** 0.5)))
    ax = fig.add_subplot()
    if not causes:
        ax.text(0.5, 0.5, f"no failures in {summary['trials']} trials", ha="center", va="center",
                transform=ax.transAxes)
        ax.set_yticks([])
    else:
        height = 0.8 / len(groups)
        for g, (label, rs) in enumerate(groups):
            counts = [sum(failure_key(r) == cause for r in rs if r.get("outcome") != "success") for cause in causes]
            ax.barh([i + g * height for i in range(len(causes))], counts, height=height, label=label)
        ax.set_yticks([i + 0.4 - height / 2 for i in range(len(causes))], causes)
        ax.invert_yaxis()
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("trials")
        if len(groups) > 1:
            ax.legend(fontsize="small")
    ax.set_title(f"Failures by cause ({summary['trials'] - summary['successes']} of {summary['trials']} trials)")
    return fig


# --- the files ---------------------------------------------------------------------------------


class TrialLog:
    """`trials.jsonl`, one trial result per line, appended (and flushed) as each trial finishes."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file = path.open("a", encoding="utf-8")
        if self._file.tell() > 0:  # resumed: a line cut short by a kill must not swallow the next one
            with path.open("rb") as old:
                old.seek(-1, os.SEEK_END)
                if old.read(1) != b"\n":
                    self._file.write("\n")

    def __call__(self, result: dict[str, Any]) -> None:
        self._file.write(json.dumps(result, default=str) + "\n")
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def write_outputs(summary: dict[str, Any], results: Sequence[dict[str, Any]], out: Path) -> dict[str, Any]:
    """summary.json, summary.md and the plots; returns the summary with the paths of what it wrote."""
    out.mkdir(parents=True, exist_ok=True)
    plots = write_plots(summary, results, out / "plots")
    summary = {**summary, "files": {"summary_json": str(out / "summary.json"), "summary_md": str(out / "summary.md"),
                                    "trials_jsonl": str(out / "trials.jsonl"), "plots": [str(p) for p in plots]}}
    trials = out / "trials.jsonl.tmp"
    trials.write_text("".join(json.dumps(r, default=str) + "\n" for r in results), encoding="utf-8")
    os.replace(trials, out / "trials.jsonl")  # in trial order, one line per trial (a resumed run's too)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n", encoding="utf-8")
    (out / "summary.md").write_text(markdown(summary), encoding="utf-8")
    return summary


# --- the campaign folder -----------------------------------------------------------------------

CAMPAIGN_JSON = "campaign.json"
OWN_FILES = frozenset({CAMPAIGN_JSON, "summary.json", "summary.md", "trials.jsonl", "trials.jsonl.tmp"})
PLAN_KEYS = ("seed", "trials", "sweep", "profile", "faults", "config")
_TRIAL_FILE = re.compile(r"trial-\d+-seed\d+(\.[^/\\]+)?")  # a trial's log, partial, recovered or lock file
_POINT_DIR = re.compile(r"point-\d+")


def plan_record(*, seed: int, trials: int, sweeps: Sequence[tuple[str, Sequence[Any]]], faults: Sequence[str],
                profile: str | None, config: dict[str, Any]) -> dict[str, Any]:
    """What `campaign.json` records of a campaign's plan (the trial seeds derive from seed and trials)."""
    record = {"format": "microcell-campaign/1", "seed": seed, "trials": trials,
              "sweep": [[key, list(values)] for key, values in sweeps], "profile": profile, "faults": list(faults),
              "config": config}
    return dict(json.loads(json.dumps(record, default=str)))


def _own(entry: Path, top: bool = True) -> bool:
    """An entry the campaign itself writes (no symlink: --force must not follow one out of the folder)."""
    if entry.is_symlink():
        return False
    if entry.is_file():
        return _TRIAL_FILE.fullmatch(entry.name) is not None or (top and entry.name in OWN_FILES)
    if not entry.is_dir():
        return False
    if top and entry.name == "plots":
        return all(p.suffix == ".png" and p.is_file() and not p.is_symlink() for p in entry.iterdir())
    if top and _POINT_DIR.fullmatch(entry.name):
        return all(_own(p, top=False) for p in entry.iterdir())
    return False


def _shown(path: Path) -> str:
    return str(path).encode("ascii", "backslashreplace").decode("ascii") if not str(path).isprintable() else str(path)


def _check_path(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise CampaignError(f"--out {_shown(out)}: is a file, not a folder")
    existing = out.parent
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if existing.exists() and not existing.is_dir():
        raise CampaignError(f"--out {_shown(out)}: {_shown(existing)} is a file, not a folder")


def _differences(mine: Any, theirs: Any, key: str = "") -> str | None:
    """The first dotted key where two JSON values differ, with both values."""
    if isinstance(mine, dict) and isinstance(theirs, dict):
        for k in list(mine) + [k for k in theirs if k not in mine]:
            found = _differences(mine.get(k), theirs.get(k), f"{key}.{k}" if key else str(k))
            if found:
                return found
        return None
    if mine != theirs:
        return f"{key}: {json.dumps(mine)} now, {json.dumps(theirs)} in the folder's campaign"
    return None


class CampaignFolder:
    """The campaign's `--out` folder, checked and locked (`open_folder`); `done`: the trials kept from an
    earlier run of the same campaign (`--resume`)."""

    def __init__(self, out: Path, lock: IO[str] | None, done: list[dict[str, Any]]) -> None:
        self.out, self._lock, self.done = out, lock, done

    def close(self) -> None:
        if self._lock is not None:
            self._lock.close()
            self._lock = None


def _locked(path: Path, out: Path) -> IO[str]:
    handle = path.open("r+", encoding="utf-8")
    try:
        import fcntl

        fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except ImportError:  # not POSIX: no lock
        pass
    except OSError:
        handle.close()
        raise CampaignError(f"--out {_shown(out)}: another campaign is running in this folder") from None
    return handle


def open_folder(out: Path, record: dict[str, Any], specs: Sequence[TrialSpec], *, resume: bool = False,
                force: bool = False) -> CampaignFolder:
    """Check `out` for a campaign (CampaignError naming it, nothing written, if refused), then write its plan
    (`campaign.json`, locked until `close`). A non-empty folder is refused unless `resume` (the folder's
    campaign must have the same plan; its complete trials are kept) or `force` (the folder's campaign outputs
    are deleted; anything else in it is refused)."""
    if resume and force:
        raise CampaignError("--resume and --force: choose one (continue the campaign, or replace it)")
    shown = _shown(out)
    try:
        _check_path(out)
        entries = sorted(out.iterdir()) if out.is_dir() else []
        if entries and not (resume or force):
            raise CampaignError(f"--out {shown}: the folder is not empty ({len(entries)} entries, e.g. "
                                f"{entries[0].name!r}); --resume continues the campaign there, --force replaces "
                                "its outputs, or choose another folder")
        if entries and force:
            foreign = [e for e in entries if not _own(e)]
            if foreign:
                raise CampaignError(f"--out {shown}: holds {foreign[0].name!r}, which is no campaign output; "
                                    "--force deletes only a campaign's own files (move it, or choose another folder)")
            lock = _locked(out / CAMPAIGN_JSON, out) if (out / CAMPAIGN_JSON).is_file() else None
            try:
                for entry in entries:
                    if entry.is_dir():
                        shutil.rmtree(entry)
                    else:
                        entry.unlink()
            finally:
                if lock is not None:
                    lock.close()
            entries = []
        if entries:  # resume
            return _resume(out, record, specs)
        out.mkdir(parents=True, exist_ok=True)
        plan = out / CAMPAIGN_JSON
        try:
            with plan.open("x", encoding="utf-8") as handle:
                handle.write(json.dumps(record, indent=2) + "\n")
        except FileExistsError:
            raise CampaignError(f"--out {shown}: another campaign started in this folder") from None
        return CampaignFolder(out, _locked(plan, out), [])
    except OSError as error:
        raise CampaignError(f"--out {shown}: {error.strerror or error}") from None
    except ValueError as error:  # a NUL in the path
        raise CampaignError(f"--out {shown}: {error}") from None


def _resume(out: Path, record: dict[str, Any], specs: Sequence[TrialSpec]) -> CampaignFolder:
    shown = _shown(out)
    plan = out / CAMPAIGN_JSON
    if not plan.is_file():
        raise CampaignError(f"--out {shown}: --resume needs the folder's {CAMPAIGN_JSON} (the plan of the campaign "
                            "there), and it has none; use --force to replace what is there, or another folder")
    lock = _locked(plan, out)
    try:
        try:
            theirs = json.loads(plan.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as error:
            raise CampaignError(f"--out {shown}: {CAMPAIGN_JSON} is unreadable ({error}); use --force") from None
        if not isinstance(theirs, dict):
            raise CampaignError(f"--out {shown}: {CAMPAIGN_JSON} is no campaign plan; use --force")
        for key in PLAN_KEYS:
            found = _differences(record.get(key), theirs.get(key), key)
            if found:
                raise CampaignError(f"--out {shown}: --resume needs the same campaign, and {found} (give the same "
                                    "--seed, --trials, --sweep, --profile, --fault and --config, or use --force)")
        done = _complete_trials(out / "trials.jsonl", specs)
    except BaseException:
        lock.close()
        raise
    return CampaignFolder(out, lock, done)


def _complete_trials(path: Path, specs: Sequence[TrialSpec]) -> list[dict[str, Any]]:
    """The trials of `specs` with a complete result in `trials.jsonl` (the last one of each)."""
    if not path.is_file():
        return []
    wanted = {(s.point, s.trial): s for s in specs}
    done: dict[tuple[int, int], dict[str, Any]] = {}
    with path.open(encoding="utf-8", errors="replace") as lines:
        for line in lines:
            with contextlib.suppress(json.JSONDecodeError):
                result = json.loads(line)
                if not isinstance(result, dict):
                    continue
                spec = wanted.get((result.get("point"), result.get("trial")))  # type: ignore[arg-type]
                if spec is not None and result.get("seed") == spec.seed and is_complete(result):
                    done[(spec.point, spec.trial)] = result
    return [done[key] for key in sorted(done)]
