"""How the cell degrades as the simulated world gets harder: one campaign per severity K, its figures and a chart.

    python benchmarks/severity.py [--severities 0.5 1 1.5 2 2.5 3] [--trials 20] [--seed 2026] [--workers 2]
                                  [--profile paper|optimised] [--config FILE] [--out FILE.json] [--chart FILE.png]

For each severity K (every error source of the paper world times K; 1 is the paper world) runs
`cell campaign --trials N --seed S --workers W --severity K --json --out <a temporary folder>` as a user
runs it (the same N trial seeds at every K), and collects from its summary and its trials.jsonl: trials,
successes, rejected (the tree finished, the cell's final inspection refused the part), aborted by reason,
the other failures, collisions, releases before the cure, the true p95 centre error (um), |depth error| (um)
and attitude error (deg) of the successes and of every trial that reached the end (successes and rejected),
how many successes lie within the paper's 3 um, 2 um, 0.3 deg (each, and all three), and the mean simulated
cycle time of the successes (s, until A is released and the sucker lifted).

Prints a rich table, writes --out (default benchmarks/results/severity.json: the command, the source state
(git commit and uncommitted runtime files), the figures per K) and --chart (default docs/severity.png: the
success rate against K, and each p95 error against K with the paper's bound and twice the paper's accuracy,
half its bound: 1.5 um, 1.0 um, 0.15 deg). The campaigns' logs are deleted with their temporary folder.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from rich.console import Console
from rich.table import Table

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.source_state import source_state  # noqa: E402
from cell.campaign_report import progress_bar  # noqa: E402
from cell.campaign_stats import ERRORS, PAPER_BOUNDS  # noqa: E402
from devices.sim.error_budget import MAX_SEVERITY  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "severity.json"
CHART = ROOT / "docs" / "severity.png"
DEFAULT_SEVERITIES = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)
TWICE_THE_PAPER = {key: bound / 2.0 for key, bound in PAPER_BOUNDS.items()}
"""Twice the paper's accuracy: half its bounds (1.5 um, 1.0 um, 0.15 deg)."""
PAPER_SUCCESS_RATE = 57 / 60  # the paper's 57 of 60 trials
REACHED_END = ("success", "rejected")  # the tree finished the assembly (rejected: by the final inspection)
UNITS = {"center_um": "um", "depth_um": "um", "attitude_deg": "deg"}
TITLES = {"center_um": "centre error", "depth_um": "|depth error|", "attitude_deg": "attitude error"}
POLL_S = 0.5


def p95(values: Sequence[float]) -> float | None:
    """The 95th percentile of |values| (numpy's linear interpolation, as the campaign's), None if empty."""
    a = np.abs(np.asarray([v for v in values if math.isfinite(v)], dtype=float))
    return float(np.percentile(a, 95)) if a.size else None


def _truth(trial: dict[str, Any], key: str) -> float:
    value = (trial.get("truth") or {}).get(key)
    return float(value) if isinstance(value, int | float) else math.nan


def severity_figures(summary: dict[str, Any], trials: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """One severity's figures from a campaign's `--json` summary and its trial results (trials.jsonl).

    Counts are trials; p95 errors are of the true errors (um, um, deg; |depth|), None without a trial to take
    them from; `within_paper` counts the successes within each of the paper's bounds and within all three;
    `cycle_time_s_mean` is the mean simulated cycle time of the successes (s). Raises ValueError if the
    summary and the trials disagree (not the same campaign)."""
    if len(trials) != summary["trials"]:
        raise ValueError(f"Expected {summary['trials']} trial results (the summary's), got {len(trials)}")
    ok = [t for t in trials if t.get("outcome") == "success"]
    if len(ok) != summary["successes"]:
        raise ValueError(f"Expected {summary['successes']} successes (the summary's), got {len(ok)} in the trials")
    ended = [t for t in trials if t.get("outcome") in REACHED_END]
    outcomes = Counter(str(t.get("outcome")) for t in trials)
    aborted = Counter(str(t.get("reason")) for t in trials if t.get("outcome") == "aborted")
    others = Counter(f"{t.get('outcome')}: {t.get('reason')}" for t in trials
                     if t.get("outcome") not in ("success", "rejected", "aborted"))
    within = {key: sum(abs(_truth(t, key)) <= bound for t in ok) for key, bound in PAPER_BOUNDS.items()}
    return {
        "severity": summary.get("severity"),
        "trials": len(trials),
        "successes": len(ok),
        "success_rate": len(ok) / len(trials) if trials else None,
        "rejected": outcomes.get("rejected", 0),
        "aborted": outcomes.get("aborted", 0),
        "aborted_by_reason": dict(aborted.most_common()),
        "other_failures": dict(others.most_common()),
        "collisions": summary["collisions"],
        "released_uncured": summary["released_uncured"],
        "truth_p95_successes": {key: summary["truth_p95"][key] for key in ERRORS},
        "reached_end": len(ended),
        "truth_p95_reached_end": {key: p95([_truth(t, key) for t in ended]) for key in ERRORS},
        "within_paper": {**within, "all": summary["within_paper_bounds"]},
        "cycle_time_s_mean": summary["cycle_time_s_mean"],
        "campaign_wall_s": summary.get("campaign_wall_s"),
    }


# --- running the campaigns --------------------------------------------------------------------


def campaign_argv(severity: float, args: argparse.Namespace, out: Path) -> list[str]:
    """`cell campaign ... --json` for one severity (after the program's name)."""
    argv = ["campaign", "--trials", str(args.trials), "--seed", str(args.seed), "--workers", str(args.workers),
            "--severity", f"{severity:g}", "--json", "--out", str(out)]
    if args.profile:
        argv += ["--profile", args.profile]
    if args.config:
        argv += ["--config", str(args.config.resolve())]  # the campaign runs in the repository root
    return argv


def _new_results(path: Path, seen: int) -> list[dict[str, Any]]:
    """The trial results appended to trials.jsonl after the first `seen` (complete lines only)."""
    if not path.is_file():
        return []
    lines = path.read_text(encoding="utf-8").split("\n")[:-1]  # the last piece is empty or being written
    return [json.loads(line) for line in lines[seen:] if line.strip()]


def run_campaign(argv: list[str], out: Path, trials: int, label: str) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Run one campaign in a child process, a progress bar fed from its trials.jsonl; its summary and trials."""
    with tempfile.TemporaryFile("w+") as stdout, tempfile.TemporaryFile("w+") as stderr:
        proc = subprocess.Popen([sys.executable, "-m", "cell.cli", *argv], cwd=ROOT, stdout=stdout, stderr=stderr,
                                stdin=subprocess.DEVNULL, text=True)
        try:
            with progress_bar(trials, label=label) as advance:
                seen = 0
                while True:
                    running = proc.poll() is None
                    for result in _new_results(out / "trials.jsonl", seen):
                        seen += 1
                        if seen <= trials:
                            advance(result)
                    if not running:
                        break
                    time.sleep(POLL_S)
        finally:
            if proc.poll() is None:  # interrupted here: the campaign ends its trials in their safe stop
                proc.terminate()
                proc.wait()
        stdout.seek(0)
        stderr.seek(0)
        text, errors = stdout.read(), stderr.read()
    if proc.returncode != 0:
        raise SystemExit(f"cell {shlex.join(argv)} failed ({proc.returncode}): {errors.strip()[-2000:]}")
    summary: dict[str, Any] = json.loads(text)
    results = _new_results(out / "trials.jsonl", 0)
    return summary, results


# --- the table and the chart ------------------------------------------------------------------


def _num(value: float | None, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _reasons(counts: dict[str, int]) -> str:
    return "\n".join(f"{n} {reason}" for reason, n in counts.items()) or "-"


def tables(rows: Sequence[dict[str, Any]]) -> tuple[Table, Table]:
    """Two tables per severity: the outcomes (counts, cycle time), the accuracy (true p95 errors of the
    successes / of every trial reaching the end; successes within the paper's bounds)."""
    outcomes = Table(title="Outcomes as the world gets harder")
    for name in ("K", "successes", "rejected", "aborted (by reason)", "other failures", "collisions",
                 "released uncured", "cycle s (mean)"):
        reasons = name in ("aborted (by reason)", "other failures")
        outcomes.add_column(name, justify="left" if reasons else "right", overflow="fold" if reasons else "ellipsis")
    accuracy = Table(title="True errors p95: of the successes / of all that reached the end; successes within "
                     "the paper's bounds")
    for name in ("K", "centre um", "|depth| um", "attitude deg", "<= 3 um", "<= 2 um", "<= 0.3 deg", "all three"):
        accuracy.add_column(name, justify="right")
    for row in rows:
        k = f"{row['severity']:g}"
        aborted = _reasons(row["aborted_by_reason"]) if row["aborted"] else "0"
        outcomes.add_row(k, f"{row['successes']}/{row['trials']}", str(row["rejected"]), aborted,
                         _reasons(row["other_failures"]), str(row["collisions"]), str(row["released_uncured"]),
                         _num(row["cycle_time_s_mean"], 1))
        errors = [f"{_num(row['truth_p95_successes'][key], d)} / {_num(row['truth_p95_reached_end'][key], d)}"
                  for key, d in (("center_um", 2), ("depth_um", 2), ("attitude_deg", 3))]
        w = row["within_paper"]
        accuracy.add_row(k, *errors, *(f"{w[key]}/{row['successes']}" for key in (*ERRORS, "all")))
    return outcomes, accuracy


def _values(rows: Sequence[dict[str, Any]], pick: Callable[[dict[str, Any]], float | None]) -> list[float]:
    return [math.nan if (v := pick(row)) is None else float(v) for row in rows]


def _errors(rows: Sequence[dict[str, Any]], field: str, key: str) -> list[float]:
    return _values(rows, lambda row: row[field][key])


def chart(rows: Sequence[dict[str, Any]], path: Path, *, subtitle: str = "") -> Path:
    """Four panels against the severity K: the success rate (and the share within the paper's three bounds),
    then the true p95 centre, |depth| and attitude errors (of the successes, and of every trial that reached
    the end) with the paper's bound and twice the paper's accuracy (half the bound)."""
    ks = [float(row["severity"]) for row in rows]
    fig = Figure(figsize=(11.0, 7.4), dpi=90, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2)
    ax = axes[0][0]
    ax.plot(ks, _values(rows, lambda r: 100.0 * r["successes"] / r["trials"]), "o-", color="#4c72b0",
            label="successes")
    ax.plot(ks, _values(rows, lambda r: 100.0 * r["within_paper"]["all"] / r["trials"]), "s--", color="#55a868",
            label="successes within all three of the paper's bounds")
    ax.axhline(100.0 * PAPER_SUCCESS_RATE, color="black", linestyle="--", linewidth=1, label="the paper: 57/60 (95 %)")
    for k, row in zip(ks, rows, strict=True):
        ax.annotate(f"{row['successes']}/{row['trials']}", (k, 100.0 * row["successes"] / row["trials"]),
                    xytext=(0, 6), textcoords="offset points", ha="center", fontsize=8)
    ax.set_ylim(0, 108)
    ax.set_ylabel("share of the trials (%)")
    ax.set_title("Success rate", fontsize=10)
    ax.legend(fontsize=7, loc="best")
    for ax, key in zip((axes[0][1], axes[1][0], axes[1][1]), ERRORS, strict=True):
        unit = UNITS[key]
        ax.plot(ks, _errors(rows, "truth_p95_successes", key), "o-", color="#4c72b0", label="p95 of the successes")
        ax.plot(ks, _errors(rows, "truth_p95_reached_end", key), "^:", color="#dd8452",
                label="p95 of all that reached the end (with the rejected)")
        ax.axhline(PAPER_BOUNDS[key], color="black", linestyle="--", linewidth=1,
                   label=f"the paper's result ({PAPER_BOUNDS[key]:g} {unit})")
        ax.axhline(TWICE_THE_PAPER[key], color="#c44e52", linestyle="-.", linewidth=1,
                   label=f"twice the paper's accuracy ({TWICE_THE_PAPER[key]:g} {unit})")
        shown = [v for v in (*_errors(rows, "truth_p95_successes", key), *_errors(rows, "truth_p95_reached_end", key))
                 if math.isfinite(v)]
        ax.set_ylim(0, 1.5 * max([PAPER_BOUNDS[key], *shown]))  # the legend above the lines
        ax.set_ylabel(f"{TITLES[key]} p95 ({unit})")
        ax.set_title(f"True {TITLES[key]}, 95th percentile ({unit})", fontsize=10)
        ax.legend(fontsize=7, loc="upper left")
    for row_axes, bottom in zip(axes, (False, True), strict=True):
        for ax in row_axes:
            ax.set_xticks(ks, [f"{k:g}" for k in ks])
            if bottom:
                ax.set_xlabel("severity K (every error source times K; 1 = the paper world)")
            ax.grid(alpha=0.3)
            ax.margins(x=0.05)
    fig.suptitle("The cell as the simulated world gets harder" + (f"\n{subtitle}" if subtitle else ""), fontsize=11)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    return path


# --- the command line -------------------------------------------------------------------------


def _severity(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and 0.0 <= value <= MAX_SEVERITY):
        raise argparse.ArgumentTypeError(f"expected a severity in [0, {MAX_SEVERITY:g}], got {text!r}")
    return value


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--severities", type=_severity, nargs="+", default=list(DEFAULT_SEVERITIES), metavar="K",
                        help=f"severities to run, 0 to {MAX_SEVERITY:g} (default: 0.5 1 1.5 2 2.5 3)")
    parser.add_argument("--trials", type=_positive, default=20, help="trials per severity (default 20)")
    parser.add_argument("--seed", type=int, default=2026, help="campaign seed, the same at every K (default 2026)")
    parser.add_argument("--workers", type=_positive, default=2, help="campaign worker processes (default 2)")
    parser.add_argument("--profile", choices=("paper", "optimised"), help="run.profile of every trial")
    parser.add_argument("--config", type=Path, help="TOML config file for every campaign")
    parser.add_argument("--out", type=Path, default=RESULTS, help="results JSON (default %(default)s)")
    parser.add_argument("--chart", type=Path, default=CHART, help="chart PNG (default %(default)s)")
    return parser.parse_args(argv)


def rounded(value: Any, digits: int = 4) -> Any:
    """`value` with every float rounded to `digits` decimals (a small results file), NaN as None."""
    if isinstance(value, float):
        return round(value, digits) if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: rounded(v, digits) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [rounded(v, digits) for v in value]
    return value


def _shown(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    source = source_state()
    start = time.perf_counter()
    rows, world, profile = [], None, None
    with tempfile.TemporaryDirectory(prefix="severity-") as folder:
        for k in args.severities:
            out = Path(folder) / f"severity-{k:g}"
            summary, trials = run_campaign(campaign_argv(k, args, out), out, args.trials, f"severity {k:g}")
            world, profile = summary.get("world"), summary.get("profile")
            shown = shlex.join(["cell", *campaign_argv(k, args, Path("<a temporary folder>"))])
            rows.append({**severity_figures(summary, trials), "command": shown})
    command = ["python", "benchmarks/severity.py", "--severities", *(f"{k:g}" for k in args.severities),
               "--trials", str(args.trials), "--seed", str(args.seed), "--workers", str(args.workers)]
    command += ["--profile", args.profile] if args.profile else []
    command += ["--config", str(args.config)] if args.config else []
    record = {
        "command": shlex.join(command),
        "source": source, "world": world, "profile": profile, "seed": args.seed,
        "wall_time_s": round(time.perf_counter() - start, 1),
        "paper_bounds": dict(PAPER_BOUNDS), "twice_the_paper": TWICE_THE_PAPER,
        "severities": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(rounded(record), indent=1) + "\n", encoding="utf-8")
    chart(rows, args.chart, subtitle=f"{args.trials} trials per K (campaign seed {args.seed}, the same trial seeds "
          f"at every K), {world} world, {profile} profile")
    console = Console(width=None if sys.stdout.isatty() else 120)  # a file or a pipe: 120 columns, not 80
    for part in tables(rows):
        console.print(part)
    console.print(f"written {_shown(args.out)} and {_shown(args.chart)} ({args.chart.stat().st_size // 1024} KB) "
                  f"in {record['wall_time_s']} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
