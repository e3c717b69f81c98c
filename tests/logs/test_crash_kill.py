"""A SIGKILLed `cell run` loses at most a second of ticks: `cell logs recover` makes its log valid and indexed.

Each case starts a real run in a subprocess, waits until its log holds a first tick (the first flush),
kills it with SIGKILL a seeded random moment later, recovers the file with the CLI and checks the
result with microcell's reader and with mcap's own indexed reader. benchmarks/crash_recovery.py does
the same over more kills and moments.

The last case kills a `--realtime` run at the worst moment, just before a periodic flush is due: the
recorder flushes every 0.5 s, so even then at most about half a second is lost.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from mcap.reader import make_reader

from logs.reader import LogError, read_log

MAX_LAG_S = 1.0
NS_PER_S = 1_000_000_000
POLL_S = 0.05
START_TIMEOUT_S = 60.0
QUIET_S = 0.48  # a little less than the recorder's 0.5 s flush period: the next flush is about due
QUIET_TIMEOUT_S = 6.0


class LagExceededError(AssertionError):
    """The last recovered tick is more than MAX_LAG_S older than the kill."""


def _cell(*args: str) -> list[str]:
    return [sys.executable, "-m", "cell.cli", *args]


def _has_a_tick(log: Path) -> bool:
    """True once the log on disk (still being written) holds a /tree/tick message."""
    if not log.exists() or log.stat().st_size == 0:
        return False
    try:
        return bool(read_log(log, topics=["/tree/tick"]).payloads("/tree/tick"))
    except LogError:
        return False


def _wait_for_first_tick(log: Path, proc: subprocess.Popen[bytes]) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while not _has_a_tick(log):
        assert proc.poll() is None, f"cell run exited ({proc.returncode}) before its log held a tick"
        assert time.monotonic() < deadline, f"no tick in {log} after {START_TIMEOUT_S} s"
        time.sleep(POLL_S)


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except FileNotFoundError:
        return -1


def _wait_for_a_quiet_log(log: Path, proc: subprocess.Popen[bytes]) -> None:
    """Wait until the log file has not grown for QUIET_S (the next flush is about due), or QUIET_TIMEOUT_S."""
    size, grew = _size(log), time.monotonic()
    deadline = grew + QUIET_TIMEOUT_S
    while time.monotonic() < deadline:
        assert proc.poll() is None, "the run finished before the kill: nothing was tested"
        now, current = time.monotonic(), _size(log)
        if current != size:
            size, grew = current, now
        elif now - grew >= QUIET_S:
            return
        time.sleep(0.0005)


def _kill(proc: subprocess.Popen[bytes]) -> int:
    """SIGKILL `proc` and return the wall time (ns) right after the signal was sent."""
    assert proc.poll() is None, "the run finished before the kill: nothing was tested"
    os.kill(proc.pid, signal.SIGKILL)
    return time.time_ns()


def _recover_and_check(log: Path, out: Path, kill_ns: int) -> float:
    """Recover `log` into `out` with the CLI, check `out` is valid and indexed; the lag of its last tick, in s."""
    done = subprocess.run(_cell("logs", "recover", str(log), "-o", str(out)),
                          capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr

    recovered = read_log(out)
    assert recovered.indexed
    assert not recovered.truncated
    assert recovered.problems == []
    assert recovered.profile == "microcell"
    assert _mcap_indexed_count(out) == len(recovered.messages)
    # recovery keeps every complete message of the killed file, in order
    assert recovered.messages == read_log(log).messages
    ticks = recovered.payloads("/tree/tick")
    assert ticks
    assert [t["tick"] for t in ticks] == list(range(1, len(ticks) + 1))
    return (kill_ns - ticks[-1]["wall_time_ns"]) / NS_PER_S


def _mcap_indexed_count(path: Path) -> int:
    """Messages read through the summary and index by mcap's own reader (it refuses an invalid file)."""
    with path.open("rb") as file:
        reader = make_reader(file)
        summary = reader.get_summary()
        assert summary is not None, f"{path} has no summary"
        assert summary.statistics is not None
        count = sum(1 for _ in reader.iter_messages())
        assert count == summary.statistics.message_count
        return count


def _run_and_kill(run_args: list[str], log: Path, wait: Callable[[subprocess.Popen[bytes]], None]) -> int:
    """Start `cell run ARGS` writing to `log` (the partial file of its --out), wait for its first tick and
    then for `wait(proc)`, SIGKILL it; the wall time of the kill (ns)."""
    with subprocess.Popen(_cell("run", *run_args, "--out", str(log.with_name(log.name.replace(".partial", "")))),
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) as proc:
        try:
            _wait_for_first_tick(log, proc)
            wait(proc)
            kill_ns = _kill(proc)
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    return kill_ns


@pytest.mark.parametrize("trial", range(3))
def test_a_killed_run_recovers_every_tick_but_the_last_second(tmp_path: Path, trial: int) -> None:
    rng = random.Random(7_000 + trial)
    seed = 1 + trial
    log, out = tmp_path / "killed.partial.mcap", tmp_path / "recovered.mcap"
    delay_s = rng.uniform(0.0, 0.8)
    kill_ns = _run_and_kill(["--seed", str(seed)], log, lambda proc: time.sleep(delay_s))
    lag_s = _recover_and_check(log, out, kill_ns)
    assert lag_s <= MAX_LAG_S, f"the last recovered tick is {lag_s:.3f} s older than the kill"


def test_a_realtime_run_killed_just_before_a_flush_loses_at_most_a_second(tmp_path: Path) -> None:
    log, out = tmp_path / "killed.partial.mcap", tmp_path / "recovered.mcap"
    kill_ns = _run_and_kill(["--seed", "1", "--realtime"], log, lambda proc: _wait_for_a_quiet_log(log, proc))
    lag_s = _recover_and_check(log, out, kill_ns)
    if lag_s > MAX_LAG_S:
        raise LagExceededError(f"the last recovered tick is {lag_s:.3f} s older than the kill")
