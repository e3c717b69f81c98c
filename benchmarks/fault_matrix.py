"""Run the whole fault matrix (cell/fault_matrix.py) on the simulated cell and print it as a table.

    python benchmarks/fault_matrix.py [--workers W]

Writes benchmarks/results/fault_matrix.json and benchmarks/results/fault_matrix.md (the README's table).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cell.fault_matrix import FaultCase, matrix, run_case, summarise_row, violations  # noqa: E402
from logs.reader import LogError, read_log  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"


def one(args: tuple[FaultCase, str]) -> dict:
    case, folder = args
    out = Path(folder) / f"{case.spec.replace(':', '_').replace('@', '_')}-{case.seed}.mcap"
    result = run_case(case, out)
    problems: list[str] = []
    try:
        contents = read_log(out)
        if contents.truncated or contents.last("/run/summary") is None:
            problems.append("log incomplete")
    except LogError as error:
        problems.append(f"unreadable log: {error}")
    row = summarise_row(case, result, violations(case, result, problems))
    row["wall_s"] = result.wall_time_s
    return row


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    args = parser.parse_args()
    cases = matrix()
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as folder, ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(one, [(case, folder) for case in cases]))
    elapsed = time.perf_counter() - start
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "fault_matrix.json").write_text(json.dumps({"runs": len(rows), "wall_s": elapsed, "rows": rows},
                                                          indent=1) + "\n")
    by_fault: dict[str, list[dict]] = {}
    for row in rows:
        by_fault.setdefault(row["fault"].split("@")[0], []).append(row)
    lines = ["| fault | must | runs | outcomes | ended as it must | safe state reached | collisions "
             "| released uncured by the cell | A lost by the fault |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, group in by_fault.items():
        # the reason up to its first "; " (what follows names the unsafe state, counted in its own column)
        outcomes = Counter(f"{r['outcome']}" + (f" ({r['reason'].split('; ')[0]})" if r["reason"] else "")
                           for r in group)
        text = ", ".join(f"{n}x {o}" for o, n in outcomes.most_common())
        must = "succeed" if group[0]["kind"] == "recoverable" else "stop safely"
        lines.append(f"| {name} | {must} | {len(group)} | {text} | {sum(r['ok'] for r in group)}/{len(group)} | "
                     f"{sum(bool(r.get('safe')) for r in group)}/{len(group)} | "
                     f"{sum(r['collisions'] or 0 for r in group)} | "
                     f"{sum(bool(r['released_uncured']) and not r['lost_by_fault'] for r in group)} | "
                     f"{sum(bool(r['lost_by_fault']) for r in group)} |")
    table = "\n".join(lines)
    (RESULTS / "fault_matrix.md").write_text(table + "\n")
    print(table)
    bad = [r for r in rows if not r["ok"]]
    print(f"\n{len(rows)} runs in {elapsed:.0f} s on {args.workers} workers; {len(bad)} not as they must be")
    for r in bad:
        print(f"  {r['fault']} seed {r['seed']}: {r['problems']}")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
