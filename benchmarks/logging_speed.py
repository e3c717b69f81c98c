"""How much the MCAP log costs: tick throughput, share of a run's wall time, replay against a bare read.

    python benchmarks/logging_speed.py [--ticks N] [--seeds K] [--repeats R]

(a) A synthetic py_trees tree the size and shape of the assembly tree (82 nodes, 9 levels,
    sequences with memory, retries, a parallel, leaves that run a few ticks, some failing once with a
    reason) is ticked N times (default 20,000): bare, with the runner's VisitRecorder and /tree/tick
    payload, and with that payload written by the Recorder (zstd chunks, flushed every second) to a
    file. The root is ticked and the visits collected as cell/runner.py `Run._execute` does, and the
    payload built as `Run._after_tick` builds it; no images. BehaviourTree.tick() with the
    VisitRecorder as a visitor (the runner before commit 1003693) is timed for comparison.
(b) K default simulated runs (seeds 1..K) in this process, with every public Recorder method (and,
    separately, the runner's own logging helpers, which also build payloads and query the sim's truth)
    wrapped in timers: logging seconds / run seconds. The Recorder encodes frames on a worker thread:
    the time the run's thread spends in Recorder calls includes copying the frames, waiting for the
    worker when its queue is full, at each flush and at close; the encoding itself (JPEG previews,
    PNG frames) is timed on whichever thread runs it and reported apart.
(b') End to end, because a worker thread can also cost the run's thread outside the Recorder's calls
    (the GIL, a core shared with the rest of the machine): the same K runs without timers, each with the
    Recorder and with a do-nothing recorder in its place (the runner still builds every payload),
    interleaved, best of E (--e2e-repeats, default 3): 1 - (run without) / (run with), per seed.
(c) `cell replay FILE --json` on a default run's log against a bare read of the same file with the mcap
    library (iter_messages, no JSON decoding), both as whole processes, best of R (default 5).

Prints a table and writes benchmarks/results/logging_speed.json.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import py_trees
from py_trees.common import Status

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.source_state import source_state  # noqa: E402
from cell.config import CellConfig  # noqa: E402
from cell.ticklog import VisitRecorder  # noqa: E402
from logs.recorder import Recorder  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "logging_speed.json"
TARGET_TICKS_PER_S = 5_000.0
TARGET_LOG_SHARE = 0.10
TARGET_REPLAY_RATIO = 3.0
TICK_NS = 100_000_000  # the runner's 0.1 s tick of simulated time

BARE_READ = """\
import sys
from mcap.reader import make_reader
with open(sys.argv[1], "rb") as f:
    n = sum(1 for _ in make_reader(f).iter_messages())
print(n)
"""


# --- (a) a synthetic tree of the assembly tree's size ------------------------------------------


class Work(py_trees.behaviour.Behaviour):
    """A leaf that runs `ticks` ticks with a progress feedback, then succeeds (or fails once, with a reason)."""

    def __init__(self, name: str, ticks: int, *, fail_first: bool = False) -> None:
        super().__init__(name)
        self.ticks = ticks
        self.fail_first = fail_first
        self.count = 0
        self.attempts = 0
        self.reason = ""

    def initialise(self) -> None:
        self.count = 0
        self.attempts += 1
        self.reason = ""

    def update(self) -> Status:
        self.count += 1
        if self.count < self.ticks:
            self.feedback_message = f"step {self.count}/{self.ticks}"
            return Status.RUNNING
        if self.fail_first and self.attempts % 2 == 1:
            self.reason = "not_converged"
            self.feedback_message = "error 3.2 um above tolerance"
            return Status.FAILURE
        self.feedback_message = "done"
        return Status.SUCCESS


def synthetic_tree() -> py_trees.behaviour.Behaviour:
    """Root selector over an 8-stage assembly sequence and a safe-abort branch: 82 nodes, 9 levels."""
    Sequence, Retry = py_trees.composites.Sequence, py_trees.decorators.Retry

    def stage(i: int) -> py_trees.behaviour.Behaviour:
        loop = Sequence(f"Servo{i}", memory=True, children=[
            Work(f"Tick{i}", 1), Work(f"Grab{i}", 2), Work(f"Step{i}", 3, fail_first=i % 3 == 0)])
        if i == 2:  # one stage grabs two cameras in parallel, as the attitude servo does
            both = py_trees.composites.Parallel(
                f"Grab{i}Both", policy=py_trees.common.ParallelPolicy.SuccessOnAll(),
                children=[Retry(f"Retry[GrabFront{i}]", Work(f"GrabFront{i}", 2), 2), Work(f"GrabSide{i}", 3)])
            loop = Sequence(f"Servo{i}", memory=True, children=[Work(f"Tick{i}", 1), both, Work(f"Step{i}", 2)])
        if i == 5:  # and one reads its sensor under a retry of its own, as the depth servo does
            loop = Sequence(f"Servo{i}", memory=True, children=[
                Work(f"Tick{i}", 1), Retry(f"Retry[Read{i}]", Work(f"Read{i}", 2, fail_first=True), 3),
                Work(f"Step{i}", 3)])
        return Sequence(f"Stage[s{i}]", memory=True, children=[
            Work(f"Focus{i}", 4), Work(f"Find{i}", 2), Retry(f"Retry[Servo{i}]", loop, 3), Work(f"Check{i}", 1)])

    assembly = Sequence("Assembly", memory=True, children=[
        stage(0),
        Sequence("StageI", memory=True, children=[stage(1), stage(2)]),
        Sequence("StageII", memory=True, children=[stage(i) for i in range(3, 7)]),
        stage(7),
    ])
    safe_abort = Sequence("SafeAbort", memory=True, children=[Work("SafeStop", 2)])
    return py_trees.composites.Selector("Root", memory=True, children=[assembly, safe_abort])


def _depth(node: py_trees.behaviour.Behaviour) -> int:
    return 1 + max((_depth(child) for child in node.children), default=0)


def tick_payload(tick: int, root: py_trees.behaviour.Behaviour, visits: VisitRecorder, wall_ns: int) -> dict:
    """The /tree/tick payload as cell/runner.py Run._after_tick (with Run._emit's "tick") builds it."""
    tip = root.tip()
    return {"tick": tick, "sim_time_ns": tick * TICK_NS, "wall_time_ns": time.time_ns(),
            "wall_duration_ns": wall_ns, "root_status": root.status.name,
            "tip": tip.name if tip else None, "tip_id": str(tip.id) if tip else None,
            "nodes": visits.nodes()}


def tick_loop(mode: str, n_ticks: int, folder: Path) -> dict[str, Any]:
    """Tick a fresh synthetic tree `n_ticks` times and log as the runner does, or less, by `mode`:

    "bare": root.tick() only; "payload": + the VisitRecorder fed and the /tree/tick payload built;
    "logged": + Recorder.write of it; "logged_bt": the same through BehaviourTree.tick() with the
    VisitRecorder as a visitor (the runner before 1003693, which also walked the whole tree per tick).
    """
    py_trees.blackboard.Blackboard.clear()
    root = synthetic_tree()
    tree = py_trees.trees.BehaviourTree(root)
    visits = VisitRecorder()
    if mode == "logged_bt":
        tree.visitors.append(visits)
    tree.setup()
    epoch_ns = time.time_ns()
    path = folder / f"ticks-{mode}.mcap"
    visited = 0
    rec = Recorder(path) if mode.startswith("logged") else None
    start = time.perf_counter()
    for tick in range(1, n_ticks + 1):
        t0 = time.perf_counter_ns()
        if mode == "bare":
            for _ in root.tick():
                pass
            continue
        if mode == "logged_bt":
            tree.tick()
        else:  # as cell/runner.py Run._execute ticks the root
            visits.initialise()
            for node in root.tick():
                visits.run(node)
        payload = tick_payload(tick, root, visits, time.perf_counter_ns() - t0)
        visited += len(payload["nodes"])
        if rec is not None:
            rec.write("/tree/tick", payload, epoch_ns + tick * TICK_NS)
    if rec is not None:
        rec.close()
    elapsed = time.perf_counter() - start
    out = {"mode": mode, "ticks": n_ticks, "seconds": elapsed, "ticks_per_s": n_ticks / elapsed}
    if mode != "bare":
        out["mean_nodes_per_tick"] = visited / n_ticks
    if rec is not None:
        out["file_bytes"] = path.stat().st_size
        out["flushes"] = rec.flushes
    return out


def bench_ticks(n_ticks: int, repeats: int, folder: Path) -> dict[str, Any]:
    root = synthetic_tree()
    shape = {"nodes": sum(1 for _ in root.iterate()), "depth": _depth(root)}
    best: dict[str, dict[str, Any]] = {}
    for _ in range(repeats):
        for mode in ("bare", "payload", "logged", "logged_bt"):
            result = tick_loop(mode, n_ticks, folder)
            if mode not in best or result["seconds"] < best[mode]["seconds"]:
                best[mode] = result
    per_tick_us = {m: 1e6 / best[m]["ticks_per_s"] for m in best}
    return {
        "tree": shape, "repeats": repeats, **best,
        "us_per_tick": {"tick": per_tick_us["bare"], "visits_and_payload": per_tick_us["payload"] - per_tick_us["bare"],
                        "recorder_write": per_tick_us["logged"] - per_tick_us["payload"]},
        "target_ticks_per_s": TARGET_TICKS_PER_S,
        "meets_target": best["logged"]["ticks_per_s"] >= TARGET_TICKS_PER_S,
    }


# --- (b) logging's share of a run ----------------------------------------------------------------


class Timers:
    """Wall time spent in wrapped methods, outermost calls only (nested wrapped calls are not counted twice),
    on the main thread (`seconds`, `calls`) and on any other thread (`other_seconds`, `other_calls`)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self.other_seconds: dict[str, float] = {}
        self.other_calls: dict[str, int] = {}
        self._local = threading.local()

    def wrap(self, owner: Any, name: str) -> Callable[[], None]:
        original = getattr(owner, name)
        key = f"{getattr(owner, '__name__', owner)}.{name}"

        @functools.wraps(original)
        def timed(*args: Any, **kwargs: Any) -> Any:
            local = self._local
            if getattr(local, "depth", 0):
                return original(*args, **kwargs)
            local.depth = 1
            t0 = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                dt = time.perf_counter() - t0
                local.depth = 0
                main = threading.current_thread() is threading.main_thread()
                seconds, calls = (self.seconds, self.calls) if main else (self.other_seconds, self.other_calls)
                seconds[key] = seconds.get(key, 0.0) + dt
                calls[key] = calls.get(key, 0) + 1

        setattr(owner, name, timed)
        return lambda: setattr(owner, name, original)

    def total(self) -> float:
        """Seconds on the main thread (the run's)."""
        return sum(self.seconds.values())

    def other_total(self) -> float:
        return sum(self.other_seconds.values())

    def reset(self) -> None:
        for table in (self.seconds, self.calls, self.other_seconds, self.other_calls):
            table.clear()


RECORDER_METHODS = ("__init__", "write", "frame", "log", "metadata", "attachment", "flush", "flush_if_due", "close")
# Runner helpers that exist only for the log: payload building (visits, blackboard, failures), the
# /sim/truth query, frame bookkeeping; they include the Recorder calls they make.
RUNNER_METHODS = ("_after_tick", "_emit", "_emit_frame", "_write_metadata", "_dump_flight_recorder",
                  "_emit_truth", "_on_transition")


def bench_run_share(seeds: list[int], folder: Path) -> dict[str, Any]:
    from cell import runner
    from logs import images

    config = CellConfig()
    runner.run_assembly(config, 0, folder / "warmup.mcap")  # imports, caches, first-use costs
    recorder_timers, runner_timers, image_timers = Timers(), Timers(), Timers()
    undo = [recorder_timers.wrap(Recorder, name) for name in RECORDER_METHODS]
    undo += [image_timers.wrap(images, name) for name in ("preview_jpeg", "full_png")]
    undo += [runner_timers.wrap(runner.Run, name) for name in RUNNER_METHODS if hasattr(runner.Run, name)]
    runs = []
    try:
        for seed in seeds:
            recorder_timers.reset()
            runner_timers.reset()
            image_timers.reset()
            path = folder / f"seed{seed}.mcap"
            t0 = time.perf_counter()
            result = runner.run_assembly(config, seed, path)
            wall = time.perf_counter() - t0
            # encoding done on the run's thread is inside the Recorder's calls; on the worker it is not
            encoding = {**image_timers.seconds}
            for key, seconds in image_timers.other_seconds.items():
                encoding[key] = encoding.get(key, 0.0) + seconds
            calls = {**image_timers.calls}
            for key, count in image_timers.other_calls.items():
                calls[key] = calls.get(key, 0) + count
            runs.append({
                "seed": seed, "outcome": result.outcome, "ticks": result.ticks, "run_s": wall,
                "recorder_s": recorder_timers.total(), "recorder_share": recorder_timers.total() / wall,
                "recorder_by_method_s": {k: round(v, 4) for k, v in sorted(recorder_timers.seconds.items())},
                "recorder_calls": dict(sorted(recorder_timers.calls.items())),
                "image_encoding_s": {k.split(".")[-1]: round(v, 4) for k, v in encoding.items()},
                "image_encoding_off_run_thread_s": round(image_timers.other_total(), 4),
                "image_calls": {k.split(".")[-1]: v for k, v in calls.items()},
                "recorder_without_images_share": (recorder_timers.total() - image_timers.total()) / wall,
                "runner_logging_s": runner_timers.total(),
                "runner_logging_share": runner_timers.total() / wall,
                "file_bytes": path.stat().st_size,
            })
    finally:
        for restore in undo:
            restore()
    shares = [r["recorder_share"] for r in runs]
    broad = [r["runner_logging_share"] for r in runs]
    frame_s = sum(r["recorder_by_method_s"].get("Recorder.frame", 0.0) for r in runs)
    encode_s = {name: sum(r["image_encoding_s"].get(name, 0.0) for r in runs) for name in ("preview_jpeg", "full_png")}
    run_s = sum(r["run_s"] for r in runs)
    total_s = sum(r["recorder_s"] for r in runs)
    off_thread_s = sum(r["image_encoding_off_run_thread_s"] for r in runs)
    return {
        "runs": runs,
        "recorder_share": {"mean": statistics.mean(shares), "max": max(shares)},
        "image_encoding_off_run_thread_share": off_thread_s / run_s,
        "runner_logging_share": {"mean": statistics.mean(broad), "max": max(broad)},
        "frame_part_of_recorder": frame_s / total_s if total_s else 0.0,
        "image_encoding_share": {name: seconds / run_s for name, seconds in encode_s.items()},
        "recorder_without_images_share": {"mean": statistics.mean(r["recorder_without_images_share"] for r in runs),
                                          "max": max(r["recorder_without_images_share"] for r in runs)},
        "target_share": TARGET_LOG_SHARE,
        "meets_target": max(shares) < TARGET_LOG_SHARE,
    }


class NullRecorder:
    """Takes every Recorder call and does nothing: a run's wall time without the log (payloads still built)."""

    closed = False

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        pass

    def __enter__(self) -> NullRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        pass

    def _ignore(self, *args: Any, **kwargs: Any) -> None:
        pass

    write = frame = log = metadata = attachment = flush = close = _ignore

    def flush_if_due(self) -> bool:
        return False


def bench_run_cost(seeds: list[int], repeats: int, folder: Path) -> dict[str, Any]:
    """(b'): each seed run with the Recorder and with NullRecorder, alternately, `repeats` times; best of each."""
    from cell import runner

    config = CellConfig()
    real = runner.Recorder
    walls: dict[str, dict[int, list[float]]] = {"logged": {s: [] for s in seeds}, "unlogged": {s: [] for s in seeds}}
    runner.run_assembly(config, 0, folder / "warmup.mcap")
    try:
        for rep in range(repeats):
            for seed in seeds:
                # alternate which goes first, so a slow spell of the machine does not always hit the same one
                for variant in (("logged", "unlogged") if (rep + seed) % 2 == 0 else ("unlogged", "logged")):
                    runner.Recorder = real if variant == "logged" else NullRecorder
                    t0 = time.perf_counter()
                    runner.run_assembly(config, seed, folder / f"e2e-{variant}.mcap")
                    walls[variant][seed].append(time.perf_counter() - t0)
    finally:
        runner.Recorder = real
    per_seed = [{"seed": s, "logged_s": min(walls["logged"][s]), "unlogged_s": min(walls["unlogged"][s]),
                 "share": 1.0 - min(walls["unlogged"][s]) / min(walls["logged"][s]),
                 "logged_all_s": walls["logged"][s], "unlogged_all_s": walls["unlogged"][s]} for s in seeds]
    shares = [r["share"] for r in per_seed]
    return {"repeats": repeats, "runs": per_seed, "share": {"mean": statistics.mean(shares), "max": max(shares)},
            "target_share": TARGET_LOG_SHARE}


# --- (c) replay against a bare read --------------------------------------------------------------


def _best_wall(cmd: list[str], repeats: int) -> tuple[float, list[float]]:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        done = subprocess.run(cmd, capture_output=True, check=False)
        times.append(time.perf_counter() - t0)
        if done.returncode != 0:
            raise RuntimeError(f"{cmd} exited {done.returncode}: {done.stderr.decode()[-2000:]}")
    return min(times), times


def _cell_command() -> list[str]:
    script = Path(sys.executable).parent / "cell"
    return [str(script)] if script.exists() else [sys.executable, "-m", "cell.cli"]


def bench_replay(log: Path, repeats: int, folder: Path) -> dict[str, Any]:
    from logs.reader import read_log
    from logs.replay import analyse

    bare_script = folder / "bare_read.py"
    bare_script.write_text(BARE_READ)
    replay_s, replay_all = _best_wall([*_cell_command(), "replay", str(log), "--json"], repeats)
    bare_s, bare_all = _best_wall([sys.executable, str(bare_script), str(log)], repeats)
    python_s, _ = _best_wall([sys.executable, "-c", "pass"], repeats)
    imports_s, _ = _best_wall([sys.executable, "-c", "import cell.cli, logs.reader, logs.replay, mcap.reader"],
                              repeats)
    # where replay's time goes, in this process (imports already done)
    t0 = time.perf_counter()
    contents = read_log(log)
    t1 = time.perf_counter()
    analysis = analyse(contents)
    t2 = time.perf_counter()
    json.dumps(analysis, indent=2, default=str)
    t3 = time.perf_counter()
    return {
        "log": {"bytes": log.stat().st_size, "messages": len(contents.messages)},
        "replay_s": replay_s, "bare_read_s": bare_s, "ratio": replay_s / bare_s,
        "replay_all_s": replay_all, "bare_read_all_s": bare_all,
        "python_startup_s": python_s, "replay_imports_s": imports_s,
        "in_process_s": {"read_log": t1 - t0, "analyse": t2 - t1, "json_dump": t3 - t2},
        "target_ratio": TARGET_REPLAY_RATIO,
        "meets_target": replay_s / bare_s <= TARGET_REPLAY_RATIO,
    }


# --- main --------------------------------------------------------------------------------------------


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=20_000)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=5, help="best of R for the replay timings")
    parser.add_argument("--tick-repeats", type=int, default=3, help="best of R for the tick loops")
    parser.add_argument("--e2e-repeats", type=int, default=3,
                        help="best of E for the runs with and without the Recorder (b'); 0 skips them")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="logging_speed-") as tmp:
        folder = Path(tmp)
        ticks = bench_ticks(args.ticks, args.tick_repeats, folder)
        share = bench_run_share(list(range(1, args.seeds + 1)), folder)
        e2e = bench_run_cost(list(range(1, args.seeds + 1)), args.e2e_repeats, folder) if args.e2e_repeats else None
        replay = bench_replay(folder / "seed1.mcap", args.repeats, folder)
    summary = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
        "load_average": list(os.getloadavg()),
        "source": source_state(),
        "ticks": ticks, "run_share": share, "run_cost_end_to_end": e2e, "replay": replay,
    }
    RESULTS.parent.mkdir(exist_ok=True)
    RESULTS.write_text(json.dumps(summary, indent=2) + "\n")

    def ok(flag: bool) -> str:
        return "ok" if flag else "MISSED"

    print(f"(a) synthetic tree: {ticks['tree']['nodes']} nodes, depth {ticks['tree']['depth']}, "
          f"{ticks['logged']['mean_nodes_per_tick']:.1f} nodes visited per tick, {args.ticks} ticks")
    print(f"    {'mode':40s} {'ticks/s':>10s} {'us/tick':>9s}")
    for mode, label in (("bare", "root.tick() only"), ("payload", "+ VisitRecorder and /tree/tick payload"),
                        ("logged", "+ Recorder.write (zstd MCAP file)"),
                        ("logged_bt", "the same through BehaviourTree.tick()")):
        rate = ticks[mode]["ticks_per_s"]
        print(f"    {label:40s} {rate:10.0f} {1e6 / rate:9.1f}")
    print(f"    with logging {ticks['logged']['ticks_per_s']:.0f} ticks/s (target >= {TARGET_TICKS_PER_S:.0f}): "
          f"{ok(ticks['meets_target'])}; {ticks['logged']['file_bytes'] / 1e6:.1f} MB written")
    print(f"(b) default runs: {'seed':>4s} {'outcome':>8s} {'ticks':>6s} {'run s':>6s} {'recorder s':>10s} "
          f"{'share':>6s} {'runner logging':>14s}")
    for r in share["runs"]:
        print(f"    {'':14s}{r['seed']:4d} {r['outcome']:>8s} {r['ticks']:6d} {r['run_s']:6.2f} "
              f"{r['recorder_s']:10.3f} {r['recorder_share']:6.1%} {r['runner_logging_share']:14.1%}")
    print(f"    Recorder share mean {share['recorder_share']['mean']:.1%}, max {share['recorder_share']['max']:.1%} "
          f"(target < {TARGET_LOG_SHARE:.0%}): {ok(share['meets_target'])}; frames are "
          f"{share['frame_part_of_recorder']:.0%} of it; incl. the runner's payload building and truth queries "
          f"mean {share['runner_logging_share']['mean']:.1%}")
    enc = share["image_encoding_share"]
    print(f"    image encoding, as a share of the run: JPEG previews {enc['preview_jpeg']:.1%}, lossless PNG frames "
          f"{enc['full_png']:.1%} ({share['image_encoding_off_run_thread_share']:.1%} on the Recorder's worker "
          f"thread, not in the share above); the Recorder without image encoding "
          f"{share['recorder_without_images_share']['mean']:.1%}")
    if e2e is not None:
        print(f"(b') end to end, best of {e2e['repeats']}: {'seed':>4s} {'with s':>7s} {'without s':>9s} {'share':>6s}")
        for r in e2e["runs"]:
            print(f"    {'':26s}{r['seed']:4d} {r['logged_s']:7.2f} {r['unlogged_s']:9.2f} {r['share']:6.1%}")
        print(f"    run time the Recorder costs, mean {e2e['share']['mean']:.1%}, max {e2e['share']['max']:.1%} "
              f"(a difference of two noisy wall times: a cross-check of (b), not a measurement of its own)")
    print(f"(c) replay --json {replay['replay_s']:.3f} s vs bare mcap read {replay['bare_read_s']:.3f} s "
          f"(best of {args.repeats}): ratio {replay['ratio']:.2f}x (target <= {TARGET_REPLAY_RATIO:.0f}x): "
          f"{ok(replay['meets_target'])}")
    ip = replay["in_process_s"]
    print(f"    python startup {replay['python_startup_s']:.3f} s, "
          f"replay's imports {replay['replay_imports_s']:.3f} s; "
          f"in process read_log {ip['read_log']:.3f} s, analyse {ip['analyse']:.3f} s, json {ip['json_dump']:.3f} s")
    print(f"written to {RESULTS}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
