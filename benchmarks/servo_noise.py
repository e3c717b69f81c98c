"""The noise each servo's measurement really has, next to the sigma its settle rule was derived from.

Run from the repository root:  python benchmarks/servo_noise.py [--trials 10] [--seed 2026] [--workers 2]
                                   [--profile optimised] [--config FILE]

The optimised profile's settle rules (behaviors/stages_optimised.py) are derived from a per-period noise
sigma of each servo's measurement: a period counts as settled inside 2.5 sigma, and the settled mean must lie
inside 1.5 sigma / sqrt(n_T). This benchmark measures that sigma on the simulated cell: it runs a campaign,
reads every `/controller` period from the logs, and takes the periods in which the stage was held still and
the one before was too (no step in between), so that the difference of consecutive errors is measurement noise
only: sigma = std(difference) / sqrt(2), per controller and axis, in the servo's unit.

Prints a table and writes benchmarks/results/servo_noise.json.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from behaviors import stages_optimised as opt  # noqa: E402
from benchmarks.source_state import source_state  # noqa: E402

DERIVED_SIGMA = {"depth": opt.DEPTH_SIGMA_UM, "centre": opt.CENTRE_SIGMA_UM}
PERIOD_TOLERANCE = {"depth": opt.DEPTH_PERIOD_TOLERANCE_UM, "centre": opt.CENTRE_PERIOD_TOLERANCE_UM,
                    "attitude": opt.SIDE_VIEW_TOLERANCE_DEG}
"""The per-period sigma (servo unit) each optimised settle rule was derived from (tolerance = 2.5 sigma)."""


def still_differences(periods: Iterable[Mapping[str, Any]]) -> dict[str, list[list[float]]]:
    """Per controller, the differences of consecutive errors over periods held still (no output in the
    earlier one), in the servo's unit; `periods` in log order, one run's."""
    out: dict[str, list[list[float]]] = {}
    last: dict[str, Mapping[str, Any]] = {}
    for period in periods:
        name = str(period["controller"])
        previous = last.get(name)
        last[name] = period
        if previous is None or period["period"] != previous["period"] + 1:
            continue
        # Held still between them: the earlier period commanded nothing (it was inside tolerance). The later
        # one may be outside: a burst of vibration is noise too, and leaving it out would hide the tail.
        still = previous["in_tolerance"] and not any(previous["output"])
        if still and not previous.get("mean_step", False):
            diff = [float(a) - float(b) for a, b in zip(period["error"], previous["error"], strict=True)]
            out.setdefault(name, []).append(diff)
    return out


def sigma_from_differences(diffs: list[list[float]]) -> list[float]:
    """Per axis, the noise sigma of one reading from the differences of two (std / sqrt 2)."""
    arr = np.asarray(diffs, dtype=float)
    return [float(s) for s in np.std(arr, axis=0, ddof=1) / np.sqrt(2.0)]


def p99_from_differences(diffs: list[list[float]]) -> float:
    """The 99th percentile of one period's noise, all axes (|difference| / sqrt 2): the tail a settle
    tolerance must cover when the noise is not Gaussian (bursts of vibration)."""
    arr = np.abs(np.asarray(diffs, dtype=float)) / np.sqrt(2.0)
    return float(np.percentile(arr, 99))


def _controller_periods(log: Path) -> list[dict[str, Any]]:
    from mcap.reader import make_reader

    with log.open("rb") as f:
        return [json.loads(message.data) for _, _, message in make_reader(f).iter_messages(topics=["/controller"])]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--profile", default="optimised")
    parser.add_argument("--config", default=None)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "servo_noise.json")
    args = parser.parse_args(argv)
    diffs: dict[str, list[list[float]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        command = [sys.executable, "-m", "cell.cli", "campaign", "--trials", str(args.trials), "--seed",
                   str(args.seed), "--workers", str(args.workers), "--profile", args.profile, "--out", tmp, "--json"]
        if args.config:
            command += ["--config", args.config]
        subprocess.run(command, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
        for log in sorted(Path(tmp).glob("trial-*.mcap")):
            for name, found in still_differences(_controller_periods(log)).items():
                diffs.setdefault(name, []).extend(found)
    rows = {}
    for name, found in sorted(diffs.items()):
        rows[name] = {"pairs": len(found), "sigma_per_axis": [round(s, 4) for s in sigma_from_differences(found)],
                      "p99": round(p99_from_differences(found), 4), "derived_sigma": DERIVED_SIGMA.get(name),
                      "period_tolerance": PERIOD_TOLERANCE.get(name)}
    print(f"{'controller':<10} {'pairs':>6}  {'sigma per axis':<22} {'p99':>8}  derived sigma  period tolerance")
    for name, row in rows.items():
        print(f"{name:<10} {row['pairs']:>6}  {str(row['sigma_per_axis']):<22} {row['p99']:>8}  "
              f"{row['derived_sigma']!s:<13}  {row['period_tolerance']}")
    result = {"command": "python benchmarks/servo_noise.py " + " ".join(argv or sys.argv[1:]),
              "source": source_state(), "trials": args.trials, "seed": args.seed, "profile": args.profile,
              "controllers": rows}
    args.out.write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
