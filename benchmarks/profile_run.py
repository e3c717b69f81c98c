"""Where a default simulated assembly's wall time goes: cProfile of one run, grouped by package.

    python benchmarks/profile_run.py [SEED]
"""

from __future__ import annotations

import cProfile
import pstats
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cell.config import CellConfig  # noqa: E402
from cell.runner import run_assembly  # noqa: E402

# (file fragment, function): cumulative time of these entry points (they do not nest in one another)
ENTRY_POINTS = (
    ("devices/sim/cameras.py", "read_frame", "simulator: rendering frames"),
    ("perception/circles.py", "measure_circle", "perception: circles"),
    ("perception/matching.py", "match", "perception: matching"),
    ("perception/edges.py", "measure_edge_angle", "perception: edges"),
    ("perception/focus.py", "measure", "perception: focus"),
    ("logs/recorder.py", "frame", "log: frames (JPEG previews, PNG crops)"),
    ("logs/recorder.py", "write", "log: messages"),
)


def main() -> None:
    seed = int(sys.argv[1]) if len(sys.argv) > 1 else 1
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        run_assembly(CellConfig(), seed, Path(folder) / "warm.mcap")  # imports, caches
        warm = time.perf_counter() - start
        profiler = cProfile.Profile()
        profiler.enable()
        run_assembly(CellConfig(), seed, Path(folder) / "run.mcap")
        profiler.disable()
    stats = pstats.Stats(profiler)
    total = max(v[3] for v in stats.stats.values())  # type: ignore[attr-defined]
    print(f"seed {seed}: first run {warm:.2f} s wall; profiled run {total:.2f} s (cumulative, with profiling)")
    accounted = 0.0
    for fragment, function, label in ENTRY_POINTS:
        seconds = sum(v[3] for (f, _, name), v in stats.stats.items()  # type: ignore[attr-defined]
                      if fragment in f and name == function)
        accounted += seconds
        print(f"  {label:42s} {seconds:6.2f} s  {100 * seconds / total:5.1f} %")
    rest = total - accounted
    print(f"  {'the rest (tree ticks, runner, physics, JSON)':42s} {rest:6.2f} s  {100 * rest / total:5.1f} %")


if __name__ == "__main__":
    main()
