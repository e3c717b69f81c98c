"""Accuracy and speed of `perception` against images with known truth, and the targets they must meet.

Run from the repository root:  python benchmarks/perception_accuracy.py [--quick] [--n 40] [--seed 1]

Images: tests/perception/synth.py renders the top view (C1) and the front/side views (C2, C3) as the
simulated cell does (levels, sizes, blur, noise 5 grey levels = 2 % of full scale, light changes,
stains) with exact Gaussian edges; tests/perception/sim_frames.py renders top views with the simulator's
own renderer (devices.sim.views: smoothstep edges, vignetting, its noise, tilted parts). Rows named
"optics: ..." are on a second image model written apart from both (devices.sim.optics: a wave-optics
defocus PSF per face, faces composited in occlusion order on a 4x supersampled grid, pixel integration,
shot and read noise, 8-bit), so that perception is not only tested against the renderers it was tuned on.
Each row is many seeded images; errors are against the truth the images were drawn from.

Prints one summary table (measurement, n, mean, p95, max, time per call, target, met) in Markdown, to
paste into the README (match rows: n cases, the statistics over the accepted ones, ok rates in the
JSON), and writes it with the per-case details to benchmarks/results/perception_accuracy.json.
Times are wall-clock medians on this machine (its load average is in the JSON's meta).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from devices.sim import optics  # noqa: E402
from perception.attitude import normal_from_points, view_attitudes_deg  # noqa: E402
from perception.calibration import calibrate_telecentric, project_telecentric  # noqa: E402
from perception.circles import measure_circle  # noqa: E402
from perception.edges import measure_edge_angle  # noqa: E402
from perception.errors import PerceptionError  # noqa: E402
from perception.focus import FOCUS_METHODS, measure, peak  # noqa: E402
from perception.matching import match, ring_template  # noqa: E402
from tests.perception.sim_frames import random_sim_scene, render_sim  # noqa: E402
from tests.perception.synth import (  # noqa: E402
    A_INNER_PX,
    TopScene,
    random_disturbance,
    random_side_scene,
    random_top_scene,
    render_side,
    render_top,
    use_edge_model,
)


@dataclass
class Row:
    """One line of the summary: a measurement's error statistics, its time per call and its target."""

    measurement: str
    unit: str
    values: list[float]
    times_s: list[float] = field(default_factory=list)
    target: str = ""
    met: bool | None = None
    detail: dict[str, Any] = field(default_factory=dict)
    n_cases: int | None = None  # cases run, when not every case gives a value (refused matches)

    @property
    def n(self) -> int:
        return self.n_cases if self.n_cases is not None else len(self.values)

    def stats(self) -> dict[str, float]:
        v = np.asarray(self.values, dtype=float)
        if v.size == 0:
            return {"mean": math.nan, "p95": math.nan, "max": math.nan}
        return {"mean": float(v.mean()), "p95": float(np.percentile(v, 95)), "max": float(v.max())}

    def time_ms(self) -> float:
        return 1000.0 * float(np.median(self.times_s)) if self.times_s else math.nan


def _timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def _p95(values: Sequence[float]) -> float:
    return float(np.percentile(values, 95)) if len(values) else math.nan


# --- circles -------------------------------------------------------------------------------------------

# name: (source, scene kind, stains, part whose centre is the truth, radius range px). Polarity "any", as
# the tree calls it.
CIRCLE_CASES: dict[str, tuple[str, str, str, str, tuple[float, float]]] = {
    "A inner": ("synth", "A", "none", "a", (128.6, 157.1)),
    "A outer": ("synth", "A", "none", "a", (410.0, 445.0)),
    "B hole": ("synth", "B", "none", "b", (128.6, 157.1)),
    "B counterbore": ("synth", "B", "none", "b", (420.0, 450.0)),
    "A-in-B, A inner": ("synth", "A_in_B", "none", "a", (128.6, 157.1)),
    "A-in-B, A outer": ("synth", "A_in_B", "none", "a", (415.0, 432.0)),
    "sim: A inner": ("sim", "A", "none", "a", (128.6, 157.1)),
    "sim: B hole": ("sim", "B", "none", "b", (128.6, 157.1)),
    "sim: A-in-B, A inner": ("sim", "A_in_B", "none", "a", (128.6, 157.1)),
    "sim: A-in-B, A outer": ("sim", "A_in_B", "none", "a", (415.0, 432.0)),
    # Stained: random small stains, the stain fault (3-6 blobs of 60-150 um on A's inner rim, ~15-20 %
    # of the rim) and big stains on up to 20 % of the rim.
    "A inner, random stains": ("synth", "A", "few", "a", (128.6, 157.1)),
    "A inner, stain fault": ("synth", "A", "rim", "a", (128.6, 157.1)),
    "A inner, stains on <= 20 % of the rim": ("synth", "A", "edge", "a", (128.6, 157.1)),
    "A-in-B, A inner, stain fault": ("synth", "A_in_B", "rim", "a", (128.6, 157.1)),
    "A-in-B, A inner, stains on <= 20 % of the rim": ("synth", "A_in_B", "edge", "a", (128.6, 157.1)),
    "sim: A-in-B, A inner, stain fault": ("sim", "A_in_B", "rim", "a", (128.6, 157.1)),
}


def _top_image(rng: np.random.Generator, source: str, kind: str, stains: str, part: str) -> tuple[np.ndarray, Any]:
    if source == "sim":
        frame = render_sim(random_sim_scene(rng, kind, stains), rng)
        return frame.image, frame.a_center_px if part == "a" else frame.b_center_px
    scene = random_top_scene(rng, kind, stains)
    return render_top(scene, rng), scene.a_center_px if part == "a" else scene.b_center_px


def _edge_model(kind: str) -> str:
    """As the tree measures: "occluding" where A is over B (its rims may run all but coaxial with B's)."""
    return "occluding" if kind == "A_in_B" else "auto"


def bench_circles(rng: np.random.Generator, n: int) -> list[Row]:
    rows = []
    for name, (source, kind, stains, part, radius_range) in CIRCLE_CASES.items():
        row = Row(f"circle centre: {name}", "px", [])
        row.target, limit = ("p95 <= 0.3 px", 0.3) if stains != "none" else ("p95 <= 0.1 px", 0.1)
        failures, models = 0, {"edge_peaks": 0, "occluding_edge": 0}
        em = _edge_model(kind)
        for _ in range(n):
            image, truth = _top_image(rng, source, kind, stains, part)
            try:
                fit, dt = _timed(lambda image=image, rr=radius_range, em=em: measure_circle(image, rr, edge_model=em))
            except PerceptionError:
                failures += 1
                continue
            row.values.append(math.dist(fit.center_px, truth))
            row.times_s.append(dt)
            models[fit.model] += 1
        row.met = failures == 0 and row.stats()["p95"] <= limit
        row.detail = {"failures": failures, "models": models}
        rows.append(row)
    return rows


def bench_circle_timing(rng: np.random.Generator, repeats: int) -> list[Row]:
    """measure_circle on full 1280 x 1024 frames, the same frame repeatedly (after a warm-up)."""
    images = {
        "A inner, random stains": (render_top(random_top_scene(rng, "A", "few"), rng), (128.6, 157.1)),
        "B counterbore": (render_top(random_top_scene(rng, "B"), rng), (420.0, 450.0)),
        "A-in-B, A inner": (render_top(random_top_scene(rng, "A_in_B"), rng), (128.6, 157.1)),
        "A-in-B, A outer": (render_top(random_top_scene(rng, "A_in_B"), rng), (415.0, 432.0)),
    }
    rows = []
    for name, (image, radius_range) in images.items():
        em = _edge_model("A_in_B" if name.startswith("A-in-B") else "A")
        measure_circle(image, radius_range, edge_model=em)  # warm-up
        times = [_timed(lambda image=image, rr=radius_range, em=em: measure_circle(image, rr, edge_model=em))[1]
                 for _ in range(repeats)]
        row = Row(f"circle time, full frame: {name}", "ms", [1000.0 * t for t in times], times, "median <= 20 ms")
        row.met = row.time_ms() <= 20.0
        # The fastest run is what the code costs on an idle core; the median includes the machine's load.
        row.detail = {"min_ms": 1000.0 * min(times), "load_average_1min": os.getloadavg()[0]}
        rows.append(row)
    return rows


# --- edges ---------------------------------------------------------------------------------------------


def bench_edges(rng: np.random.Generator, n: int) -> list[Row]:
    rows = []
    for model in ("gaussian", "smoothstep"):
        use_edge_model(model)
        row = Row(f"edge angle, +-3 deg silhouette ({model} edge)", "deg", [], target="(no target)")
        offsets = []
        for _ in range(n):
            scene = random_side_scene(rng)
            image = render_side(scene, rng)
            fit, dt = _timed(lambda image=image: measure_edge_angle(image))
            row.values.append(abs(fit.angle_deg - scene.angle_deg))
            row.times_s.append(dt)
            offsets.append(abs(fit.offset_px - scene.v_at_center_px))
        row.detail = {"offset_err_p95_px": _p95(offsets)}
        rows.append(row)
    use_edge_model("gaussian")
    return rows


# --- focus ---------------------------------------------------------------------------------------------

SWEEP_UM = np.arange(-60.0, 60.1, 10.0)  # a 10 um sweep over +-60 um around the guess


def _sim_blur_px(dz_um: float) -> float:
    """devices.sim.views.defocus_sigma_px with the simulator's defaults."""
    a = abs(dz_um)
    return 0.5 + (a / 20.0) ** 2 if a <= 20.0 else 1.5 + 0.08 * (a - 20.0)


def _sweep_frames(rng: np.random.Generator, scene_kind: str, true_um: float) -> list[np.ndarray]:
    """The frames of one sweep, every second pixel as the tree scores them (640 x 512)."""
    frames = []
    centre = (640.0 + rng.uniform(-60, 60), 512.0 + rng.uniform(-60, 60))
    sim_scene = random_sim_scene(rng, scene_kind[4:]) if scene_kind.startswith("sim") else None
    for z in SWEEP_UM:
        if sim_scene is not None:
            image = render_sim(sim_scene, rng, dz_um=float(z - true_um)).image
        else:
            d = random_disturbance(rng)
            blur = _sim_blur_px(z - true_um)
            a, b = (centre, None) if scene_kind == "A" else (None, centre)
            scene = TopScene(a, b, blur_a_px=blur, blur_b_px=blur, light_gain=d.light_gain, illumination=d.illumination)
            image = render_top(scene, rng)
        frames.append(np.ascontiguousarray(image[::2, ::2]))
    return frames



def _sweep_errors(frames: Sequence[np.ndarray], true_um: float, times: dict[str, list[float]]) -> dict[str, float]:
    """Each focus method's |peak - truth| (um) on one sweep of frames at SWEEP_UM; times per frame appended."""
    out = {}
    for m in FOCUS_METHODS:
        scores = []
        for f in frames:
            s, dt = _timed(lambda f=f, m=m: measure(f, m))
            scores.append(s)
            times[m].append(dt)
        out[m] = abs(peak(SWEEP_UM, np.array(scores)).z_mm - true_um)
    return out

def bench_focus(rng: np.random.Generator, n: int) -> list[Row]:
    """Peak of a 10 um sweep vs the true focal plane (uniform within a step of the grid), per method,
    over A alone and B alone (synthetic and simulator frames)."""
    errors: dict[str, list[float]] = {m: [] for m in FOCUS_METHODS}
    times: dict[str, list[float]] = {m: [] for m in FOCUS_METHODS}
    per_scene: dict[str, dict[str, float]] = {m: {} for m in FOCUS_METHODS}
    for scene_kind in ("A", "B", "sim A", "sim B"):
        scene_err: dict[str, list[float]] = {m: [] for m in FOCUS_METHODS}
        for _ in range(n):
            true_um = float(rng.uniform(-5.0, 5.0))
            frames = _sweep_frames(rng, scene_kind, true_um)
            for m, error in _sweep_errors(frames, true_um, times).items():
                scene_err[m].append(error)
        for m in FOCUS_METHODS:
            errors[m] += scene_err[m]
            per_scene[m][scene_kind] = max(scene_err[m])
    rows = []
    for m in FOCUS_METHODS:
        row = Row(f"focus peak, 10 um sweep: {m}", "um", errors[m], times[m], "max <= 2 um; a few ms/frame")
        row.met = row.stats()["max"] <= 2.0
        row.detail = {"max_um_by_scene": per_scene[m], "frame": "640x512 (every second pixel of 1280x1024)"}
        rows.append(row)
    return rows


# --- matching ------------------------------------------------------------------------------------------

TEMPLATE_SIZE = int(2 * (A_INNER_PX + 45)) | 1  # as behaviors.measure.MatchACentre builds it
TEMPLATE = ring_template(A_INNER_PX, A_INNER_PX + 60, TEMPLATE_SIZE)
SEARCH_HALF_PX = (TEMPLATE_SIZE - 1) / 2 + 60


def _search_roi(around: tuple[float, float], rng: np.random.Generator) -> tuple[int, int, int, int]:
    # As the tree: +-60 px around B's centre as measured (here: the truth +-20 px).
    cu, cv = around[0] + rng.uniform(-20, 20), around[1] + rng.uniform(-20, 20)
    h = SEARCH_HALF_PX
    return (int(cu - h), int(cv - h), int(cu + h) + 1, int(cv + h) + 1)


def _match_case(rng: np.random.Generator, source: str, kind: str, stains: str) -> tuple[Any, float, float]:
    """(Match, error px, seconds) of one seeded case; only the search region is rendered for synth."""
    if source == "sim":
        frame = render_sim(random_sim_scene(rng, kind, stains), rng)
        assert frame.a_center_px is not None
        around = frame.b_center_px or frame.a_center_px
        roi = _search_roi(around, rng)
        found, dt = _timed(lambda: match(frame.image, TEMPLATE, roi=roi, edge_model=_edge_model(kind)))
        return found, math.dist(found.center_px, frame.a_center_px), dt
    scene = random_top_scene(rng, kind, stains)
    assert scene.a_center_px is not None
    around = scene.b_center_px or scene.a_center_px
    roi = _search_roi(around, rng)
    window = render_top(scene, rng, roi=roi)
    found, dt = _timed(lambda: match(window, TEMPLATE, edge_model=_edge_model(kind)))
    truth = (scene.a_center_px[0] - roi[0], scene.a_center_px[1] - roi[1])
    return found, math.dist(found.center_px, truth), dt


MATCH_CASES: dict[str, tuple[str, str, str]] = {
    "A alone, clean": ("synth", "A", "none"),
    "A over B, clean": ("synth", "A_in_B", "none"),
    "sim: A alone, clean": ("sim", "A", "none"),
    "sim: A over B, clean": ("sim", "A_in_B", "none"),
    "A over B, stains >= 60 um from the rims": ("synth", "A_in_B", "far"),
    "A alone, random small stains": ("synth", "A", "few"),
    "A over B, random small stains": ("synth", "A_in_B", "few"),
}
# The stained cases that must never be accepted with an error over 1 px: 4 x this many in all.
STAINED_CASES = {
    "stain fault, A alone": ("synth", "A", "rim"),
    "stain fault, A over B": ("synth", "A_in_B", "rim"),
    "stains on <= 20 % of the rim, A alone": ("synth", "A", "edge"),
    "stains on <= 20 % of the rim, A over B": ("synth", "A_in_B", "edge"),
}


def bench_matching(rng: np.random.Generator, n: int, n_stained: int) -> list[Row]:
    rows = []
    for name, (source, kind, stains) in MATCH_CASES.items():
        errors, times, reasons, refinements = [], [], {}, {}
        for _ in range(n):
            found, err, dt = _match_case(rng, source, kind, stains)
            times.append(dt)
            reasons[found.reason or "ok"] = reasons.get(found.reason or "ok", 0) + 1
            if found.ok:
                errors.append(err)
                how = found.refinement or "none"
                refinements[how] = refinements.get(how, 0) + 1
        ok_rate = len(errors) / n
        row = Row(f"match, accepted error: {name}", "px", errors, times, n_cases=n)
        if stains == "none":  # the issue: on clean images, ok=True with an error <= 0.1 px (every one)
            row.target, row.met = "all ok, each <= 0.1 px", ok_rate == 1.0 and row.stats()["max"] <= 0.1
        else:
            row.target = "mostly ok, never > 1 px"
            row.met = ok_rate >= 0.75 and all(e <= 1.0 for e in errors)
        row.detail = {"n": n, "ok_rate": ok_rate, "reasons": reasons, "refinement": refinements}
        rows.append(row)
    accepted, big, total, times = [], 0, 0, []
    by_case: dict[str, dict[str, Any]] = {}
    for name, (source, kind, stains) in STAINED_CASES.items():
        reasons: dict[str, int] = {}
        for _ in range(n_stained):
            found, err, dt = _match_case(rng, source, kind, stains)
            total += 1
            times.append(dt)
            reasons[found.reason or "ok"] = reasons.get(found.reason or "ok", 0) + 1
            if found.ok:
                accepted.append(err)
                big += err > 1.0
        by_case[name] = reasons
    row = Row("match, stain fault + big rim stains: accepted error", "px", accepted, times,
              "0 of >= 500 accepted > 1 px", n_cases=total)
    row.met = big == 0 and total >= 500
    row.detail = {"n": total, "accepted": len(accepted), "accepted_err_gt_1px": big, "reasons": by_case}
    rows.append(row)
    return rows


# --- calibration and attitude --------------------------------------------------------------------------


def bench_calibration(rng: np.random.Generator, seeds: int) -> list[Row]:
    k = 400.0  # px/mm: 2.5 um/px
    rows = []
    for n_points, noise_px, target, limit_key, limit in (
        (8, 0.0, "max <= 0.001 deg", "max", 0.001),
        (8, 0.1, "p95 <= 0.05 deg", "p95", 0.05),
        (12, 0.1, "p95 <= 0.05 deg", "p95", 0.05),
    ):
        row = Row(f"telecentric beta, {n_points} points, noise {noise_px} px", "deg", [], target=target)
        iterations = []
        for i in range(seeds):
            beta = [(0.92, 0.048, -1.13), (0.16, 1.15, 0.95)][i % 2] if i < 2 else tuple(rng.uniform(-2, 2, 3))
            world = rng.uniform(-1.0, 1.0, (n_points, 3)) + np.array([57.3, -44.5, -30.4])
            image = project_telecentric(world, beta, (-57.0, 30.0), k) + rng.normal(0.0, noise_px, (n_points, 2))
            cal, dt = _timed(lambda world=world, image=image: calibrate_telecentric(world, image, k))
            row.values.append(float(np.max(np.abs(np.subtract(cal.beta_deg, beta)))))
            row.times_s.append(dt)
            iterations.append(cal.iterations)
        row.met = row.stats()[limit_key] <= limit
        row.detail = {"seeds": seeds, "iterations_median": float(np.median(iterations))}
        rows.append(row)
    return rows


def bench_attitude() -> list[Row]:
    """The paper's worked example (section V.A): sensitivity of (phi_x, phi_y) to 1 um point errors."""
    pts = [np.array(p) for p in ((59.432, -45.517, -30.458), (57.307, -43.392, -30.461), (55.182, -45.517, -30.318))]
    eye = np.eye(3)

    def att(ps: list[np.ndarray]) -> np.ndarray:
        return np.array(view_attitudes_deg(normal_from_points(*ps), eye, eye))

    base = att(pts)
    rows = []
    for axis, label, target, limit in ((2, "z (height)", "P1, P3 ~0.013 deg (paper)", None),
                                       (0, "x", "<= 0.001 deg (paper)", 0.001)):
        per_point = []
        for i in range(3):
            moved = [p.copy() for p in pts]
            moved[i][axis] += 0.001
            per_point.append(float(np.abs(att(moved) - base).max()))
        row = Row(f"attitude, paper's example: dphi per 1 um in {label} of P1..P3", "deg", per_point, target=target)
        row.met = max(per_point) <= limit if limit is not None else abs(per_point[0] - 0.013) < 0.001
        row.detail = {"per_point_deg": per_point, "phi_deg": base.tolist()}
        rows.append(row)
    return rows


# --- the second image model (devices/sim/optics) -----------------------------------------------------

UM_PER_PX = 3.5
OPTICS_WINDOW = (600, 600)  # inner-rim cases: the match's +-60 px search region fits with its offsets
OPTICS_WINDOW_OUTER = (960, 960)  # A's outer rim (428 px) with room for the blur
OPTICS_FOCUS_WINDOW = (512, 640)  # focus sweeps: A's or B's hole and inner rim, scored at every second px


def _optics_stains(rng: np.random.Generator, centre: tuple[float, float], r_inner_px: float,
                   stains: str) -> tuple[optics.Stain, ...]:
    """Stains on A (sizes as [sim.stains], levels as [sim.errors.imaging] stain_level 40..160):
    "rim" = the stain fault (3-6 of 60-150 um within +-40 um of the inner rim), "few" = 1-3 of 20-100 um
    anywhere on the ring in view."""
    if stains == "none":
        return ()
    rim = stains == "rim"
    out = []
    for _ in range(int(rng.integers(3, 7) if rim else rng.integers(1, 4))):
        d_um = float(rng.uniform(60.0, 150.0) if rim else rng.uniform(20.0, 100.0))
        r_px = r_inner_px + (rng.uniform(-40.0, 40.0) / UM_PER_PX if rim else rng.uniform(20.0, 200.0))
        t = rng.uniform(0.0, 2.0 * math.pi)
        out.append(optics.Stain((centre[0] + r_px * math.cos(t), centre[1] + r_px * math.sin(t)), d_um,
                         float(rng.uniform(40.0, 160.0))))
    return tuple(out)


def random_optics_scene(rng: np.random.Generator, kind: str, stains: str = "none",
                        shape: tuple[int, int] = OPTICS_WINDOW, focus_um: float | None = None) -> optics.TopScene:
    """A seeded top view for the optics model: A alone, B alone or A in B (A's lower face 10 um above B's
    floor, as at the end of the fine-centre servo, A 0-4 px off B's axis), parts +-2 um in radius and A
    +-2 um in thickness ([sim.errors.parts]), the face in focus within +-5 um (``focus_um`` sets it), the
    light's gain +-15 %, gradient +-5 % and fall-off 0-8 % ([sim.errors.imaging], the C1 config)."""
    rows, cols = shape
    centre = (cols / 2.0 + rng.uniform(-20.0, 20.0), rows / 2.0 + rng.uniform(-20.0, 20.0))
    dz = float(rng.uniform(-5.0, 5.0)) if focus_um is None else focus_um
    a = b = None
    if kind in ("A", "A_in_B"):
        a = optics.PartA(centre, 500.0 + rng.uniform(-2, 2), 1500.0 + rng.uniform(-2, 2), dz_um=dz)
    if kind in ("B", "A_in_B"):
        b_centre = centre
        if a is not None:
            off, t = rng.uniform(0.0, 4.0), rng.uniform(0.0, 2.0 * math.pi)
            b_centre = (centre[0] + off * math.cos(t), centre[1] + off * math.sin(t))
        floor_dz = dz if a is None else dz - (30.0 + rng.uniform(-2, 2)) - 10.0
        b = optics.PartB(b_centre, 500.0 + rng.uniform(-2, 2), 1525.0 + rng.uniform(-2, 2),
                  counterbore_depth_um=60.0 + rng.uniform(-2, 2), floor_dz_um=floor_dz)
    spots = _optics_stains(rng, centre, 500.0 / UM_PER_PX, stains) if a is not None else ()
    return optics.TopScene(shape, a, b, spots, light_gain=float(rng.uniform(0.85, 1.15)),
                    gradient=(float(rng.uniform(-0.05, 0.05)), float(rng.uniform(-0.05, 0.05))),
                    falloff=float(rng.uniform(0.0, 0.08)))


# name: (scene kind, stains, part whose centre is the truth, radius range px, window)
OPTICS_CIRCLE_CASES: dict[str, tuple[str, str, str, tuple[float, float], tuple[int, int]]] = {
    "optics: A inner": ("A", "none", "a", (128.6, 157.1), OPTICS_WINDOW),
    "optics: B hole": ("B", "none", "b", (128.6, 157.1), OPTICS_WINDOW),
    "optics: A-in-B, A inner": ("A_in_B", "none", "a", (128.6, 157.1), OPTICS_WINDOW),
    "optics: A-in-B, A outer": ("A_in_B", "none", "a", (415.0, 432.0), OPTICS_WINDOW_OUTER),
    "optics: A inner, random stains": ("A", "few", "a", (128.6, 157.1), OPTICS_WINDOW),
    "optics: A-in-B, A inner, stain fault": ("A_in_B", "rim", "a", (128.6, 157.1), OPTICS_WINDOW),
}
# The match rows run on the same frames as these circle cases (the frames cost ~1 s each).
OPTICS_MATCH_OF = {
    "optics: A inner": "optics: A alone, clean",
    "optics: A-in-B, A inner": "optics: A over B, clean",
    "optics: A inner, random stains": "optics: A alone, random small stains",
    "optics: A-in-B, A inner, stain fault": "optics: A over B, stain fault",
}


def bench_optics_top(rng: np.random.Generator, n: int) -> list[Row]:
    """measure_circle and match on the optics model's top views."""
    circle_rows, match_rows = [], []
    for name, (kind, stains, part, radius_range, shape) in OPTICS_CIRCLE_CASES.items():
        row = Row(f"circle centre: {name}", "px", [])
        row.target, limit = ("p95 <= 0.3 px", 0.3) if stains != "none" else ("p95 <= 0.1 px", 0.1)
        em = _edge_model(kind)
        failures, models = 0, {"edge_peaks": 0, "occluding_edge": 0}
        m_errors: list[float] = []
        m_times: list[float] = []
        reasons: dict[str, int] = {}
        for _ in range(n):
            scene = random_optics_scene(rng, kind, stains, shape)
            image = optics.render_top_view(scene, rng)
            a_truth = scene.a.center_px if scene.a is not None else None
            truth = a_truth if part == "a" else scene.b.center_px if scene.b is not None else None
            assert truth is not None
            try:
                fit, dt = _timed(lambda image=image, rr=radius_range, em=em: measure_circle(image, rr, edge_model=em))
                row.values.append(math.dist(fit.center_px, truth))
                row.times_s.append(dt)
                models[fit.model] += 1
            except PerceptionError:
                failures += 1
            if name in OPTICS_MATCH_OF and a_truth is not None:
                around = scene.b.center_px if scene.b is not None else a_truth
                roi = _search_roi(around, rng)
                found, dt = _timed(lambda image=image, roi=roi, em=em: match(image, TEMPLATE, roi=roi, edge_model=em))
                m_times.append(dt)
                reasons[found.reason or "ok"] = reasons.get(found.reason or "ok", 0) + 1
                if found.ok:
                    m_errors.append(math.dist(found.center_px, a_truth))
        row.met = failures == 0 and row.stats()["p95"] <= limit
        row.detail = {"failures": failures, "models": models, "model": "devices.sim.optics", "window_px": shape}
        circle_rows.append(row)
        if name in OPTICS_MATCH_OF:
            ok_rate = len(m_errors) / n
            m = Row(f"match, accepted error: {OPTICS_MATCH_OF[name]}", "px", m_errors, m_times, n_cases=n)
            if stains == "none":
                m.target, m.met = "all ok, each <= 0.1 px", ok_rate == 1.0 and m.stats()["max"] <= 0.1
            elif stains == "rim":
                m.target, m.met = "never > 1 px", all(e <= 1.0 for e in m_errors)
            else:
                m.target = "mostly ok, never > 1 px"
                m.met = ok_rate >= 0.75 and all(e <= 1.0 for e in m_errors)
            m.detail = {"n": n, "ok_rate": ok_rate, "reasons": reasons, "model": "devices.sim.optics"}
            match_rows.append(m)
    return circle_rows + match_rows


def bench_optics_edges(rng: np.random.Generator, n: int) -> list[Row]:
    """measure_edge_angle on the optics model's back-lit side views (1280 x 1024, 2.5 um/px), B's edge
    within +-3 deg and +-20 um of the focal plane (the depth of field)."""
    row = Row("edge angle, +-3 deg silhouette (optics model)", "deg", [], target="p95 <= 0.02 deg")
    offsets = []
    for _ in range(n):
        scene = optics.SideScene((1024, 1280), float(rng.uniform(-3.0, 3.0)), float(rng.uniform(400.0, 624.0)),
                          dz_um=float(rng.uniform(-20.0, 20.0)), light_gain=float(rng.uniform(0.85, 1.15)),
                          gradient=(float(rng.uniform(-0.03, 0.03)), float(rng.uniform(-0.03, 0.03))))
        image = optics.render_side_view(scene, rng)
        fit, dt = _timed(lambda image=image: measure_edge_angle(image))
        row.values.append(abs(fit.angle_deg - scene.angle_deg))
        row.times_s.append(dt)
        offsets.append(abs(fit.offset_px - scene.v_at_center_px))
    row.met = row.stats()["p95"] <= 0.02
    row.detail = {"offset_err_p95_px": _p95(offsets), "model": "devices.sim.optics"}
    return [row]


def bench_optics_focus(rng: np.random.Generator, n: int, kinds: Sequence[str] = ("A", "B")) -> list[Row]:
    """Peak of a 10 um sweep vs the true focal plane on the optics model (A alone, B alone), per method.

    Each frame is a 640 x 512 window around the part's hole (the sweep's frames cost ~1 s each at 4x
    supersampling), scored at every second pixel as the tree scores its frames."""
    errors: dict[str, list[float]] = {m: [] for m in FOCUS_METHODS}
    times: dict[str, list[float]] = {m: [] for m in FOCUS_METHODS}
    per_scene: dict[str, dict[str, float]] = {m: {} for m in FOCUS_METHODS}
    for kind in kinds:
        scene_err: dict[str, list[float]] = {m: [] for m in FOCUS_METHODS}
        for _ in range(n):
            true_um = float(rng.uniform(-5.0, 5.0))
            base = random_optics_scene(rng, kind, shape=OPTICS_FOCUS_WINDOW, focus_um=0.0)
            frames = []
            for z in SWEEP_UM:
                dz = float(true_um - z)  # the camera at z sees the face at true - z from its focal plane
                a = replace(base.a, dz_um=dz) if base.a is not None else None
                b = replace(base.b, floor_dz_um=dz) if base.b is not None else None
                image = optics.render_top_view(replace(base, a=a, b=b), rng)
                frames.append(np.ascontiguousarray(image[::2, ::2]))
            for m, error in _sweep_errors(frames, true_um, times).items():
                scene_err[m].append(error)
        for m in FOCUS_METHODS:
            errors[m] += scene_err[m]
            per_scene[m][kind] = max(scene_err[m])
    rows = []
    for m in FOCUS_METHODS:
        row = Row(f"focus peak, 10 um sweep (optics model): {m}", "um", errors[m], times[m],
                  "max <= 2 um; a few ms/frame")
        row.met = row.stats()["max"] <= 2.0
        row.detail = {"max_um_by_scene": per_scene[m], "frame": "320x256 (every second pixel of a 640x512 window)",
                      "model": "devices.sim.optics"}
        rows.append(row)
    return rows


# --- output --------------------------------------------------------------------------------------------


def _fmt(x: float) -> str:
    if not math.isfinite(x):
        return "-"
    if x == 0.0:
        return "0"
    return f"{x:.4f}" if abs(x) >= 1e-3 else f"{x:.1e}"


def markdown_table(rows: list[Row]) -> str:
    lines = [
        "| measurement | unit | n | mean | p95 | max | time/call ms | target | met |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | --- | --- |",
    ]
    for r in rows:
        st = r.stats()
        met = "" if r.met is None else ("yes" if r.met else "**no**")
        t = r.time_ms()
        lines.append(
            f"| {r.measurement} | {r.unit} | {r.n} | {_fmt(st['mean'])} | {_fmt(st['p95'])} | "
            f"{_fmt(st['max'])} | {f'{t:.2f}' if math.isfinite(t) else '-'} | {r.target} | {met} |"
        )
    return "\n".join(lines)


def _clean(x: Any) -> Any:
    if isinstance(x, float | np.floating):
        return round(float(x), 6) if math.isfinite(float(x)) else None
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if isinstance(x, np.integer):
        return int(x)
    return x


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=40, help="seeded images per case")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--quick", action="store_true", help="a few images per case (smoke run, minutes -> s)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "perception_accuracy.json")
    args = parser.parse_args(argv)
    n = 4 if args.quick else args.n
    n_stained = 8 if args.quick else 150  # per stained case, 4 cases: >= 500 in a full run
    seeds = 20 if args.quick else 200
    rng = np.random.default_rng(args.seed)
    # The optics model's rows draw from a stream of their own: the other rows' images stay as they were.
    rng_optics = np.random.default_rng([args.seed, 2])
    n_optics = 1 if args.quick else max(8, n // 4)  # its frames cost ~1 s each (4x supersampled)
    t0 = time.perf_counter()
    sections: list[tuple[str, Callable[[], list[Row]]]] = [
        ("circles", lambda: bench_circles(rng, n)),
        ("circle timing", lambda: bench_circle_timing(rng, 10 if args.quick else 30)),
        ("focus", lambda: bench_focus(rng, 2 if args.quick else max(6, n // 4))),
        ("matching", lambda: bench_matching(rng, n, n_stained)),
        ("edges", lambda: bench_edges(rng, n)),
        ("calibration", lambda: bench_calibration(rng, seeds)),
        ("attitude", bench_attitude),
        ("optics: circles and matching", lambda: bench_optics_top(rng_optics, n_optics)),
        ("optics: edges", lambda: bench_optics_edges(rng_optics, n_optics)),
        ("optics: focus", lambda: bench_optics_focus(rng_optics, 1 if args.quick else max(3, n // 12),
                                                     ("A",) if args.quick else ("A", "B"))),
    ]
    rows: list[Row] = []
    for title, fn in sections:
        t1 = time.perf_counter()
        section_rows = fn()
        rows += section_rows
        print(f"{title}: {len(section_rows)} rows, {time.perf_counter() - t1:.0f} s", file=sys.stderr)
    table = markdown_table(rows)
    print(table)
    wall = time.perf_counter() - t0
    results = {
        "table_markdown": table,
        "rows": [
            {
                "measurement": r.measurement,
                "unit": r.unit,
                "n": r.n,
                "n_values": len(r.values),
                **r.stats(),
                "time_per_call_ms": r.time_ms(),
                "target": r.target,
                "met": r.met,
                "detail": r.detail,
            }
            for r in rows
        ],
        "meta": {
            "n_per_case": n,
            "quick": args.quick,
            "seed": args.seed,
            "wall_s": wall,
            "load_average_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "machine": platform.machine(),
        },
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(_clean(results), indent=1) + "\n")
    shown = args.out.relative_to(ROOT) if args.out.is_relative_to(ROOT) else args.out
    unmet = [r.measurement for r in rows if r.met is False]
    print(f"\nwrote {shown} ({wall:.0f} s); targets not met: {', '.join(unmet) if unmet else 'none'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
