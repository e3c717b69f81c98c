"""One self-contained HTML report of a run: summary, plots, the frames around the failure, the tree.

Self-contained means it can be mailed or archived with a trial: images are inlined as base64 and
nothing is fetched (no scripts, fonts or style sheets from elsewhere).
"""

from __future__ import annotations

import base64
import bisect
import html
import logging
import os
from pathlib import Path
from typing import Any

from logs.images import frame_camera_and_reason
from logs.plots import render_plots
from logs.reader import LogContents, LogMessage
from logs.replay import analyse, format_summary, state_at_tick

_log = logging.getLogger(__name__)

NS_PER_S = 1_000_000_000
LOG_LEVEL_NAMES = {1: "DEBUG", 2: "INFO", 3: "WARNING", 4: "ERROR", 5: "FATAL"}

_STYLE = """
body { font-family: sans-serif; margin: 2em; color: #222; max-width: 1200px; }
h1 { font-size: 1.4em; } h2 { font-size: 1.15em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
pre { background: #f6f6f6; padding: 0.8em; overflow-x: auto; font-size: 0.85em; }
.outcome { padding: 0.15em 0.6em; border-radius: 0.3em; color: white; }
.success { background: #2e7d32; } .failed, .aborted { background: #c62828; }
.incomplete { background: #ef6c00; }
.plots img { max-width: 48%; margin: 0.5%; border: 1px solid #ddd; }
.frames figure { display: inline-block; margin: 0.4em; vertical-align: top; }
.frames img { width: 320px; border: 1px solid #999; } .frames img.full { width: 560px; max-width: 100%; }
figcaption { font-size: 0.8em; max-width: 560px; }
table { border-collapse: collapse; font-size: 0.85em; }
td, th { border: 1px solid #ccc; padding: 0.2em 0.5em; }
"""


def _failure_time_ns(contents: LogContents, analysis: dict[str, Any]) -> int | None:
    """Log time of the final failure, else of the last message: the moment the frames are chosen around."""
    failures = list(contents.iter("/failure"))
    leaf = analysis.get("failed_leaf")
    matching = [m for m in failures if m.payload.get("leaf") == leaf] if leaf else []
    if matching or (failures and analysis.get("outcome") != "success"):
        return (matching or failures)[-1].log_time_ns
    return contents.messages[-1].log_time_ns if contents.messages else None


def _frames(contents: LogContents, kind: str) -> list[LogMessage]:
    return [m for m in contents.messages if m.topic.startswith("/camera/") and m.topic.endswith(f"/{kind}")]


def frames_around(
    contents: LogContents,
    time_ns: int,
    *,
    full_frames: int = 6,
    previews_before: int = 8,
    previews_after: int = 4,
) -> tuple[list[LogMessage], list[LogMessage]]:
    """The full frames nearest `time_ns`, and the previews just before and after it, in time order."""
    full = sorted(_frames(contents, "full"), key=lambda m: abs(m.log_time_ns - time_ns))[:full_frames]
    previews = _frames(contents, "preview")
    before = [m for m in previews if m.log_time_ns <= time_ns][-previews_before:] if previews_before else []
    after = [m for m in previews if m.log_time_ns > time_ns][:previews_after]
    return sorted(full, key=lambda m: m.log_time_ns), before + after


def _tick_lookup(contents: LogContents) -> tuple[list[int], list[int]]:
    ticks = list(contents.iter("/tree/tick"))
    return [m.log_time_ns for m in ticks], [int(m.payload.get("tick", 0)) for m in ticks]


def _epoch_ns(contents: LogContents) -> int:
    """Log time minus sim time (the runner logs at its start epoch + sim time); 0 if unknown."""
    for message in contents.iter("/tree/tick"):
        return message.log_time_ns - int(message.payload.get("sim_time_ns", 0))
    return 0


def _figure(message: LogMessage, ticks: tuple[list[int], list[int]], *, full: bool, epoch_ns: int = 0) -> str:
    payload = message.payload
    mime = "image/png" if payload.get("format") == "png" else "image/jpeg"
    camera, reason = frame_camera_and_reason(payload)
    times, numbers = ticks
    i = bisect.bisect_right(times, message.log_time_ns) - 1
    tick = f"tick {numbers[i]}, " if i >= 0 else ""
    sim_s = (message.log_time_ns - epoch_ns) / NS_PER_S
    caption = f"{camera} {'full' if full else 'preview'}: {tick}sim t = {sim_s:.2f} s"
    if reason:
        caption += f" ({reason})"
    # the payload's data already is base64 of the PNG/JPEG bytes: inline it as it is
    css_class, text = "full" if full else "preview", html.escape(caption)
    source = f"data:{mime};base64,{payload.get('data', '')}"
    image = f'<img class="{css_class}" alt="{text}" src="{source}">'
    return f"<figure>{image}<figcaption>{text}</figcaption></figure>"


def _table(rows: list[list[Any]], header: list[str]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def render_report(contents: LogContents, *, title: str | None = None) -> str:
    """The HTML text of the report of a log (self-contained, images inlined)."""
    analysis = analyse(contents)
    outcome = str(analysis["outcome"])
    name, badge = html.escape(title or os.path.basename(contents.source)), html.escape(outcome)
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'>",
        f"<title>{name}: {badge}</title><style>{_STYLE}</style></head><body>",
        f"<h1>{name} <span class='outcome {badge}'>{badge}</span></h1>",
        f"<h2>Summary</h2><pre>{html.escape(format_summary(analysis))}</pre>",
    ]
    plots = render_plots(contents)
    if plots:
        images = "".join(
            f'<img alt="{html.escape(n)}" src="data:image/png;base64,{base64.b64encode(png).decode()}">'
            for n, png in plots.items()
        )
        parts.append(f"<h2>Plots</h2><div class='plots'>{images}</div>")
    failure_ns = _failure_time_ns(contents, analysis)
    if failure_ns is not None:
        full, previews = frames_around(contents, failure_ns)
        ticks = _tick_lookup(contents)
        epoch = _epoch_ns(contents)
        label = "the failure" if analysis.get("failed_leaf") or analysis["failures"] else "the end of the log"
        if full or previews:
            parts.append(
                f"<h2>Frames around {label} (sim t = {(failure_ns - epoch) / NS_PER_S:.2f} s)</h2>"
                "<div class='frames'>"
            )
            parts.extend(_figure(m, ticks, full=True, epoch_ns=epoch) for m in full)
            parts.append("<br>")
            parts.extend(_figure(m, ticks, full=False, epoch_ns=epoch) for m in previews)
            parts.append("</div>")
    final_tick = _final_tick(analysis)
    if final_tick is not None:
        state = state_at_tick(contents, final_tick)
        parts.append(f"<h2>The tree at tick {final_tick}</h2><pre>{html.escape(state['text'])}</pre>")
    if analysis["failures"]:
        rows = [
            [
                f.get("tick"),
                f.get("leaf"),
                f.get("reason"),
                f.get("message"),
                ", ".join(f.get("handled_by", [])),
            ]
            for f in analysis["failures"]
        ]
        parts.append("<h2>Failures</h2>" + _table(rows, ["tick", "leaf", "reason", "message", "handled by"]))
    warnings = [p for p in contents.payloads("/log") if int(p.get("level", 0)) >= 3]
    if warnings:
        rows = [
            [_log_time(p), LOG_LEVEL_NAMES.get(int(p["level"]), "?"), p.get("name"), p.get("message")]
            for p in warnings
        ]
        parts.append(
            "<h2>Warnings and errors</h2>" + _table(rows[-50:], ["t (s)", "level", "from", "message"])
        )
    if contents.metadata:
        rows = [
            [n, k, v if len(v) < 200 else v[:200] + "..."]
            for n, d in contents.metadata.items()
            for k, v in d.items()
        ]
        parts.append("<h2>Metadata</h2>" + _table(rows, ["record", "key", "value"]))
    parts.append("</body></html>")
    return "\n".join(parts)


def _log_time(payload: dict[str, Any]) -> str:
    stamp = payload.get("timestamp", {})
    return f"{stamp.get('sec', 0) + stamp.get('nsec', 0) / NS_PER_S:.2f}"


def _final_tick(analysis: dict[str, Any]) -> int | None:
    """The tick to show the tree at: the final failure's, else the last one logged."""
    if analysis.get("outcome") != "success" and analysis["failures"]:
        leaf = analysis.get("failed_leaf")
        matching = [f for f in analysis["failures"] if f.get("leaf") == leaf] or analysis["failures"]
        return int(matching[-1].get("tick", 0))
    last = analysis.get("last_tick")
    return int(last) if last is not None else None


def write_report(contents: LogContents, out_path: str | os.PathLike[str]) -> Path:
    """Write the self-contained HTML report of a log to `out_path` and return its path."""
    path = Path(out_path)
    if path.parent != Path():
        path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render_report(contents), encoding="utf-8")
    _log.info("wrote report %s (%d bytes)", path, path.stat().st_size)
    return path
