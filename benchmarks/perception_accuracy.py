"""Accuracy and speed of `perception` against synthetic images with known truth.

Run from the repository root:  python benchmarks/perception_accuracy.py [--n 30] [--seed 1] [--quick]

The images come from tests/perception/synth.py, which renders the top view (C1) and the front/side views
(C2, C3) the way the simulated cell does: same levels, sizes, blur, noise, light changes and stains.
Prints a table and writes benchmarks/results/perception_accuracy.json.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from perception.attitude import normal_from_points, view_attitudes_deg  # noqa: E402
from perception.calibration import calibrate_telecentric, project_telecentric  # noqa: E402
from perception.circles import measure_circle  # noqa: E402
from perception.edges import measure_edge_angle  # noqa: E402
from perception.errors import PerceptionError  # noqa: E402
from perception.focus import FOCUS_METHODS, measure, peak  # noqa: E402
from perception.matching import match, ring_template  # noqa: E402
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

Row = dict[str, Any]


def _p95(values: list[float]) -> float:
    return float(np.percentile(values, 95)) if values else math.nan


def _round(x: Any) -> Any:
    if isinstance(x, float):
        return round(x, 5) if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _round(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_round(v) for v in x]
    return x


# --- circles -------------------------------------------------------------------------------------------

# name: (scene kind, stains, part whose centre is the truth, radius range px). Polarity "any", as the tree
# calls it.
CIRCLE_CASES: dict[str, tuple[str, str, str, tuple[float, float]]] = {
    "A inner": ("A", "none", "a", (128.6, 157.1)),
    "A outer": ("A", "none", "a", (410.0, 445.0)),
    "A inner, random stains": ("A", "few", "a", (128.6, 157.1)),
    "A inner, stain fault": ("A", "rim", "a", (128.6, 157.1)),
    "B hole": ("B", "none", "b", (128.6, 157.1)),
    "B counterbore": ("B", "none", "b", (420.0, 450.0)),
    "A-in-B, A inner": ("A_in_B", "none", "a", (128.6, 157.1)),
    "A-in-B, A outer": ("A_in_B", "none", "a", (415.0, 432.0)),
    "A-in-B, A inner, stain fault": ("A_in_B", "rim", "a", (128.6, 157.1)),
}


def bench_circles(rng: np.random.Generator, n: int) -> dict[str, Row]:
    out: dict[str, Row] = {}
    for name, (kind, stains, part, radius_range) in CIRCLE_CASES.items():
        errors, shares, failures = [], [], 0
        for _ in range(n):
            scene = random_top_scene(rng, kind, stains)
            truth = scene.a_center_px if part == "a" else scene.b_center_px
            assert truth is not None
            try:
                fit = measure_circle(render_top(scene, rng), radius_range)
            except PerceptionError:
                failures += 1
                continue
            errors.append(math.dist(fit.center_px, truth))
            shares.append(fit.inlier_share)
        out[name] = {
            "n": n,
            "failures": failures,
            "center_err_p50_px": float(np.median(errors)) if errors else math.nan,
            "center_err_p95_px": _p95(errors),
            "center_err_max_px": max(errors) if errors else math.nan,
            "inlier_share_mean": float(np.mean(shares)) if shares else math.nan,
        }
    return out


def bench_circle_timing(rng: np.random.Generator, repeats: int) -> Row:
    images = {
        "A inner": (render_top(random_top_scene(rng, "A", "few"), rng), (128.6, 157.1)),
        "B counterbore": (render_top(random_top_scene(rng, "B"), rng), (420.0, 450.0)),
        "A-in-B, A inner": (render_top(random_top_scene(rng, "A_in_B"), rng), (128.6, 157.1)),
    }
    out: Row = {}
    for name, (image, radius_range) in images.items():
        measure_circle(image, radius_range)  # warm-up
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            measure_circle(image, radius_range)
            times.append(time.perf_counter() - t0)
        out[name] = {"median_ms": 1000 * float(np.median(times)), "p90_ms": 1000 * float(np.percentile(times, 90))}
    return out


# --- edges ---------------------------------------------------------------------------------------------


def bench_edges(rng: np.random.Generator, n: int) -> dict[str, Row]:
    out: dict[str, Row] = {}
    for model in ("gaussian", "smoothstep"):
        use_edge_model(model)
        angle_err, offset_err, times = [], [], []
        for _ in range(n):
            scene = random_side_scene(rng)
            image = render_side(scene, rng)
            t0 = time.perf_counter()
            fit = measure_edge_angle(image)
            times.append(time.perf_counter() - t0)
            angle_err.append(abs(fit.angle_deg - scene.angle_deg))
            offset_err.append(abs(fit.offset_px - scene.v_at_center_px))
        out[f"{model} edge profile"] = {
            "n": n,
            "angle_err_p95_deg": _p95(angle_err),
            "angle_err_max_deg": max(angle_err),
            "offset_err_p95_px": _p95(offset_err),
            "median_ms": 1000 * float(np.median(times)),
        }
    use_edge_model("gaussian")
    return out


# --- focus ---------------------------------------------------------------------------------------------

FOCUS_ROI = (300, 250, 980, 770)


def _sim_blur_px(dz_um: float) -> float:
    """devices.sim.views.defocus_sigma_px with the simulator's defaults."""
    a = abs(dz_um)
    return 0.5 + (a / 20.0) ** 2 if a <= 20.0 else 1.5 + 0.08 * (a - 20.0)


def _sweep(rng: np.random.Generator, zs: np.ndarray, z_focus_mm: float) -> dict[str, list[float]]:
    scores: dict[str, list[float]] = {m: [] for m in FOCUS_METHODS}
    for z in zs:
        d = random_disturbance(rng)
        scene = TopScene(
            (640.3, 511.2),
            None,
            blur_a_px=_sim_blur_px((z - z_focus_mm) * 1000.0),
            light_gain=d.light_gain,
            illumination=d.illumination,
        )
        image = render_top(scene, rng, roi=FOCUS_ROI)
        for m in FOCUS_METHODS:
            scores[m].append(measure(image, m))
    return scores


def bench_focus(rng: np.random.Generator, n: int) -> dict[str, Row]:
    """Two passes as behaviors.focus.Autofocus runs them: +-0.1 mm at 20 um, then +-1.5 steps at 5 um."""
    coarse_err: dict[str, list[float]] = {m: [] for m in FOCUS_METHODS}
    fine_err: dict[str, list[float]] = {m: [] for m in FOCUS_METHODS}
    signif: dict[str, list[float]] = {m: [] for m in FOCUS_METHODS}
    step = 0.02
    for _ in range(n):
        z_focus = float(rng.uniform(-0.01, 0.01))
        zs = np.arange(-0.1, 0.1 + 1e-9, step)
        coarse = _sweep(rng, zs, z_focus)
        for m in FOCUS_METHODS:
            found = peak(zs, np.array(coarse[m]))
            coarse_err[m].append(abs(found.z_mm - z_focus) * 1000.0)
            signif[m].append(found.significance)
        # The fine pass is run around tenengrad's coarse peak (the tree's default method) for all methods.
        zc = peak(zs, np.array(coarse["tenengrad"])).z_mm
        zf = np.arange(zc - 1.5 * step, zc + 1.5 * step + 1e-9, step / 4)
        fine = _sweep(rng, zf, z_focus)
        for m in FOCUS_METHODS:
            fine_err[m].append(abs(peak(zf, np.array(fine[m])).z_mm - z_focus) * 1000.0)
    return {
        m: {
            "n": n,
            "coarse_err_p95_um": _p95(coarse_err[m]),
            "fine_err_p95_um": _p95(fine_err[m]),
            "fine_err_max_um": max(fine_err[m]),
            "coarse_significance_median": float(np.median(signif[m])),
        }
        for m in FOCUS_METHODS
    }


# --- matching ------------------------------------------------------------------------------------------

TEMPLATE_SIZE = int(2 * (A_INNER_PX + 45)) | 1  # as behaviors.measure.MatchACentre builds it
TEMPLATE = ring_template(A_INNER_PX, A_INNER_PX + 60, TEMPLATE_SIZE)
SEARCH_HALF_PX = (TEMPLATE_SIZE - 1) / 2 + 60


def _match(scene: TopScene, image: np.ndarray, rng: np.random.Generator) -> tuple[Any, float]:
    assert scene.a_center_px is not None
    c = scene.b_center_px if scene.b_center_px is not None else scene.a_center_px
    cu, cv = c[0] + rng.uniform(-20, 20), c[1] + rng.uniform(-20, 20)
    h = SEARCH_HALF_PX
    found = match(image, TEMPLATE, roi=(int(cu - h), int(cv - h), int(cu + h) + 1, int(cv + h) + 1))
    return found, math.dist(found.center_px, scene.a_center_px)


def bench_matching(rng: np.random.Generator, n: int) -> dict[str, Row]:
    out: dict[str, Row] = {}
    for name, kind, stains in (
        ("A alone, clean", "A", "none"),
        ("A over B, clean", "A_in_B", "none"),
        ("A over B, far stains", "A_in_B", "far"),
        ("A over B, random stains", "A_in_B", "few"),
        ("A alone, stain fault", "A", "rim"),
        ("A over B, stain fault", "A_in_B", "rim"),
    ):
        err_all, err_ok, err_small_offset, stain_err = [], [], [], []
        n_ok = accepted_big = 0
        reasons: dict[str, int] = {}
        for _ in range(n):
            scene = random_top_scene(rng, kind, stains)
            found, err = _match(scene, render_top(scene, rng), rng)
            err_all.append(err)
            reasons[found.reason or "ok"] = reasons.get(found.reason or "ok", 0) + 1
            if found.ok:
                n_ok += 1
                err_ok.append(err)
                accepted_big += err > 1.0
            a, b = scene.a_center_px, scene.b_center_px
            if a is not None and b is not None and math.dist(a, b) <= 1.0:
                err_small_offset.append(err)
            if scene.stains:
                # The same frame without its stains: the part of the error that the stains cause.
                clean_scene = TopScene(**{**scene.__dict__, "stains": ()})
                clean, _ = _match(clean_scene, render_top(clean_scene, rng), rng)
                stain_err.append(math.dist(found.center_px, clean.center_px))
        row: Row = {
            "n": n,
            "ok_rate": n_ok / n,
            "refused_rate": 1.0 - n_ok / n,
            "reasons": reasons,
            "err_p95_all_px": _p95(err_all),
            "err_max_all_px": max(err_all),
            "err_p95_accepted_px": _p95(err_ok),
            "accepted_err_gt_1px": accepted_big,
        }
        if err_small_offset:
            row["err_p95_offset_le_1px"] = _p95(err_small_offset)
        if stain_err:
            row["stain_err_max_px"] = max(stain_err)
        out[name] = row
    return out


# --- calibration and attitude --------------------------------------------------------------------------


def bench_calibration(rng: np.random.Generator, n: int) -> dict[str, Row]:
    k = 400.0  # px/mm: 2.5 um/px
    out: dict[str, Row] = {}
    for noise_px in (0.0, 0.1):
        worst, iters = [], []
        for i in range(n):
            beta = [(0.92, 0.048, -1.13), (0.16, 1.15, 0.95)][i % 2] if i < 2 else tuple(rng.uniform(-2, 2, 3))
            world = rng.uniform(-1.0, 1.0, (12, 3)) + np.array([57.3, -44.5, -30.4])
            image = project_telecentric(world, beta, (-57.0, 30.0), k) + rng.normal(0.0, noise_px, (12, 2))
            cal = calibrate_telecentric(world, image, k)
            worst.append(float(np.max(np.abs(np.subtract(cal.beta_deg, beta)))))
            iters.append(cal.iterations)
        out[f"12 points, noise {noise_px} px"] = {
            "n": n,
            "beta_err_p95_deg": _p95(worst),
            "beta_err_max_deg": max(worst),
            "iterations_median": float(np.median(iters)),
        }
    return out


def bench_attitude() -> Row:
    """The paper's worked example (section V.A): sensitivity of (phi_x, phi_y) to 1 um point errors."""
    pts = [np.array(p) for p in ((59.432, -45.517, -30.458), (57.307, -43.392, -30.461), (55.182, -45.517, -30.318))]
    eye = np.eye(3)

    def att(ps: list[np.ndarray]) -> np.ndarray:
        return np.array(view_attitudes_deg(normal_from_points(*ps), eye, eye))

    base = att(pts)
    out: Row = {"phi_deg": base.tolist()}
    for axis, label in ((2, "z"), (0, "x")):
        for i in range(3):
            moved = [p.copy() for p in pts]
            moved[i][axis] += 0.001
            out[f"dphi_max_deg per um in {label} of P{i + 1}"] = float(np.abs(att(moved) - base).max())
    return out


# --- main ----------------------------------------------------------------------------------------------


def _print_table(title: str, rows: dict[str, Row]) -> None:
    print(f"\n{title}")
    keys: list[str] = []
    for row in rows.values():
        keys += [k for k in row if k not in keys and not isinstance(row[k], dict)]
    name_w = max(len(n) for n in rows) + 1
    widths = [max(len(k), 8) for k in keys]
    print(" " * name_w + " ".join(f"{k:>{w}}" for k, w in zip(keys, widths, strict=True)))
    for name, row in rows.items():
        cells = []
        for k, w in zip(keys, widths, strict=True):
            v = row.get(k, "")
            cells.append(f"{v:{w}.4f}" if isinstance(v, float) else f"{v!s:>{w}}")
        print(f"{name:<{name_w}}" + " ".join(cells))
    for name, row in rows.items():
        for k, v in row.items():
            if isinstance(v, dict):
                print(f"  {name}: {k} = {v}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=30, help="random images (or trials) per case")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--quick", action="store_true", help="a few images per case (smoke run)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "perception_accuracy.json")
    args = parser.parse_args(argv)
    n = 6 if args.quick else args.n
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    sections: list[tuple[str, Callable[[], Any]]] = [
        ("circles: centre error (px), polarity any", lambda: bench_circles(rng, n)),
        ("circles: time per full 1280x1024 frame", lambda: bench_circle_timing(rng, 10 if args.quick else 30)),
        ("edges: angle error (deg), +-3 deg silhouettes", lambda: bench_edges(rng, n)),
        ("focus: peak error (um), sim defocus model", lambda: bench_focus(rng, max(4, n // 3))),
        ("matching: A's inner circle vs ring_template, +-60 px search", lambda: bench_matching(rng, n)),
        ("calibration: telecentric LM, beta error (deg)", lambda: bench_calibration(rng, n)),
    ]
    results: dict[str, Any] = {}
    for title, fn in sections:
        rows = fn()
        results[title] = rows
        _print_table(title, rows)
    results["attitude: paper's worked example"] = bench_attitude()
    print("\nattitude: paper's worked example (identity camera rotations)")
    for k, v in _round(results["attitude: paper's worked example"]).items():
        print(f"  {k}: {v}")
    results["meta"] = {
        "n_per_case": n,
        "seed": args.seed,
        "wall_s": time.perf_counter() - t0,
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(_round(results), indent=1) + "\n")
    print(
        f"\nwrote {args.out.relative_to(ROOT) if args.out.is_relative_to(ROOT) else args.out}"
        f" ({results['meta']['wall_s']:.0f} s)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
