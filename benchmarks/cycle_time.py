"""Where the simulated cycle time goes, stage by stage and cause by cause, next to the paper's figures.

Run from the repository root:  python benchmarks/cycle_time.py [--trials 20] [--seed 2026] [--profile paper]
                                   [--world paper|ideal] [--workers 2]

Each trial is a whole `cell run` (in-process, the runner unchanged) whose devices are wrapped by recorders:
every second of simulated time inside a stage is given to the first of these causes that covers it:
the UV cure (lamp on), stage travel at cruise speed (distance / speed, as a rigid stage would take),
acceleration and settling (the rest of a move until the stage reports on target), LTMI readings (trigger to
ready), camera exposures (trigger to ready); what no device covers is the controller's own time: the control
periods' timers and the tick period (0.1 s: a leaf sees an event at the next tick). Nothing is padded: each
cause is a modelled device or controller delay.

Prints the table (Markdown) and writes benchmarks/results/cycle_time-<world>-<profile>.json.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import platform
import statistics
import sys
import tempfile
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cell.campaign_plan import trial_seeds  # noqa: E402
from cell.config import CellConfig  # noqa: E402
from cell.runner import Run  # noqa: E402
from devices.clock import NS_PER_S, Clock  # noqa: E402

CAUSES = ("cure", "travel", "acceleration and settling", "LTMI readings", "camera exposures", "controller")
"""In priority order: a second covered by several causes is given to the first."""

PAPER_STAGE_S = {
    "attitude_measure": 53.0, "attitude_servo": 13.0, "b_measure": 58.0, "coarse": 10.0, "refocus": 18.0,
    "fine_centre": 11.0, "p2_measure": 35.0, "fine_depth": 14.0,
}
"""The paper's stage times (section V.B): A's attitude 53 s, B's attitude servo 13 s, B's coordinates 58 s,
coarse alignment 10 s, focusing on A and B before the fine alignment 18 s, centre fine alignment 11 s,
guiding the LTMI to P2' 35 s, depth alignment 14 s; about 276 s in all, sensor preparation included."""
PAPER_TOTAL_S = 276.0

Interval = tuple[int, int, str]


class _Recorder:
    """Busy intervals (t0_ns, t1_ns, cause) of the devices, in run time."""

    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        self.intervals: list[Interval] = []

    def add(self, t0_ns: int, t1_ns: int, cause: str) -> None:
        if t1_ns > t0_ns:
            self.intervals.append((t0_ns, t1_ns, cause))


class _Proxy:
    """A device with some calls recorded; everything else passes through."""

    def __init__(self, device: Any, recorder: _Recorder) -> None:
        self._device = device
        self._rec = recorder

    def __getattr__(self, name: str) -> Any:
        return getattr(self._device, name)


class _TimedExposure(_Proxy):
    """A camera or the LTMI: trigger to ready is an exposure (a reading)."""

    def __init__(self, device: Any, recorder: _Recorder, cause: str, ready: str) -> None:
        super().__init__(device, recorder)
        self._cause, self._ready = cause, ready
        self._since: int | None = None

    def trigger(self) -> None:
        self._device.trigger()
        self._since = self._rec.clock.now_ns()

    def _poll(self) -> bool:
        ready = bool(getattr(self._device, self._ready)())
        if ready and self._since is not None:
            duration_ns = self._exposure_ns()
            self._rec.add(self._since, self._since + duration_ns, self._cause)
            self._since = None
        return ready

    def _exposure_ns(self) -> int:
        for name in ("_frame_ns", "_reading_ns"):  # the simulated devices' own exposure and reading times
            value = getattr(self._device, name, None)
            if isinstance(value, int):
                return value
        return self._rec.clock.now_ns() - (self._since or 0)

    def frame_ready(self) -> bool:
        return self._poll()

    def reading_ready(self) -> bool:
        return self._poll()


class _TimedStage(_Proxy):
    """A stage: a move's rigid travel time (distance / speed of the slowest axis) is travel; the rest of the
    time until the stage reports on target is acceleration and settling."""

    def __init__(self, device: Any, recorder: _Recorder, speeds: dict[str, float]) -> None:
        super().__init__(device, recorder)
        self._speeds = speeds
        self._move: tuple[int, float] | None = None  # (commanded at ns, rigid travel s)

    def move_to(self, targets: Mapping[str, float]) -> None:
        before = self._device.position()
        self._close(self._rec.clock.now_ns())
        self._device.move_to(targets)
        travel_s = max((abs(float(v) - before[a]) / self._speeds[a] for a, v in targets.items()), default=0.0)
        self._move = (self._rec.clock.now_ns(), travel_s)

    def is_moving(self) -> bool:
        moving = bool(self._device.is_moving())
        if not moving:
            self._close(self._end_ns())
        return moving

    def stop(self) -> None:
        self._close(self._rec.clock.now_ns())
        self._device.stop()

    def _end_ns(self) -> int:
        end = getattr(self._device, "on_target_ns", None)  # the simulated stage knows when it got there
        if callable(end):
            value = end()
            if value is not None:
                return int(value)
        # The simulated stage's own record of its moves (devices.sim.stages): with the motion errors, when each
        # axis reported on target; rigid, when each axis's move ended.
        moves = getattr(self._device, "_moves", None)
        if getattr(self._device, "_motion", None) is not None and isinstance(moves, dict) and moves:
            return max(int(move.settled_ns) for move in moves.values())
        segments = getattr(self._device, "_segments", None)
        if isinstance(segments, dict) and segments:
            return max(int(segment.end_ns()) for segment in segments.values())
        return self._rec.clock.now_ns()

    def _close(self, end_ns: int) -> None:
        if self._move is None:
            return
        t0, travel_s = self._move
        self._move = None
        end_ns = max(t0, min(end_ns, self._rec.clock.now_ns()))
        cruise_end = min(end_ns, t0 + round(travel_s * NS_PER_S))
        self._rec.add(t0, cruise_end, "travel")
        self._rec.add(cruise_end, end_ns, "acceleration and settling")


class _TimedUv(_Proxy):
    def __init__(self, device: Any, recorder: _Recorder) -> None:
        super().__init__(device, recorder)
        self._since: int | None = None

    def uv_on(self) -> None:
        self._device.uv_on()
        if self._since is None:
            self._since = self._rec.clock.now_ns()

    def uv_off(self) -> None:
        self._device.uv_off()
        if self._since is not None:
            self._rec.add(self._since, self._rec.clock.now_ns(), "cure")
            self._since = None


def _speeds(config: CellConfig, name: str) -> dict[str, float]:
    stage = getattr(config.sim, name)
    return {axis: cfg.speed_per_s for axis, cfg in stage.axes().items()}


class TimedRun(Run):
    """A run whose devices record their busy intervals, and whose stages' windows are kept."""

    def _assemble(self, supervisor: Any) -> Any:
        self.recorder = _Recorder(self.clock)
        d, rec = self.devices, self.recorder
        self.devices = replace(
            d,
            w1=_TimedStage(d.w1, rec, _speeds(self.config, "w1")),
            w4=_TimedStage(d.w4, rec, _speeds(self.config, "w4")),
            w5=_TimedStage(d.w5, rec, _speeds(self.config, "w5")),
            c1=_TimedExposure(d.c1, rec, "camera exposures", "frame_ready"),
            c2=_TimedExposure(d.c2, rec, "camera exposures", "frame_ready"),
            c3=_TimedExposure(d.c3, rec, "camera exposures", "frame_ready"),
            ltmi=_TimedExposure(d.ltmi, rec, "LTMI readings", "reading_ready"),
            uv=_TimedUv(d.uv, rec),
        )
        self.windows: list[tuple[str, int, int]] = []
        return super()._assemble(supervisor)

    def _note_stage(self, payload: dict[str, Any]) -> None:
        name, now = payload["stage"], self.clock.now_ns()
        if payload["event"] != "start" and name in self.stage_start_ns:
            self.windows.append((name, self.stage_start_ns[name], now))
        super()._note_stage(payload)


def attribute(windows: list[tuple[str, int, int]], intervals: list[Interval]) -> dict[str, dict[str, float]]:
    """Seconds per cause in each stage: a time grid of 1 ms, each instant to the first cause covering it."""
    out: dict[str, dict[str, float]] = {}
    rank = {cause: i for i, cause in enumerate(CAUSES)}
    for name, t0, t1 in windows:
        n = max(1, (t1 - t0) // 1_000_000)
        best = np.full(n, rank["controller"], dtype=np.int8)
        for a, b, cause in intervals:
            lo, hi = max(a, t0), min(b, t1)
            if hi <= lo:
                continue
            i0, i1 = (lo - t0) // 1_000_000, -(-(hi - t0) // 1_000_000)
            np.minimum(best[i0:i1], rank[cause], out=best[i0:i1])
        counts = np.bincount(best, minlength=len(CAUSES)) / 1000.0
        stage = out.setdefault(name, dict.fromkeys(CAUSES, 0.0))
        for cause, seconds in zip(CAUSES, counts, strict=True):
            stage[cause] += float(seconds)
    return out


def one_trial(args: tuple[dict[str, Any], int]) -> dict[str, Any]:
    config_data, seed = args
    config = CellConfig.model_validate(config_data)
    with tempfile.TemporaryDirectory() as folder:
        run = TimedRun(config, seed, Path(folder) / "run.mcap")
        result = run.execute()
    return {"seed": seed, "outcome": result.outcome, "cycle_time_s": result.cycle_time_s,
            "sim_time_s": result.sim_time_s, "stages": result.stages,
            "causes": attribute(run.windows, run.recorder.intervals)}


def summarise(trials: list[dict[str, Any]]) -> dict[str, Any]:
    # Each stage's mean over the trials that ran it to its end (an aborted trial has no later stages).
    stages: dict[str, dict[str, float]] = {}
    ran: dict[str, int] = {}
    for trial in trials:
        for name, causes in trial["causes"].items():
            total = stages.setdefault(name, dict.fromkeys(CAUSES, 0.0))
            ran[name] = ran.get(name, 0) + 1
            for cause, seconds in causes.items():
                total[cause] += seconds
    stages = {name: {cause: seconds / ran[name] for cause, seconds in causes.items()}
              for name, causes in stages.items()}
    cycle = [t["cycle_time_s"] for t in trials if t["cycle_time_s"] is not None]
    return {
        "trials": len(trials), "successes": sum(t["outcome"] == "success" for t in trials),
        "cycle_time_s_mean": statistics.fmean(cycle) if cycle else None,
        "sim_time_s_mean": statistics.fmean(t["sim_time_s"] for t in trials),
        "stages": {name: {"mean_s": sum(c.values()), "trials": ran[name], **c} for name, c in stages.items()},
    }


def table(summary: dict[str, Any]) -> str:
    head = "| stage | the paper s | this cell s (trials) | " + " | ".join(CAUSES) + " |"
    lines = [head, "| --- " * (3 + len(CAUSES)) + "|"]
    for name, row in summary["stages"].items():
        paper = PAPER_STAGE_S.get(name)
        cells = [name, f"{paper:g}" if paper else "-", f"{row['mean_s']:.1f} ({row['trials']})",
                 *(f"{row[c]:.1f}" for c in CAUSES)]
        lines.append("| " + " | ".join(cells) + " |")
    before_release = [row for name, row in summary["stages"].items() if name != "verify"]
    totals = [sum(row[c] for row in before_release) for c in CAUSES]
    cycle = summary["cycle_time_s_mean"]
    cycle_text = f"{cycle:.1f} (stages: {sum(totals):.1f})" if cycle else f"- (stages: {sum(totals):.1f})"
    lines.append(f"| cycle time to release (mean of the successes) | ~{PAPER_TOTAL_S:g} | {cycle_text} | "
                 + " | ".join(f"{t:.1f}" for t in totals) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--profile", choices=("paper", "optimised"), default="paper")
    parser.add_argument("--world", choices=("paper", "ideal"), default="paper")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    config = CellConfig.model_validate({"run": {"profile": args.profile}, "sim": {"world": args.world}})
    jobs = [(config.model_dump(mode="json"), seed) for seed in trial_seeds(args.seed, args.trials)]
    if args.workers > 1:
        with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
            trials = pool.map(one_trial, jobs)
    else:
        trials = [one_trial(job) for job in jobs]
    summary = summarise(trials)
    summary["meta"] = {"world": args.world, "profile": args.profile, "seed": args.seed,
                       "machine": f"{platform.machine()}, {os.cpu_count()} cores, CPython {platform.python_version()}"}
    print(table(summary))
    out = ROOT / "benchmarks" / "results" / f"cycle_time-{args.world}-{args.profile}.json"
    out.write_text(json.dumps({**summary, "per_trial": [{k: t[k] for k in ("seed", "outcome", "cycle_time_s")}
                                                        for t in trials]}, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
