"""Test helpers for the log: an example payload per topic, and a synthetic run written as a real log.

For tests only (this package's and the CLI's replay tests); runtime code never imports it.
The synthetic run is a small, deterministic stand-in for a real one: the paper's stages with
their published durations, controllers converging per period, a fine-centre feature match that
fails once and is retried, and, on request, a final failure or a crash (no summary, no footer).
"""

from __future__ import annotations

import itertools
import json
import math
import os
from dataclasses import dataclass
from typing import IO, Any

import numpy as np

from logs.recorder import Recorder

NS_PER_S = 1_000_000_000

EXAMPLE_PAYLOADS: dict[str, dict[str, Any]] = {
    "/tree/structure": {
        "tick": 0,
        "root_id": "1",
        "nodes": [
            {"id": "1", "name": "Assembly", "type": "Sequence", "parent": None, "children": ["2"]},
            {"id": "2", "name": "FocusOnA", "type": "WaitFocus", "parent": "1", "children": []},
        ],
    },
    "/tree/tick": {
        "tick": 12,
        "sim_time_ns": 1_200_000_000,
        "wall_time_ns": 1_765_000_000_000_000_000,
        "wall_duration_ns": 84_000,
        "root_status": "RUNNING",
        "tip": "FocusOnA",
        "tip_id": "2",
        "nodes": [
            {"id": "1", "name": "Assembly", "status": "RUNNING", "feedback": "", "reason": ""},
            {"id": "2", "name": "FocusOnA", "status": "RUNNING", "feedback": "z step 3 of 20", "reason": ""},
        ],
    },
    "/blackboard": {
        "tick": 12,
        "changes": [
            {"key": "/a/center_px", "old": None, "new": [640.2, 511.8], "writer": "FindCentreA"},
        ],
    },
    "/cell/state": {
        "tick": 0,
        "source": "ready",
        "target": "running",
        "event": "start",
        "reason": "operator",
    },
    "/controller": {
        "tick": 40,
        "controller": "attitude",
        "period": 3,
        "error": [0.42, -0.17],
        "output": [0.034, -0.014],
        "unit": "deg",
        "in_tolerance": False,
        "settled_count": 0,
        "mean_step": False,
    },
    "/perception": {
        "tick": 20,
        "leaf": "FindCentreA",
        "kind": "circle",
        "ok": True,
        "reason": "",
        "result": {"center_px": [640.2, 511.8], "radius_px": 142.9},
        "quality": {"residual_px": 0.31, "inlier_share": 0.97},
    },
    "/device": {"tick": 21, "device": "W1", "command": "move_to", "args": {"x_mm": 1.25, "y_mm": -0.5}},
    "/failure": {
        "tick": 90,
        "leaf": "FineCentre",
        "leaf_id": "14",
        "reason": "match_ambiguous",
        "message": "second peak ratio 0.93 > 0.8",
        "handled_by": ["RetryFineCentre"],
    },
    "/stage": {"tick": 1, "stage": "attitude_measure", "event": "start", "sim_time_ns": 100_000_000},
    "/sim/truth": {
        "tick": 90,
        "center_um": 4.1,
        "depth_um": None,
        "attitude_deg": 0.12,
        "collisions": 0,
        "released_uncured": False,
        "bonded": False,
        "a_rel_b_um": [4.0, 0.9, 112.0],
    },
    "/run/summary": {
        "outcome": "success",
        "reason": "",
        "failed_leaf": None,
        "ticks": 2000,
        "sim_time_s": 271.3,
        "wall_time_s": 4.2,
        "stages": {"attitude_measure": 52.0, "attitude_servo": 12.0},
        "measured": {"center_um": 1.2},
        "truth": {"center_um": 1.9, "depth_um": 0.8, "attitude_deg": 0.11},
        "seed": 7,
    },
    "/log": {
        "timestamp": {"sec": 1, "nsec": 200_000_000},
        "level": 3,
        "message": "light level dropped 12 %",
        "name": "devices.sim",
        "file": "devices/sim/camera.py",
        "line": 88,
    },
}

# The synthetic run's stages: (name, sim seconds, leaf names), in order; durations are the paper's.
SYNTHETIC_STAGES: list[tuple[str, float, list[str]]] = [
    ("attitude_measure", 53.0, ["FocusOnA", "FindCentreA", "MeasureP1P3"]),
    ("attitude_servo", 13.0, ["ServoAttitude"]),
    ("b_measure", 58.0, ["FindCentreB"]),
    ("coarse", 10.0, ["CoarseXY", "CoarseZ"]),
    ("refocus", 18.0, ["RefocusAB"]),
    ("fine_centre", 11.0, ["FineCentre"]),
    ("p2_measure", 35.0, ["MeasureP2"]),
    ("fine_depth", 14.0, ["FineDepth"]),
    ("bond", 12.0, ["CureGlue", "ReleaseVacuum", "LiftSucker"]),
]
_CONTROLLERS = {"attitude_servo": ("attitude", "deg", 0.8), "fine_centre": ("centre", "um", 0.9)}
_CONTROLLERS["fine_depth"] = ("depth", "um", 1.1)


@dataclass(frozen=True)
class SyntheticRun:
    """What `write_synthetic_run` wrote, for tests to compare an analysis with."""

    ticks: int
    sim_time_s: float
    outcome: str  # "success" | "failed" | "incomplete" (crash: no summary)
    failed_leaf: str | None
    failures: int
    retries: int
    stages_s: dict[str, float]


def _structure() -> tuple[dict[str, Any], dict[str, str]]:
    """The synthetic tree and a leaf-name -> id map. Ids are strings, as py_trees' UUIDs would be."""
    nodes: list[dict[str, Any]] = [{"id": "0", "name": "Assembly", "type": "Sequence", "parent": None}]
    children: dict[str, list[str]] = {"0": []}
    ids: dict[str, str] = {"Assembly": "0"}
    for stage, _, leaves in SYNTHETIC_STAGES:
        stage_id = str(len(nodes))
        nodes.append({"id": stage_id, "name": stage, "type": "Sequence", "parent": "0"})
        children["0"].append(stage_id)
        children[stage_id] = []
        ids[stage] = stage_id
        for leaf in leaves:
            parent = stage_id
            if leaf == "FineCentre":
                retry_id = str(len(nodes))
                nodes.append({"id": retry_id, "name": "RetryFineCentre", "type": "Retry", "parent": stage_id})
                children[stage_id].append(retry_id)
                children[retry_id] = []
                ids["RetryFineCentre"] = retry_id
                parent = retry_id
            leaf_id = str(len(nodes))
            nodes.append({"id": leaf_id, "name": leaf, "type": "Action", "parent": parent})
            children[parent].append(leaf_id)
            children[leaf_id] = []
            ids[leaf] = leaf_id
    for node in nodes:
        node["children"] = children[node["id"]]
    return {"tick": 0, "root_id": "0", "nodes": nodes}, ids


def _frame(tick: int, rows: int = 64, cols: int = 80) -> np.ndarray:
    """A small synthetic top-view frame: a bright ring whose centre drifts with the tick."""
    yy, xx = np.mgrid[0:rows, 0:cols]
    cx, cy = cols / 2 + 5 * math.sin(tick / 7), rows / 2
    r = np.hypot(xx - cx, yy - cy)
    return np.where((r > 10) & (r < 20), 200, 40).astype(np.uint8)


def write_synthetic_run(
    target: str | os.PathLike[str] | IO[bytes],
    *,
    ticks_per_stage: int = 20,
    final_failure: bool = False,
    crash_after_stage: str | None = None,
    seed: int = 7,
    wall_step_ns: int = 20_000_000,
) -> SyntheticRun:
    """Write a synthetic microcell run to `target` and describe what was written.

    Fine centre fails once (match_ambiguous) and is retried. `final_failure` makes its retry give
    up at the third failure (outcome "failed"); `crash_after_stage` stops writing after that stage
    without a summary and without finishing the file (outcome "incomplete"), as a crash would.
    The recorder's wall clock advances `wall_step_ns` per reading (one per message), so the
    default flushes a chunk every 50 messages: enough chunks to test truncation on.
    """
    structure, ids = _structure()
    recorder = Recorder(target, wall_time_ns=itertools.count(0, wall_step_ns).__next__)
    recorder.metadata("microcell", {"version": "0.1.0", "seed": str(seed), "git_revision": "synthetic"})
    recorder.metadata("config", {"config": json.dumps({"seed": seed, "trials": 1})})
    recorder.metadata("calibration", {"dx_mm": "-12.0", "dy_mm": "3.0"})
    recorder.attachment("config.toml", "application/toml", b"seed = %d\n" % seed)
    recorder.write(
        "/cell/state", {"tick": 0, "source": "idle", "target": "running", "event": "start", "reason": ""}, 0
    )
    recorder.write("/tree/structure", structure, 0)
    tick, time_ns, failures, retries = 0, 0, 0, 0
    stages_s: dict[str, float] = {}
    failed_leaf: str | None = None
    statuses: dict[str, str] = {}

    def tick_message(visited: list[tuple[str, str, str, str]], root_status: str) -> None:
        nonlocal tick
        tick += 1
        nodes = [{"id": ids[n], "name": n, "status": s, "feedback": f, "reason": r} for n, s, f, r in visited]
        statuses.update({n: s for n, s, _, _ in visited})
        tip = visited[-1][0]
        payload = {
            "tick": tick,
            "sim_time_ns": time_ns,
            "wall_time_ns": 1_765_000_000_000_000_000 + tick * 1_000_000,
            "wall_duration_ns": 50_000,
            "root_status": root_status,
            "tip": tip,
            "tip_id": ids[tip],
            "nodes": nodes,
        }
        recorder.write("/tree/tick", payload, time_ns)

    for stage, duration_s, leaves in SYNTHETIC_STAGES:
        dt_ns = round(duration_s * NS_PER_S / ticks_per_stage)
        recorder.write(
            "/stage", {"tick": tick + 1, "stage": stage, "event": "start", "sim_time_ns": time_ns}, time_ns
        )
        start_ns = time_ns
        previous_leaf: str | None = None
        for step in range(ticks_per_stage):
            leaf = leaves[min(step * len(leaves) // ticks_per_stage, len(leaves) - 1)]
            status, reason, feedback = "RUNNING", "", f"{leaf} step {step}"
            path = [("Assembly", "RUNNING", "", ""), (stage, "RUNNING", "", "")]
            if previous_leaf not in (None, leaf):
                path.append((previous_leaf, "SUCCESS", "done", ""))
            previous_leaf = leaf
            if step == ticks_per_stage - 1:
                # the stage's last tick: its last leaf and the stage itself finish
                path[1] = (stage, "SUCCESS", "", "")
                status, feedback = "SUCCESS", "done"
            if leaf == "FineCentre":
                path.append(("RetryFineCentre", "RUNNING", "", ""))
                fails_now = step in (3, 6, 9) if final_failure else step == 3
                if fails_now:
                    failures += 1
                    status, reason, feedback = "FAILURE", "match_ambiguous", "second peak ratio 0.93"
                    gives_up = final_failure and step == 9
                    recorder.write(
                        "/failure",
                        {
                            "tick": tick + 1,
                            "leaf": leaf,
                            "leaf_id": ids[leaf],
                            "reason": reason,
                            "message": "second peak ratio 0.93 > 0.8",
                            "handled_by": [] if gives_up else ["RetryFineCentre"],
                        },
                        time_ns,
                    )
                    recorder.frame("top", _frame(tick), time_ns, full=True, reason=f"used_by:{leaf}")
                    if gives_up:
                        path = [
                            ("Assembly", "FAILURE", "", ""),
                            (stage, "FAILURE", "", ""),
                            ("RetryFineCentre", "FAILURE", "gave up after 3 failures", "retries_exhausted"),
                        ]
                        path.append((leaf, status, feedback, reason))
                        tick_message(path, "FAILURE")
                        failed_leaf = leaf
                        break
                    retries += 1
            path.append((leaf, status, feedback, reason))
            if step % 4 == 0:
                recorder.frame("top", _frame(tick), time_ns)
            if stage in _CONTROLLERS:
                name, unit, _ = _CONTROLLERS[stage]
                error = 2.0 * math.exp(-step / 4)
                recorder.write(
                    "/controller",
                    {
                        "tick": tick + 1,
                        "controller": name,
                        "period": step,
                        "error": [error, -0.5 * error] if name != "depth" else [error],
                        "output": [0.1 * error, -0.05 * error] if name != "depth" else [0.1 * error],
                        "unit": unit,
                        "in_tolerance": error < 0.3,
                        "settled_count": max(0, step - 8),
                    },
                    time_ns,
                )
            truth = {
                "tick": tick + 1,
                "center_um": 25.0 * math.exp(-step / 5),
                "depth_um": 100.0 - step,
                "attitude_deg": 0.1,
                "collisions": 0,
                "released_uncured": False,
                "bonded": False,
                "a_rel_b_um": [
                    25.0 * math.exp(-tick / 40),
                    7.0 * math.exp(-tick / 40),
                    3000.0 / (1 + tick / 10),
                ],
            }
            recorder.write("/sim/truth", truth, time_ns)
            if step == 0:
                change = {"key": f"/{stage}/started", "old": None, "new": True, "writer": leaf}
                recorder.write("/blackboard", {"tick": tick + 1, "changes": [change]}, time_ns)
            tick_message(path, "RUNNING")
            time_ns += dt_ns
        if failed_leaf is not None:
            stages_s[stage] = (time_ns - start_ns) / NS_PER_S
            recorder.write(
                "/stage", {"tick": tick, "stage": stage, "event": "end", "sim_time_ns": time_ns}, time_ns
            )
            break
        stages_s[stage] = (time_ns - start_ns) / NS_PER_S
        recorder.write(
            "/stage", {"tick": tick, "stage": stage, "event": "end", "sim_time_ns": time_ns}, time_ns
        )
        if stage == crash_after_stage:
            # A crash: what was flushed is on disk, the rest (summary, index, footer) never comes.
            recorder.flush()
            recorder._simulate_crash()
            return SyntheticRun(tick, time_ns / NS_PER_S, "incomplete", None, failures, retries, stages_s)

    outcome = "failed" if failed_leaf else "success"
    recorder.write(
        "/cell/state",
        {
            "tick": tick,
            "source": "running",
            "target": "failed" if failed_leaf else "completed",
            "event": "finish",
            "reason": "match_ambiguous" if failed_leaf else "",
        },
        time_ns,
    )
    recorder.log("ERROR" if failed_leaf else "INFO", f"run {outcome}", time_ns, name="cell.runner")
    recorder.write(
        "/run/summary",
        {
            "outcome": outcome,
            "reason": "match_ambiguous" if failed_leaf else "",
            "failed_leaf": failed_leaf,
            "ticks": tick,
            "sim_time_s": time_ns / NS_PER_S,
            "wall_time_s": tick * 0.001,
            "stages": stages_s,
            "measured": {"center_um": 1.0},
            "truth": {"center_um": 1.5, "depth_um": 0.7, "attitude_deg": 0.1},
            "seed": seed,
        },
        time_ns,
    )
    recorder.close()
    return SyntheticRun(tick, time_ns / NS_PER_S, outcome, failed_leaf, failures, retries, stages_s)
