"""Crash durability of the log: SIGKILL `cell run` at random moments, recover the file, see what was kept.

    python benchmarks/crash_recovery.py [N_TRIALS] [--seed S] [--realtime]

First two normal runs measure the typical run time (process start to exit; the shorter one is used)
and when the first tick happens. Then each trial starts `cell run --seed K --out X.mcap`, SIGKILLs it
at a random wall moment between 0.3 s and that run time, notes the kill's wall time (time.time_ns(),
taken right after the kill signal is sent), runs `cell logs recover X.partial.mcap -o Y.mcap` (a run
writes its log under that partial name until it ends), and checks that
- Y is a valid indexed MCAP: `logs.reader.read_log` reads it indexed (unless it holds no message),
  untruncated, without problems, and mcap's own reader finds a summary whose message count matches
  the messages it iterates;
- the recovered /tree/tick messages are ticks 1..n without a gap, and the last one's `wall_time_ns`
  is at most 1 s before the kill (the spec: a crash loses at most a second of wall time). A trial
  whose recovered log has no tick passes only if no tick can have been more than 1 s old at the kill:
  the log file was not there yet, or the kill came less than 1 s (plus the setup from opening the log
  to the first tick: twice the longest of the normal runs, plus 0.1 s) after it appeared.
A run that finished before its kill (the machine was quicker than in the normal runs) is listed but
not counted; trials go on until N runs were killed more than 1 s after their log was opened (so that
the kill tests the promise; a loaded machine delays the start a lot), up to 3 N trials in all. With
the TypeScript checker installed (/tmp/mcap_check, see README.md "The log"), every recovered file is
also checked with it.
Prints a table and writes benchmarks/results/crash_recovery.json.

With --realtime the runs are `cell run --realtime` (ticks paced at 0.1 s of wall time, as on the real
cell; a run lasts minutes): instead of normal runs, one probe run killed at 5 s gives the first-tick
delay, and the kills fall between 1.5 s and 12 s. Writes crash_recovery_realtime.json.

With --after-flush S each kill waits, past its random moment, until the log file has not grown for S
seconds: S a little over 1 s kills just before a periodic flush is due, the worst moment for the
"at most a second lost" promise. Writes ..._after_flush.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.source_state import source_state  # noqa: E402
from cell.run_log import partial_path  # noqa: E402
from logs.reader import LogError, read_log  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "crash_recovery.json"
RESULTS_REALTIME = RESULTS.with_name("crash_recovery_realtime.json")
REALTIME_KILL_WINDOW_S = (1.5, 12.0)
MAX_LAG_S = 1.0
NS_PER_S = 1_000_000_000
CHECKER = Path(os.environ.get("MCAP_CHECK_DIR", "/tmp/mcap_check")) / "check.mjs"


def cell_command() -> list[str]:
    """`.venv/bin/cell` next to this interpreter, else the CLI module."""
    script = Path(sys.executable).parent / "cell"
    return [str(script)] if script.exists() else [sys.executable, "-m", "cell.cli"]


def ticks_of(path: Path) -> list[dict[str, Any]]:
    return read_log(path, topics=["/tree/tick"]).payloads("/tree/tick")


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except FileNotFoundError:
        return -1


class LogWatch:
    """Sleeps in small steps while a run writes `log`, noting when the file first held bytes (the recorder
    started: its header and metadata reach the disk at once) and when it last grew (a chunk was flushed)."""

    STEP_S = 0.0005

    def __init__(self, proc: subprocess.Popen[bytes], log: Path) -> None:
        self.proc, self.log = proc, log
        self.born_ns: int | None = None
        self._size = -1
        self.grew = time.perf_counter()

    def _look(self) -> None:
        size = _size(self.log)
        if size != self._size:
            self._size, self.grew = size, time.perf_counter()
            if size > 0 and self.born_ns is None:
                self.born_ns = time.time_ns()

    def sleep_until(self, deadline: float) -> None:
        """Until perf_counter() reaches `deadline` or the run exits."""
        while self.proc.poll() is None and time.perf_counter() < deadline:
            self._look()
            time.sleep(self.STEP_S)

    def wait_quiet(self, quiet_s: float) -> None:
        """Until the log has not grown for `quiet_s` (the next flush is late), or the run exits."""
        while self.proc.poll() is None:
            self._look()
            if time.perf_counter() - self.grew >= quiet_s:
                return
            time.sleep(self.STEP_S)


def normal_run(seed: int, out: Path) -> dict[str, Any]:
    """One uninterrupted run: wall time, and delays from process start to the recorder and the first tick."""
    start_ns = time.time_ns()
    with subprocess.Popen([*cell_command(), "run", "--seed", str(seed), "--out", str(out)],
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) as proc:
        watch = LogWatch(proc, partial_path(out))  # the log under its partial name until the run ends
        watch.sleep_until(float("inf"))
    end_ns = time.time_ns()
    return _timing(seed, proc.returncode, start_ns, end_ns, ticks_of(out), watch.born_ns)


def probe_run(seed: int, target: Path, out: Path, extra: list[str], kill_after_s: float) -> dict[str, Any]:
    """A run to `target` killed at `kill_after_s` and its partial log recovered, for the first-tick delay of
    runs too long to finish."""
    log = partial_path(target)
    start_ns = time.time_ns()
    with subprocess.Popen([*cell_command(), "run", "--seed", str(seed), "--out", str(target), *extra],
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) as proc:
        watch = LogWatch(proc, log)
        watch.sleep_until(time.perf_counter() + kill_after_s)
        proc.kill()
    end_ns = time.time_ns()
    subprocess.run([*cell_command(), "logs", "recover", str(log), "-o", str(out)], capture_output=True, check=True)
    return _timing(seed, proc.returncode, start_ns, end_ns, ticks_of(out), watch.born_ns)


def _timing(seed: int, code: int, start_ns: int, end_ns: int, ticks: list[dict[str, Any]],
            born_ns: int | None) -> dict[str, Any]:
    first_ns = ticks[0]["wall_time_ns"] if ticks else None
    return {"seed": seed, "exit": code, "run_s": (end_ns - start_ns) / NS_PER_S, "ticks": len(ticks),
            "log_born_s": (born_ns - start_ns) / NS_PER_S if born_ns is not None else None,
            "first_tick_s": (first_ns - start_ns) / NS_PER_S if first_ns is not None else None,
            "setup_s": (first_ns - born_ns) / NS_PER_S if first_ns is not None and born_ns is not None else None,
            "last_tick_s": (ticks[-1]["wall_time_ns"] - start_ns) / NS_PER_S if ticks else None}


def mcap_indexed_count(path: Path) -> tuple[bool, int, int | None]:
    """(has a summary, messages iterated through the index, the statistics' message count) by mcap's reader."""
    with path.open("rb") as file:
        reader = make_reader(file)
        summary = reader.get_summary()
        if summary is None:
            return False, 0, None
        count = sum(1 for _ in reader.iter_messages())
        return True, count, summary.statistics.message_count if summary.statistics else None


def node_check(path: Path) -> dict[str, Any] | None:
    """The TypeScript checker's verdict on `path`, or None if it is not installed."""
    node = shutil.which("node")
    if node is None or not CHECKER.exists() or not (CHECKER.parent / "node_modules").is_dir():
        return None
    done = subprocess.run([node, str(CHECKER), str(path)], capture_output=True, text=True, timeout=120,
                          check=False)
    try:
        out = json.loads(done.stdout)
    except ValueError:
        return {"exit": done.returncode, "indexed": False, "invalid": None, "error": done.stderr[-500:]}
    return {"exit": done.returncode, "indexed": bool(out.get("indexed")), "invalid": out.get("invalid"),
            "messages": out.get("messages")}


def check_recovered(out: Path, kill_ns: int) -> dict[str, Any]:
    """Validity of a recovered file and how far its last tick lies before the kill."""
    result: dict[str, Any] = {}
    try:
        contents = read_log(out)
    except LogError as error:
        return {"valid": False, "problems": [str(error)], "ticks": 0, "lag_s": None}
    has_summary, iterated, expected = mcap_indexed_count(out)
    ticks = contents.payloads("/tree/tick")
    numbers = [int(t["tick"]) for t in ticks]
    result["messages"] = len(contents.messages)
    result["ticks"] = len(ticks)
    result["ticks_contiguous"] = numbers == list(range(1, len(numbers) + 1))
    result["read_log_indexed"] = contents.indexed
    # read_log reads a finished file without chunks (a crash before the first flush) by streaming, so
    # its `indexed` is False there although the file has its summary and footer
    result["valid"] = bool((contents.indexed or not contents.messages) and not contents.truncated
                           and not contents.problems and has_summary and expected == iterated == len(contents.messages))
    result["problems"] = contents.problems
    result["lag_s"] = (kill_ns - ticks[-1]["wall_time_ns"]) / NS_PER_S if ticks else None
    return result


def trial(index: int, seed: int, delay_s: float, folder: Path, setup_allow_s: float,
          extra: list[str], after_flush_s: float | None = None) -> dict[str, Any]:
    """One kill. `setup_allow_s`: the longest the runner may take from opening the log to its first tick."""
    target, out = folder / f"crash{index}.mcap", folder / f"recovered{index}.mcap"
    log = partial_path(target)  # what a killed run leaves: its log under the partial name
    cmd = [*cell_command(), "run", "--seed", str(seed), "--out", str(target), *extra]
    start_ns = time.time_ns()
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    watch = LogWatch(proc, log)
    try:
        watch.sleep_until(start + delay_s)
        if after_flush_s is not None:
            watch.wait_quiet(after_flush_s)
        finished_first = proc.poll() is not None
        if not finished_first:
            os.kill(proc.pid, signal.SIGKILL)
        kill_ns = time.time_ns()
    finally:
        proc.wait()
    row: dict[str, Any] = {"trial": index, "seed": seed, "planned_kill_s": delay_s,
                           "kill_after_start_s": (kill_ns - start_ns) / NS_PER_S, "exit": proc.returncode,
                           "killed": proc.returncode == -signal.SIGKILL,
                           "log_bytes": log.stat().st_size if log.exists() else None,
                           "log_born_s": (watch.born_ns - start_ns) / NS_PER_S if watch.born_ns else None}
    # With no tick on disk, the promise was kept if no tick can have been a second old at the kill:
    # ticks follow the log's opening, and the recorder owes its first flush 1 s after that.
    no_tick_ok = watch.born_ns is None or kill_ns - watch.born_ns < (MAX_LAG_S + setup_allow_s) * NS_PER_S
    if not log.exists() or log.stat().st_size == 0:
        # killed before the recorder wrote a byte: nothing to recover, and nothing that should have been
        row.update(recover_exit=None, valid=None, ticks=0, lag_s=None)
        row["ok"] = no_tick_ok
        row["note"] = "no log file yet" if not log.exists() else "empty log file"
        return row
    done = subprocess.run([*cell_command(), "logs", "recover", str(log), "-o", str(out)],
                          capture_output=True, text=True, check=False)
    row["recover_exit"] = done.returncode
    if done.returncode != 0:
        row.update(valid=False, ticks=0, lag_s=None, ok=False, note=done.stderr.strip()[-300:])
        return row
    row.update(check_recovered(out, kill_ns))
    row["node"] = node_check(out)
    # no tick kept: fine only if the first tick cannot have been a second old yet
    lag_ok = row["lag_s"] <= MAX_LAG_S if row["ticks"] else no_tick_ok
    node_ok = row["node"] is None or (row["node"]["indexed"] and row["node"]["invalid"] == 0)
    row["ok"] = bool(row["valid"] and row["ticks_contiguous"] and lag_ok and node_ok)
    if finished_first:  # no crash to judge (the machine was quicker than the normal runs): not counted
        row["ok"] = None
        row["note"] = "the run finished before the kill: not counted"
    return row


def _informative(row: dict[str, Any]) -> bool:
    """A run killed more than 1 s after it opened its log: its first flush was due."""
    born = row.get("log_born_s")
    return row["ok"] is not None and born is not None and row["kill_after_start_s"] - born > MAX_LAG_S


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("n", type=int, nargs="?", default=24, help="number of killed runs (>= 20 for the report)")
    parser.add_argument("--seed", type=int, default=20_240, help="seed of the kill moments")
    parser.add_argument("--realtime", action="store_true", help="kill `cell run --realtime` runs")
    parser.add_argument("--after-flush", type=float, metavar="S",
                        help="kill S seconds after the log file last grew (just before the next periodic "
                             "flush is due), once the random moment has passed")
    args = parser.parse_args()
    rng = random.Random(args.seed)
    extra = ["--realtime"] if args.realtime else []
    with tempfile.TemporaryDirectory(prefix="crash_recovery-") as tmp:
        folder = Path(tmp)
        if args.realtime:
            normals = [probe_run(1, folder / "probe.mcap", folder / "probe-recovered.mcap", extra, 5.0)]
            window = REALTIME_KILL_WINDOW_S
        else:
            normals = [normal_run(seed, folder / f"normal{seed}.mcap") for seed in (1, 2)]
            # up to the shorter normal run, so that (almost) every kill catches a run still going
            window = (0.3, min(r["run_s"] for r in normals))
        typical_s = window[1]
        first_tick_min_s = min(r["first_tick_s"] for r in normals)
        setups = [r["setup_s"] for r in normals if r.get("setup_s") is not None]
        # twice the longest seen plus 0.1 s: the setup includes a `git rev-parse`, slow on a loaded machine
        setup_allow_s = 2 * max(setups) + 0.1 if setups else 0.5
        runs_txt = ", ".join(f"seed {r['seed']} {r['run_s']:.2f} s" for r in normals)
        print(f"{'probe' if args.realtime else 'normal'} runs: {runs_txt}; "
              f"first tick {first_tick_min_s:.2f} s after start, {setup_allow_s:.2f} s allowed from the log's "
              f"opening to it; kills between {window[0]} and {window[1]:.2f} s")
        rows = []
        print(f"{'#':>3s} {'seed':>4s} {'kill s':>7s} {'bytes':>8s} {'ticks':>6s} {'lag s':>6s} {'valid':>5s} "
              f"{'node':>9s} {'ok':>3s}")
        index = 0
        # Trials go on until N runs were killed more than 1 s after their log was opened (the first
        # flush was due: the kill tests the promise), up to 3 N trials in all.
        while sum(_informative(r) for r in rows) < args.n and index < 3 * args.n:
            seed = 1 + index % 10
            row = trial(index, seed, rng.uniform(*window), folder, setup_allow_s, extra, args.after_flush)
            rows.append(row)
            index += 1
            node = row.get("node")
            node_txt = "-" if not node else f"{'idx' if node['indexed'] else 'NOIDX'}/{node['invalid']}"
            lag = f"{row['lag_s']:.3f}" if row.get("lag_s") is not None else "-"
            print(f"{index:3d} {seed:4d} {row['kill_after_start_s']:7.3f} {row['log_bytes'] or 0:8d} "
                  f"{row['ticks']:6d} {lag:>6s} {str(row['valid']):>5s} {node_txt:>9s} "
                  f"{ {True: 'ok', False: 'NO', None: '-'}[row['ok']]:>3s}  {row.get('note', '')}")
            (folder / f"crash{row['trial']}.partial.mcap").unlink(missing_ok=True)
            (folder / f"recovered{row['trial']}.mcap").unlink(missing_ok=True)
    lags = [r["lag_s"] for r in rows if r.get("lag_s") is not None and r["ok"] is not None]
    checked = [r["node"] for r in rows if r.get("node")]
    summary = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
        "source": source_state(),
        "realtime": args.realtime, "kill_after_flush_s": args.after_flush, "kill_seed": args.seed,
        "trials": len(rows), "kill_window_s": list(window),
        "normal_runs": normals, "typical_run_s": typical_s,
        "first_tick_min_s": first_tick_min_s, "setup_allow_s": setup_allow_s, "max_allowed_lag_s": MAX_LAG_S,
        "crashed": sum(r["ok"] is not None for r in rows),
        "informative": sum(_informative(r) for r in rows),
        "ok": sum(bool(r["ok"]) for r in rows),
        "finished_before_kill": sum(r["ok"] is None for r in rows),
        "with_ticks": len(lags),
        "max_lag_s": max(lags) if lags else None,
        "mean_lag_s": statistics.mean(lags) if lags else None,
        "over_max_lag": sum(lag > MAX_LAG_S for lag in lags),
        "node_checker": {"files": len(checked), "indexed": sum(n["indexed"] for n in checked),
                         "invalid_messages": sum(n["invalid"] or 0 for n in checked),
                         "files_with_invalid": sum(bool(n["invalid"]) for n in checked)} if checked else None,
        "rows": rows,
    }
    results = RESULTS_REALTIME if args.realtime else RESULTS
    if args.after_flush is not None:
        results = results.with_name(results.stem + "_after_flush.json")
    results.parent.mkdir(exist_ok=True)
    results.write_text(json.dumps(summary, indent=2) + "\n")
    print(f"{summary['ok']}/{summary['crashed']} killed runs ok ({summary['finished_before_kill']} finished "
          f"first; {summary['informative']} killed over 1 s after the log was opened); {len(lags)} with ticks; "
          f"max lag "
          f"{summary['max_lag_s']:.3f} s (allowed {MAX_LAG_S} s), mean {summary['mean_lag_s']:.3f} s; "
          f"{summary['over_max_lag']} over")
    if checked:
        nc = summary["node_checker"]
        print(f"node checker: {nc['indexed']}/{nc['files']} indexed, {nc['invalid_messages']} invalid messages")
    print(f"written to {results}")
    return 0 if summary["ok"] == summary["crashed"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
