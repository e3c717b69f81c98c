"""Render-time benchmark of the simulated cameras: `python -m devices.sim.bench_render [--frames N]`.

Prints the median and 90th-percentile wall time (ms) per 1280 x 1024 frame, read through the camera as
a leaf would, for the scenes that matter: the top view at the start (A in view, B's edge in the corner),
the top view with A aligned over B (both rings and B's discs in view), and a side view.
Not a test: speed is measured by benchmarks, never by timed tests.
"""

from __future__ import annotations

import argparse
import statistics
import time

from devices.clock import SimClock
from devices.sim.cameras import SimCamera
from devices.sim.cell import SimCell
from devices.sim.config import SimConfig


def _time_frames(camera: SimCamera, clock: SimClock, frames: int) -> list[float]:
    out = []
    for _ in range(frames):
        camera.trigger()
        clock.advance(0.05)
        start = time.perf_counter()
        camera.read_frame()
        out.append((time.perf_counter() - start) * 1000.0)
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=100)
    args = parser.parse_args(argv)
    clock = SimClock()
    cell = SimCell(SimConfig(), 1, clock, faults=["stain"])
    scenes = {"top view, start": _time_frames(cell.c1, clock, args.frames)}
    # A over B, 10 um gap, C1 looking at both (a truth-driven placement, as the assembly ends).
    state = cell.truth_state()
    cell.w4.move_to({"x": cell.w4.target()["x"] - (state["a_center_x_mm"] - state["b_center_x_mm"]),
                     "y": cell.w4.target()["y"] - (state["a_center_y_mm"] - state["b_center_y_mm"])})
    clock.advance(10.0)
    cell.w4.move_to({"z": cell.w4.target()["z"] - (state["a_center_z_mm"] - state["b_center_z_mm"]) + 0.3})
    cell.w1.move_to({"x": state["b_center_x_mm"], "y": state["b_center_y_mm"], "z": 0.07})
    clock.advance(10.0)
    scenes["top view, A over B"] = _time_frames(cell.c1, clock, args.frames)
    scenes["front view"] = _time_frames(cell.c2, clock, args.frames)
    for name, times in scenes.items():
        times.sort()
        p90 = times[int(0.9 * (len(times) - 1))]
        print(f"{name:22s} median {statistics.median(times):6.2f} ms   p90 {p90:6.2f} ms")


if __name__ == "__main__":
    main()
