"""The error budget of the paper world: `cell budget --json`, its results file and its bar chart.

    python benchmarks/error_budget.py [--trials N] [--seed S] [--workers W] [--severity K]

Runs `cell budget --json` (each error source alone on the paper world, all together, the ideal world as
the reference, the sensors against truth), writes benchmarks/results/error_budget.json (the budget, the
git commit it ran on and the runtime files that differed from it) and docs/error_budget.png (the p95 true
centre, depth and attitude errors per row against the paper's results, the successes on each bar), and
prints the README's Markdown tables.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.source_state import source_state  # noqa: E402
from cell.budget_report import budget_rows, markdown  # noqa: E402
from cell.campaign_stats import PAPER_BOUNDS  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "error_budget.json"
CHART = ROOT / "docs" / "error_budget.png"
PANELS = (("center_um_p95", "centre error p95 (um)", "center_um"),
          ("depth_um_p95", "|depth error| p95 (um)", "depth_um"),
          ("attitude_deg_p95", "attitude error p95 (deg)", "attitude_deg"))


def run_budget(trials: int, seed: int, workers: int | None, severity: float | None) -> dict[str, Any]:
    """`cell budget --json` in a child process (as a user runs it)."""
    argv = [sys.executable, "-m", "cell.cli", "budget", "--json", "--trials", str(trials), "--seed", str(seed)]
    if workers is not None:
        argv += ["--workers", str(workers)]
    if severity is not None:
        argv += ["--severity", str(severity)]
    done = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"cell budget failed ({done.returncode}): {done.stderr.strip()}")
    summary: dict[str, Any] = json.loads(done.stdout)
    return summary


def chart(summary: dict[str, Any], path: Path) -> Path:
    """Three bar panels (centre, depth, attitude p95 per row), the paper's result as a dashed line."""
    rows = list(budget_rows(summary))
    labels = [label.replace(" (reference)", "") for label, _ in rows]
    fig = Figure(figsize=(11.0, 3.6), dpi=90, layout="constrained")
    FigureCanvasAgg(fig)
    colours = ["#888888", *["#4c72b0"] * (len(rows) - 2), "#c44e52"]
    for i, (key, title, bound_key) in enumerate(PANELS):
        ax = fig.add_subplot(1, len(PANELS), i + 1)
        values = [row[key] if row[key] is not None else 0.0 for _, row in rows]
        bars = ax.bar(range(len(rows)), values, color=colours)
        ax.axhline(PAPER_BOUNDS[bound_key], color="black", linestyle="--", linewidth=1, label="paper's result")
        for bar, (_, row) in zip(bars, rows, strict=True):
            text = f"{row['successes']}/{row['trials']}" + ("" if row[key] is not None else "\nno success")
            ax.annotate(text, (bar.get_x() + bar.get_width() / 2, bar.get_height()), ha="center", va="bottom",
                        fontsize=7, xytext=(0, 2), textcoords="offset points")
        ax.set_xticks(range(len(rows)), labels, rotation=45, ha="right", fontsize=8)
        ax.set_title(title, fontsize=10)
        ax.margins(y=0.2)
        if i == 0:
            ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(f"Error budget of the paper world: each source alone, all together (severity "
                 f"{summary['severity']:g}, {summary['trials']} trials per row, successes on the bars)", fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    return path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--workers", type=int)
    parser.add_argument("--severity", type=float)
    args = parser.parse_args()
    start = time.perf_counter()
    summary = run_budget(args.trials, args.seed, args.workers, args.severity)
    record = {"command": f"cell budget --json --trials {args.trials} --seed {args.seed}"
              + (f" --workers {args.workers}" if args.workers else "")
              + (f" --severity {args.severity:g}" if args.severity is not None else ""),
              "source": source_state(), "wall_time_s": round(time.perf_counter() - start, 1), "budget": summary}
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    chart(summary, CHART)
    sys.stdout.write(markdown(summary))
    sys.stdout.write(f"\nwritten {RESULTS.relative_to(ROOT)} and {CHART.relative_to(ROOT)} "
                     f"({CHART.stat().st_size // 1024} KB) in {record['wall_time_s']} s\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
