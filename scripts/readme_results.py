"""Print the README's results tables from benchmarks/results/*.json (run the benchmarks first)."""

import json
from pathlib import Path

RESULTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
PAPER_STAGES = {"attitude_measure": 53, "attitude_servo": 13, "b_measure": 58, "coarse": 10, "refocus": 18,
                "fine_centre": 11, "p2_measure": 35, "fine_depth": 14}
STAGES = ["attitude_measure", "attitude_servo", "b_measure", "coarse", "refocus", "fine_centre", "approach",
          "p2_measure", "fine_depth", "cure_release", "verify"]


def main() -> None:
    opt = json.loads((RESULTS / "assembly-optimised.json").read_text())
    pap = json.loads((RESULTS / "assembly-paper.json").read_text())

    def err(run: dict, key: str) -> str:
        e = run["truth"][key]
        return f"{e['mean']:.2f} / {e['p95']:.2f} / {e['max']:.2f}"

    print("| true error (mean / p95 / max) | optimised (default) | paper profile | the paper |")
    print("| --- | --- | --- | --- |")
    for key, bound in (("center_um", "3 um"), ("depth_um", "2 um"), ("attitude_deg", "0.3 deg")):
        print(f"| {key} | {err(opt, key)} | {err(pap, key)} | {bound} |")
    print(f"| successes | {opt['successes']}/{opt['trials']} | {pap['successes']}/{pap['trials']} | 57/60 |")
    print(f"| cycle time to release, mean (p95) | {opt['cycle_time_s']['mean']:.1f} s "
          f"({opt['cycle_time_s']['p95']:.1f} s) | {pap['cycle_time_s']['mean']:.1f} s "
          f"({pap['cycle_time_s']['p95']:.1f} s) | ~276 s |")
    print(f"| with the final inspection (verify) | {opt['sim_time_s']['mean']:.1f} s | "
          f"{pap['sim_time_s']['mean']:.1f} s | - |")
    print(f"| wall time per run in the benchmark (2 workers) | {opt['wall_time_per_run_s']['mean']:.1f} s (mean) | "
          f"{pap['wall_time_per_run_s']['mean']:.1f} s (mean) | - |")
    print()
    print("| stage | optimised s | paper profile s | the paper s |")
    print("| --- | --- | --- | --- |")
    for stage in STAGES:
        cells = [f"{run['stages_s'][stage]:.1f}" if stage in run["stages_s"] else "-" for run in (opt, pap)]
        print(f"| {stage} | {cells[0]} | {cells[1]} | {PAPER_STAGES.get(stage, '-')} |")
    ratio = opt["cycle_time_s"]["mean"] / pap["cycle_time_s"]["mean"]
    print(f"\nratio of mean cycle times (optimised / paper): {ratio:.3f}")


if __name__ == "__main__":
    main()
