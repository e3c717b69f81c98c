"""Campaign throughput: the same trials on the local pool and on Dask, with 1 and 2 workers.

    python benchmarks/campaign_speed.py [N_TRIALS] [--seed S] [--rounds R]

Runs one campaign of N trials (default 8, seed 1, default config) per engine and worker count, R rounds
of all of them interleaved (default 2; ratios are taken within a round, their median reported), the way
`cell campaign` runs it (pool or LocalCluster start-up included), and reports trials per wall minute, the
speed-up from 1 to 2 workers, the wall time per simulated assembly (inside the trial, and campaign wall x
workers / trials), the CPU time per assembly and the share of the workers' cores the trials got. Dask runs
only if dask.distributed is installed. Checks that every engine produced the same trials (same ticks, sim
time and truth). Writes benchmarks/results/campaign_speed.json. The load average before and after is
recorded: on a shared machine the figures move with the other work.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cell.campaign import run_campaign  # noqa: E402
from cell.campaign_plan import plan_campaign  # noqa: E402
from cell.config import CellConfig  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "campaign_speed.json"


def _fingerprint(results: list[dict[str, Any]]) -> list[tuple[Any, ...]]:
    return [(r["seed"], r["outcome"], r["ticks"], r["sim_time_s"], json.dumps(r["truth"], sort_keys=True))
            for r in results]


def _one(engine: str, workers: int, trials: int, seed: int) -> tuple[dict[str, Any], list[tuple[Any, ...]]]:
    with tempfile.TemporaryDirectory() as folder:
        specs = plan_campaign(CellConfig(), seed, trials, Path(folder))
        run = run_campaign(specs, engine=engine, workers=workers)
    walls = [r["wall_time_s"] for r in run.results]
    cpus = [r.get("cpu_time_s", 0.0) for r in run.results]
    row = {
        "engine": engine, "workers": workers, "trials": len(run.results),
        "successes": sum(r["outcome"] == "success" for r in run.results),
        "campaign_wall_s": round(run.wall_time_s, 2),
        "trials_per_wall_minute": round(60.0 * len(run.results) / run.wall_time_s, 2),
        "wall_per_assembly_in_trial_s": {"mean": round(float(np.mean(walls)), 3),
                                         "max": round(float(np.max(walls)), 3)},
        "wall_per_assembly_campaign_s": round(run.wall_time_s * workers / len(run.results), 3),
        "cpu_per_assembly_s": round(float(np.mean(cpus)), 3),
        # the share of the workers' cores the trials got (1.0 on an idle machine; less when others load it)
        "cpu_share_of_workers": round(float(np.sum(cpus)) / (run.wall_time_s * workers), 2),
        "sim_time_per_assembly_s": round(float(np.mean([r["sim_time_s"] for r in run.results])), 1),
    }
    print(f"{engine:5s} {workers} workers: {row['campaign_wall_s']:6.1f} s wall, "
          f"{row['trials_per_wall_minute']:5.1f} trials/min, in-trial wall per assembly "
          f"{row['wall_per_assembly_in_trial_s']['mean']:.2f} s (cpu {row['cpu_per_assembly_s']:.2f} s), "
          f"cpu share {row['cpu_share_of_workers']:.2f}", flush=True)
    return row, _fingerprint(run.results)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("n", type=int, nargs="?", default=8)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--rounds", type=int, default=2,
                        help="rounds of (every engine x 1 and 2 workers), interleaved: this machine's speed drifts "
                             "between runs, so ratios are taken within a round and their median reported")
    args = parser.parse_args()
    engines = ["local"] + (["dask"] if importlib.util.find_spec("distributed") else [])
    load_before = os.getloadavg()
    rows, prints = [], []
    for round_index in range(args.rounds):
        for engine in engines:
            for workers in (1, 2):
                row, fingerprint = _one(engine, workers, args.n, args.seed)
                rows.append({"round": round_index, **row})
                prints.append(fingerprint)
    load_after = os.getloadavg()

    def of(round_index: int, engine: str, workers: int) -> dict[str, Any]:
        return next(r for r in rows if (r["round"], r["engine"], r["workers"]) == (round_index, engine, workers))

    rounds = range(args.rounds)
    speedup = {engine: round(statistics.median(of(k, engine, 2)["trials_per_wall_minute"]
                                                / of(k, engine, 1)["trials_per_wall_minute"] for k in rounds), 2)
               for engine in engines}
    cpu_vs_local = {engine: round(statistics.median(of(k, engine, 1)["cpu_per_assembly_s"]
                                                     / of(k, "local", 1)["cpu_per_assembly_s"] for k in rounds), 2)
                    for engine in engines}
    summary = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
        "load_average_1_5_15_min": {"before": [round(x, 2) for x in load_before],
                                    "after": [round(x, 2) for x in load_after]},
        "trials": args.n, "seed": args.seed, "engines": engines,
        "dask_installed": "dask" in engines,
        "runs": rows,
        "rounds": args.rounds,
        "speedup_1_to_2_workers": speedup,
        "cpu_per_assembly_vs_local_1_worker": cpu_vs_local,
        "identical_results_across_runs": all(p == prints[0] for p in prints),
        "note": "campaign wall includes starting the pool / LocalCluster; in-trial wall is run_assembly alone",
    }
    RESULTS.parent.mkdir(exist_ok=True)
    RESULTS.write_text(json.dumps(summary, indent=2) + "\n")
    print(f"speed-up 1 -> 2 workers (median over {args.rounds} rounds): {speedup}; cpu per assembly against the "
          f"local pool's: {cpu_vs_local}; identical results: {summary['identical_results_across_runs']}")
    print(f"load average before {summary['load_average_1_5_15_min']['before']}, "
          f"after {summary['load_average_1_5_15_min']['after']} ({os.cpu_count()} cores)")
    print(f"written to {RESULTS}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
