"""Accuracy and cost of measuring A's thickness in the side views (behaviors.thickness) on the simulated cell.

Run from the repository root:  python benchmarks/thickness_accuracy.py [--n 40] [--world paper|ideal|both]

Each seed puts A where the optimised profile's coarse alignment leaves it (tests/perception/hover_scene.py:
0.25 mm above B's top, +-0.2 mm off B's centre per axis), runs the subtree `measure_a_thickness` (W2 and W3
refocus the front and side views on A, four exposures of each averaged, the band measured in both views and
combined) and compares `a/thickness_mm` with A's thickness as made. Prints a Markdown table and writes it with
the per-seed details to benchmarks/results/thickness_accuracy.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import py_trees
from py_trees.common import Status

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from behaviors.testing import make_context, tick_until_done, write_blackboard  # noqa: E402
from behaviors.thickness import THICKNESS_FRAMES, measure_a_thickness  # noqa: E402
from cell.calibration_store import load_calibration  # noqa: E402
from cell.preparation import preparation_of  # noqa: E402
from tests.perception.hover_scene import hover_scene  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "thickness_accuracy.json"


def one(seed: int, world: str) -> dict[str, Any]:
    """One seed: the measurement's outcome, error (um), standard error (um), sim time (s), wall time (s)."""
    py_trees.blackboard.Blackboard.clear()
    scene = hover_scene(seed, world)  # type: ignore[arg-type]
    ctx = make_context(clock=scene.clock, devices=scene.cell.devices, calibration=load_calibration(None),
                       preparation=preparation_of(scene.cell))
    write_blackboard({"b/center_mm": scene.b_centre_xy_mm})
    started = time.perf_counter()
    result = tick_until_done(measure_a_thickness(ctx.process), ctx)
    wall_s = time.perf_counter() - started
    row: dict[str, Any] = {"seed": seed, "true_um": scene.a_thickness_um, "sim_s": result.elapsed_s,
                           "wall_s": wall_s, "ok": result.status == Status.SUCCESS}
    slab = [p for topic, p in result.events if topic == "/perception" and p["kind"] == "slab"]
    if row["ok"]:
        measured = py_trees.blackboard.Blackboard.storage["/a/thickness_mm"] * 1000.0
        row.update(error_um=measured - scene.a_thickness_um, sigma_um=slab[-1]["quality"]["sigma_um"],
                   views={camera: {"error_um": v["thickness_um"] - scene.a_thickness_um,
                                   "sigma_um": v["thickness_sigma_um"], "tilt_rad": v["tilt_rad"], "ends": v["ends"]}
                          for camera, v in slab[-1]["result"]["views"].items()})
    else:
        row["reason"] = ctx.failures[-1].reason if ctx.failures else "?"  # type: ignore[attr-defined]
    return row


def summary(world: str, rows: list[dict[str, Any]]) -> dict[str, Any]:
    errors = np.array([abs(r["error_um"]) for r in rows if r["ok"]])
    return {"world": world, "n": len(rows), "measured": int(errors.size),
            "mean_um": float(np.mean([r["error_um"] for r in rows if r["ok"]])) if errors.size else None,
            "p95_abs_um": float(np.percentile(errors, 95)) if errors.size else None,
            "max_abs_um": float(errors.max()) if errors.size else None,
            "sim_s_median": float(np.median([r["sim_s"] for r in rows])),
            "exposures_per_view": THICKNESS_FRAMES}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=40, help="seeds per world (from 0)")
    parser.add_argument("--world", choices=("paper", "ideal", "both"), default="paper")
    args = parser.parse_args()
    worlds = ("paper", "ideal") if args.world == "both" else (args.world,)
    out: dict[str, Any] = {"summaries": [], "rows": {}}
    print("| world | seeds | measured | mean error um | p95 abs error um | max abs error um | sim time s | "
          "exposures per view |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for world in worlds:
        rows = [one(seed, world) for seed in range(args.n)]
        s = summary(world, rows)
        out["summaries"].append(s)
        out["rows"][world] = rows
        print(f"| {world} | {s['n']} | {s['measured']} | {s['mean_um']:+.3f} | {s['p95_abs_um']:.3f} | "
              f"{s['max_abs_um']:.3f} | {s['sim_s_median']:.1f} | {s['exposures_per_view']} |")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
