"""Plots of a run from its log, after the paper's Figs. 10 and 11: controller errors per period,
the path of A relative to B, and a stage timeline against the paper's stage times.

Built on matplotlib's object API (`Figure` + the Agg canvas), never pyplot, so plotting needs no
display, keeps no global state and is safe to call from a worker process.
"""

from __future__ import annotations

import io
import logging
import math
import os
from pathlib import Path
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from logs.reader import LogContents
from logs.replay import PAPER_STAGES_S

_log = logging.getLogger(__name__)

NS_PER_S = 1_000_000_000
DPI = 100

# controller -> (title, component labels, the paper's accuracy band for it, Table I)
CONTROLLER_PLOTS: dict[str, tuple[str, list[str], float]] = {
    "attitude": ("Attitude error per control period (controller I)", ["phi_x", "phi_y"], 0.3),
    "centre": ("Centre error per control period (controller II)", ["x", "y"], 3.0),
    "depth": ("Depth error per control period (controller III)", ["z"], 2.0),
}


def _png(fig: Figure) -> bytes:
    FigureCanvasAgg(fig)  # attaches the Agg canvas; no pyplot, no backend switching
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, bbox_inches="tight")
    return buf.getvalue()


def _number(value: Any) -> float:
    return float(value) if isinstance(value, (int, float)) else math.nan  # null (NaN when logged) -> gap


def controller_error_png(contents: LogContents, controller: str) -> bytes | None:
    """Error components of one controller against its period number, or None if it never ran.

    A restart of the period count (a retried servo) starts a new attempt, drawn as its own line.
    """
    periods = [p for p in contents.payloads("/controller") if p.get("controller") == controller]
    if not periods:
        return None
    title, labels, band = CONTROLLER_PLOTS.get(controller, (f"{controller} error per period", [], math.nan))
    attempts: list[list[dict[str, Any]]] = [[]]
    for payload in periods:
        if attempts[-1] and int(payload.get("period", 0)) < int(attempts[-1][-1].get("period", 0)):
            attempts.append([])
        attempts[-1].append(payload)
    unit = periods[0].get("unit", "")
    fig = Figure(figsize=(7, 3.6))
    ax = fig.add_subplot()
    components = max(len(p.get("error", [])) for p in periods)
    for n, attempt in enumerate(attempts):
        x = [int(p.get("period", 0)) for p in attempt]
        for i in range(components):
            label = labels[i] if i < len(labels) else f"e{i}"
            if len(attempts) > 1:
                label += f" (attempt {n + 1})"
            y = [_number(p["error"][i]) if i < len(p.get("error", [])) else math.nan for p in attempt]
            ax.plot(x, y, marker="o", markersize=3, label=label)
    if math.isfinite(band):
        for sign in (1, -1):
            ax.axhline(sign * band, color="grey", linestyle="--", linewidth=0.8)
        ax.text(
            0.99, 0.97, f"paper accuracy \u00b1{band:g} {unit}", transform=ax.transAxes, ha="right", va="top"
        )
    ax.axhline(0.0, color="black", linewidth=0.5)
    ax.set(title=title, xlabel="control period", ylabel=f"error ({unit})" if unit else "error")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return _png(fig)


def _a_relative_to_b(truth: dict[str, Any]) -> list[float] | None:
    """A's position relative to B (um) from one /sim/truth payload, if it has the poses."""
    rel = truth.get("a_rel_b_um")
    if rel is None and truth.get("a_position_um") is not None and truth.get("b_position_um") is not None:
        rel = [
            _number(a) - _number(b)
            for a, b in zip(truth["a_position_um"], truth["b_position_um"], strict=False)
        ]
    if not isinstance(rel, list) or len(rel) != 3:
        return None
    return [_number(v) for v in rel]


def path_of_a_png(contents: LogContents) -> bytes | None:
    """The path of A relative to B (B at the origin), as in the paper's Fig. 11(a); None without poses."""
    points = [p for p in (_a_relative_to_b(t) for t in contents.payloads("/sim/truth")) if p is not None]
    if len(points) < 2:
        return None
    xs, ys, zs = zip(*points, strict=True)
    fig = Figure(figsize=(6.5, 5.5))
    ax: Any = fig.add_subplot(projection="3d")
    ax.plot(xs, ys, zs, linewidth=1.2)
    ax.scatter([xs[0]], [ys[0]], [zs[0]], color="tab:green", label="start")
    ax.scatter([xs[-1]], [ys[-1]], [zs[-1]], color="tab:red", label="end")
    ax.scatter([0], [0], [0], color="black", marker="x", label="B")
    ax.set_xlabel("x (um)")
    ax.set_ylabel("y (um)")
    ax.set_zlabel("z (um)")
    ax.set_title("Path of A relative to B")
    ax.legend(loc="upper left", fontsize="small")
    return _png(fig)


def _stage_spans(contents: LogContents) -> list[tuple[str, float, float]]:
    """(stage, start s, duration s) from /stage start/end pairs; an unclosed stage runs to the last tick."""
    spans: list[tuple[str, float, float]] = []
    open_at: dict[str, float] = {}
    for payload in contents.payloads("/stage"):
        name, t_s = payload.get("stage", "?"), int(payload.get("sim_time_ns", 0)) / NS_PER_S
        if payload.get("event") == "start":
            open_at[name] = t_s
        elif name in open_at:
            start = open_at.pop(name)
            spans.append((name, start, t_s - start))
    last_tick = contents.last("/tree/tick")
    end_s = int(last_tick.get("sim_time_ns", 0)) / NS_PER_S if last_tick else None
    for name, start in open_at.items():
        if end_s is not None and end_s >= start:
            spans.append((name, start, end_s - start))
    return spans


def stage_timeline_png(contents: LogContents) -> bytes | None:
    """Stages of this run on a sim-time axis, above the paper's stage times laid end to end."""
    spans = _stage_spans(contents)
    if not spans:
        return None
    fig = Figure(figsize=(9, 3.2))
    ax = fig.add_subplot()
    colors: dict[str, Any] = {}
    palette = [f"C{i}" for i in range(10)]
    for name in [*PAPER_STAGES_S, *(s for s, _, _ in spans)]:
        colors.setdefault(name, palette[len(colors) % len(palette)])
    for name, start, duration in spans:
        ax.broken_barh([(start, duration)], (10, 8), facecolors=colors[name], edgecolor="white")
        ax.text(start + duration / 2, 14, name, ha="center", va="center", fontsize=7, rotation=90)
    t = 0.0
    for name, duration in PAPER_STAGES_S.items():
        ax.broken_barh([(t, duration)], (0, 8), facecolors=colors[name], edgecolor="white", alpha=0.6)
        ax.text(t + duration / 2, 4, name, ha="center", va="center", fontsize=7, rotation=90)
        t += duration
    ax.set_yticks([4, 14], labels=["paper", "this run"])
    ax.set_xlabel("sim time (s)")
    ax.set_title("Stage timeline")
    ax.grid(True, axis="x", alpha=0.3)
    return _png(fig)


def render_plots(contents: LogContents) -> dict[str, bytes]:
    """Every plot the log has data for, as PNG bytes by file name."""
    plots: dict[str, bytes | None] = {
        f"{name}_error.png": controller_error_png(contents, name) for name in CONTROLLER_PLOTS
    }
    plots["path_of_a.png"] = path_of_a_png(contents)
    plots["stage_timeline.png"] = stage_timeline_png(contents)
    return {name: png for name, png in plots.items() if png is not None}


def write_plots(contents: LogContents, out_dir: str | os.PathLike[str]) -> list[Path]:
    """Write every plot the log has data for as a PNG into `out_dir` (created); return the paths."""
    directory = Path(out_dir)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, png in render_plots(contents).items():
        path = directory / name
        path.write_bytes(png)
        paths.append(path)
    _log.info("wrote %d plots to %s", len(paths), directory)
    return paths
