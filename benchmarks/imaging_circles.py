"""The top view's circle centres with the imaging error source on against off, on the simulator's own frames.

Run from the repository root:  python benchmarks/imaging_circles.py [--n 40] [--seed 1]

Each case is a random scene of tests/perception/sim_frames.py (its poses, tilts, stains, focus, light and
vibration offset), rendered twice by devices.sim.views.TopView with the same random draws: once as the ideal
world draws it (source off) and once with the trial's imaging errors drawn by devices.sim.imaging (textured
faces, uneven light, each stain's level; the light's drift needs a clock and is a level change only, so it is
left out). perception.circles.measure_circle measures each frame as benchmarks/perception_accuracy.py does;
errors are distances (px) from the true centre. Prints one Markdown table; not a test.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from devices.clock import SimClock  # noqa: E402
from devices.sim.config import SimConfig  # noqa: E402
from devices.sim.imaging import draw_imaging  # noqa: E402
from devices.sim.render import NoiseBank  # noqa: E402
from devices.sim.views import FrameConditions, TopView  # noqa: E402
from perception.circles import EdgeModel, measure_circle  # noqa: E402
from perception.errors import PerceptionError  # noqa: E402
from tests.perception.sim_frames import CAMERA, MM_PER_PX, PARTS, STAINS, SimTopScene, random_sim_scene  # noqa: E402

CASES: dict[str, tuple[str, str, str, tuple[float, float]]] = {
    "A inner": ("A", "none", "a", (128.6, 157.1)),
    "B hole": ("B", "none", "b", (128.6, 157.1)),
    "A-in-B, A inner": ("A_in_B", "none", "a", (128.6, 157.1)),
    "A-in-B, A outer": ("A_in_B", "none", "a", (415.0, 432.0)),
    "A inner, random stains": ("A", "few", "a", (128.6, 157.1)),
    "A-in-B, A inner, stain fault": ("A_in_B", "rim", "a", (128.6, 157.1)),
}
IMAGING = SimConfig(error_sources=("imaging",))


def _render(scene: SimTopScene, seed: int, imaging_on: bool) -> tuple[np.ndarray, tuple[float, float]]:
    """The frame of `scene` and the true centre (px) of the part's circle; the same draws either way."""
    rng = np.random.default_rng(seed)
    imaging = draw_imaging(IMAGING, np.random.default_rng(10_000 + seed), scene.stains) if imaging_on else None
    view = TopView(CAMERA, PARTS, STAINS, NoiseBank(np.random.default_rng(rng.integers(2**32)), CAMERA.shape),
                   imaging, SimClock())
    cond = FrameConditions(light=float(rng.uniform(0.97, 1.03)), offset_px=tuple(rng.normal(0.0, 0.1, 2)))
    image = view.render((0.0, 0.0, scene.focus_z_mm), scene.a, scene.b, scene.stains, cond, rng)
    rows, cols = CAMERA.shape
    uc, vc = (cols - 1) / 2.0 + cond.offset_px[0], (rows - 1) / 2.0 + cond.offset_px[1]
    p = scene.a.origin_mm + PARTS.a_thickness_mm * scene.a.normal if scene.a is not None else scene.b.origin_mm
    return image, (float(uc + p[0] / MM_PER_PX), float(vc + p[1] / MM_PER_PX))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n", type=int, default=40)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    print("| circle | n | imaging | mean px | p95 px | max px | failures |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name, (kind, stains, _part, radius_range) in CASES.items():
        rng = np.random.default_rng(args.seed)
        scenes = [random_sim_scene(rng, kind, stains) for _ in range(args.n)]
        em: EdgeModel = "occluding" if kind == "A_in_B" else "auto"
        for on in (False, True):
            errors, failures = [], 0
            for i, scene in enumerate(scenes):
                image, truth = _render(scene, args.seed * 1000 + i, on)
                try:
                    fit = measure_circle(image, radius_range, edge_model=em)
                except PerceptionError:
                    failures += 1
                    continue
                errors.append(math.dist(fit.center_px, truth))
            e = np.asarray(errors)
            stats = (f"{e.mean():.3f} | {np.percentile(e, 95):.3f} | {e.max():.3f}" if e.size else "- | - | -")
            print(f"| {name} | {args.n} | {'on' if on else 'off'} | {stats} | {failures} |", flush=True)


if __name__ == "__main__":
    main()
