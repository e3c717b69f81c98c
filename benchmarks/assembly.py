"""Accuracy and simulated cycle time of the default assembly over many seeds, against the paper.

    python benchmarks/assembly.py [N_SEEDS] [--workers W] [--profile optimised|paper]

Runs seeds 1..N on the simulated cell (default config and calibration), prints success count, true and
measured errors (mean, p95, max), simulated time per stage next to the paper's, and the wall time per
run; writes benchmarks/results/assembly.json. Logs go to a temporary folder.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cell.config import CellConfig, with_overrides  # noqa: E402
from cell.runner import run_assembly  # noqa: E402
from logs.replay import PAPER_STAGES_S  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
ERRORS = ("center_um", "depth_um", "attitude_deg")


def _one(args: tuple[int, str, str]) -> dict:
    seed, folder, profile = args
    config = with_overrides(CellConfig(), {"run.profile": profile})
    result = run_assembly(config, seed, Path(folder) / f"seed{seed}.mcap")
    return result.to_json()


def _stats(values: list[float]) -> dict[str, float]:
    a = np.abs(np.asarray(values, dtype=float))
    return {"mean": float(a.mean()), "p95": float(np.percentile(a, 95)), "max": float(a.max())}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("n", type=int, nargs="?", default=30)
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--profile", choices=("optimised", "paper"), default="optimised")
    args = parser.parse_args()
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as folder, ProcessPoolExecutor(args.workers) as pool:
        runs = list(pool.map(_one, [(seed, folder, args.profile) for seed in range(1, args.n + 1)]))
    elapsed = time.perf_counter() - start
    ok = [r for r in runs if r["outcome"] == "success"]
    summary = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
        "profile": args.profile, "seeds": [1, args.n], "workers": args.workers, "successes": len(ok),
        "trials": len(runs),
        "failures": [{"seed": r["seed"], "leaf": r["failed_leaf"], "reason": r["reason"]} for r in runs
                     if r["outcome"] != "success"],
        "truth": {k: _stats([r["truth"][k] for r in ok]) for k in ERRORS},
        "measured": {k: _stats([r["measured"][k] for r in ok]) for k in ERRORS},
        "collisions": sum(r["truth"]["collisions"] for r in runs),
        "released_uncured": sum(bool(r["truth"]["released_uncured"]) for r in runs),
        "sim_time_s": _stats([r["sim_time_s"] for r in ok]),
        "cycle_time_s": _stats([r["cycle_time_s"] for r in ok if r["cycle_time_s"] is not None]),
        "stages_s": {k: float(np.mean([r["stages"].get(k, 0.0) for r in ok])) for k in ok[0]["stages"]} if ok else {},
        "wall_time_per_run_s": _stats([r["wall_time_s"] for r in runs]),
        "campaign_wall_s": elapsed,
    }
    RESULTS.mkdir(exist_ok=True)
    out = RESULTS / f"assembly-{args.profile}.json"
    out.write_text(json.dumps(summary, indent=2) + "\n")
    print(f"{summary['successes']}/{summary['trials']} successes; failures {summary['failures']}")
    print(f"{'error':14s} {'mean':>8s} {'p95':>8s} {'max':>8s}   (true; paper bound)")
    for key, bound in zip(ERRORS, (3.0, 2.0, 0.3), strict=True):
        s = summary["truth"][key]
        print(f"{key:14s} {s['mean']:8.3f} {s['p95']:8.3f} {s['max']:8.3f}   ({bound})")
    print(f"{'stage':18s} {'sim s':>7s} {'paper s':>8s}")
    for stage, seconds in summary["stages_s"].items():
        paper = PAPER_STAGES_S.get(stage)
        print(f"{stage:18s} {seconds:7.1f} {paper if paper is not None else '':>8}")
    cycle = summary["cycle_time_s"]
    print(f"cycle time (to release) mean {cycle['mean']:.1f} s, p95 {cycle['p95']:.1f} s; "
          f"total sim time mean {summary['sim_time_s']['mean']:.1f} s (paper ~276 s); "
          f"wall per run median {np.median([r['wall_time_s'] for r in runs]):.2f} s; "
          f"{elapsed:.0f} s for {len(runs)} runs on {args.workers} workers")
    print(f"written to {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
