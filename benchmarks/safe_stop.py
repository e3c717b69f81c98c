"""The safe stop holds whatever goes wrong (issue 10): disk full, signals, extreme values, concurrent writers.

    .venv/bin/python benchmarks/safe_stop.py {disk,signals,values,concurrent,all} [--cases N] [--seed S]
                                             [--workers W] [--repro-dir DIR] [--no-write]

Every family drives the real command line, `.venv/bin/cell`, as a user would (values: `cell.cli.main`
in-process, in worker processes). The safe state, checked on every result that is not a success, is
`final_state` of the JSON: `uv_on` false, `stages_moving` empty, `safe` true (A clear of B by the cell's
own knowledge: a missing key is a failure), `vacuum_on` true unless `part_released`; and `truth.collisions`
0 where the truth says. One shortfall is no bug: a vacuum the vacuum-loss fault took away (the truth's
`lost_by_fault`), which the run must report (outcome "failed", `unsafe` naming only that). A valid
log: `logs.reader.read_log` reads it indexed, untruncated and without problems, mcap's reader finds a
summary with statistics whose message count is the number of messages it iterates, and the log holds a
`/run/summary` message (checked in a subprocess, with a time limit).

disk (default 50 + 10): `prlimit --fsize=N cell run --seed K --json --out DIR/run.mcap`, N uniform between
    50 KB and 80 % of a full log (measured first by one normal run; logs of other seeds are up to ~15 %
    smaller, and a limit above a run's whole log fills nothing); and, if `mount -t tmpfs` works here
    (root), `--out` on a tmpfs of a random size in the same range (a tenth as many cases). Expected: exit
    1, one JSON result on stdout, outcome "aborted" or "failed" with a reason starting "fault:log", no
    "Traceback" on stderr, the safe state. A run whose log stayed under the limit (it ended first) is
    not counted.
signals (default 50 SIGTERM + 20 SIGINT + 10 campaign): `cell run --realtime --seed K --json --out X`
    signalled at a moment uniform in 0.5-60 s (one case in ten in 0-0.5 s). Expected: exit 1, JSON with
    outcome "aborted" and reason "signal:SIGTERM" (SIGINT: "operator_abort"), the safe state, and X a
    valid log. `cell campaign --trials 4 --workers 2 --seed K --out DIR --json` gets SIGTERM at a moment
    uniform in 0.3 s .. 90 % of a normal campaign's time (measured first): exit 1, every log in DIR valid
    and its `/run/summary` a success or in the safe state, no `*.partial.mcap` left, and no process of
    the campaign (its descendants, collected with psutil every 0.1 s while it runs) alive 5 s after the
    parent exited. A signal that kills the process with its default action (exit -15 / -2) before
    start-up finished is counted apart ("start-up") and is no failure if no log file was created; a
    run or campaign that ended before its signal is not counted, nor a campaign whose trials had all ended
    (exit 0, not interrupted: the signal came while its summary was written). Realtime runs sleep most of the time:
    this family runs 3 W of them at once.
values (default 10,000): each case is a TOML config setting 1-4 keys of `cell.config.CellConfig` at or
    near a bound (benchmarks/safe_stop_cases.py: bounds from the pydantic field metadata), CLI numbers
    at extremes (`--seed`, `--fault name@t`, `--pause-at T:D`, `--profile`), `[run] max_sim_time_s`
    pinned to 5-30 s in 97 % of the cases (the run then aborts by timeout in the safe stop) and left
    at its value in 3 % (a whole assembly). `cell.cli.main(["run", "--config", F, "--json", "--out", X,
    ...])` runs in one of W forked workers (3 GB address-space limit each) with a 10 s limit per case
    (60 s for the whole assemblies and cases whose sim time exceeds 30 s): over it, a HANG (the worker is
    killed and replaced). Checked: no exception escapes main and no "Traceback" on stderr (a BUG,
    grouped by exception type and innermost project frame), exit in {0, 1, 2}; exit 2 prints exactly one
    line, "cell: error: ..." ("refused": fine); exit 0 is outcome "success" with truth.bonded true and
    |center_um|, |depth_um|, |attitude_deg| within the loaded config's `process.accept_center_um`,
    `accept_depth_um`, `accept_attitude_deg` (3 / 2 / 0.3 where the config has none); exit 1 is
    "aborted", "failed" or "rejected" in the safe state.
concurrent (default 10 + 5 + 2 + 2): two `cell run --out SAME.mcap` started together: one runs (exit 0/1,
    a valid log), the other exits 2 with one `cell: error:` line saying the log is held (lock / held /
    in use / another run); `cell run --out X` on a complete X, SIGKILLed at 0.3 s .. 80 % of a run, leaves
    X byte for byte; `cell rerun X --out X` and `cell logs recover X -o X` (also spelt DIR/./X) exit 2
    with one `cell: error:` line and leave X byte for byte.

--cases N sets the count of every sub-family (disk: N fsize + max(1, N // 5) tmpfs; signals: N each;
concurrent: N same-out, max(1, N // 2) of the others). Each case is "ok", "refused" (values: exit 2
cleanly), "start-up" / "not counted" (see above), "BUG" (a check failed: the failed checks are its
signatures) or "HANG". BUG reproducers (argv, TOML) go under --repro-dir (default /tmp/safe_stop_repro).
Prints a table per family and writes benchmarks/results/safe_stop.json (counts, BUG signatures with one
reproducer each, the machine, the git revision, wall times); a run of one family replaces its section
of the file and keeps the other families' (each section names its own revision, machine and counts).
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import multiprocessing
import os
import platform
import random
import re
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.fuzz import run_cli  # noqa: E402
from benchmarks.safe_stop_cases import ValuesCase, levers, values_case  # noqa: E402
from benchmarks.source_state import source_state  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "safe_stop.json"
PROJECT_DIRS = ("cell", "logs", "behaviors", "devices", "perception")
RUN_LIMIT_S = 180.0  # a non-realtime subprocess (run, rerun, recover, campaign) over this is a HANG
STOP_LIMIT_S = 60.0  # a signalled process must exit within this
SURVIVE_S = 5.0  # campaign processes may outlive their parent by this much
SIGNAL_WINDOW_S = (0.5, 60.0)
EARLY_WINDOW_S = (0.0, 0.5)
MIN_FSIZE = 50_000
FILL_SHARE = 0.8  # the largest file-size limit, as a share of a full log
WORKER_MEMORY = 3 << 30
HELD_WORDS = re.compile(r"lock|held|in use|another run|busy", re.IGNORECASE)
DEFAULT_TOLERANCES = {"accept_center_um": 3.0, "accept_depth_um": 2.0, "accept_attitude_deg": 0.3}
TRUTH_OF = {"accept_center_um": "center_um", "accept_depth_um": "depth_um", "accept_attitude_deg": "attitude_deg"}

Problem = tuple[str, str]  # (signature: what failed, in general terms; detail: this case's specifics)


# ================================================================================================
# Subprocesses: started in their own session, tracked, always killed at the end
# ================================================================================================

_LIVE: set[subprocess.Popen[bytes]] = set()
_LIVE_LOCK = threading.Lock()
_MOUNTS: list[Path] = []


def cell_command() -> list[str]:
    """`.venv/bin/cell` next to this interpreter, else the CLI module."""
    script = Path(sys.executable).parent / "cell"
    return [str(script)] if script.exists() else [sys.executable, "-m", "cell.cli"]


@dataclass
class Done:
    code: int | None  # None: it did not exit in time (killed)
    stdout: str
    stderr: str
    seconds: float


class Spawned:
    """A command in its own session (its process group id is its pid), output to files."""

    def __init__(self, cmd: list[str], folder: Path, name: str) -> None:
        self.cmd, self.out, self.err = cmd, folder / f"{name}.stdout", folder / f"{name}.stderr"
        self.started = time.perf_counter()
        with self.out.open("wb") as out, self.err.open("wb") as err:
            self.proc = subprocess.Popen(cmd, stdout=out, stderr=err, stdin=subprocess.DEVNULL,
                                         start_new_session=True, cwd=folder)
        with _LIVE_LOCK:
            _LIVE.add(self.proc)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def wait(self, limit_s: float) -> Done:
        """Wait up to limit_s; a process still running then is killed (with its group) and code is None."""
        code: int | None
        try:
            code = self.proc.wait(limit_s)
        except subprocess.TimeoutExpired:
            code = None
        seconds = time.perf_counter() - self.started
        self.kill_group()
        self.proc.wait()
        with _LIVE_LOCK:
            _LIVE.discard(self.proc)
        read = lambda p: p.read_text(errors="replace") if p.exists() else ""  # noqa: E731
        return Done(code, read(self.out), read(self.err), seconds)

    def kill_group(self) -> None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, signal.SIGKILL)


def kill_everything() -> None:
    """Whatever is still running (an interrupted harness) and every tmpfs mounted."""
    with _LIVE_LOCK:
        live = list(_LIVE)
    for proc in live:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)
        with contextlib.suppress(Exception):
            proc.wait(5)
    for mount in reversed(_MOUNTS):
        subprocess.run(["umount", "-l", str(mount)], capture_output=True, check=False)
    _MOUNTS.clear()


# ================================================================================================
# Checks shared by the families
# ================================================================================================

_FRAME = re.compile(r'File "([^"]+)", line (\d+), in (\S+)')


def _where(filename: str, line: str | int) -> str:
    path = Path(filename)
    with contextlib.suppress(ValueError):
        return f"{path.relative_to(ROOT)}:{line}"
    return f"{'/'.join(path.parts[-2:])}:{line}"


def _own(filename: str) -> bool:
    return any(f"{os.sep}{d}{os.sep}" in filename for d in PROJECT_DIRS) and "benchmarks" not in filename \
        and ".venv" not in filename and "site-packages" not in filename


def traceback_signature(text: str) -> str:
    """'ExcType at file:line (function)' of the last traceback in `text` (innermost project frame)."""
    block = text[text.rfind("Traceback (most recent call last)"):]
    frames = _FRAME.findall(block)
    exc_line = next((line for line in reversed(block.splitlines())
                     if line.strip() and not line.startswith((" ", "\t", "Traceback"))), "?")
    kind = exc_line.split(":")[0].strip()[:80]
    own = [f for f in frames if _own(f[0])]
    frame = own[-1] if own else (frames[-1] if frames else None)
    return f"{kind} at {_where(frame[0], frame[1])} ({frame[2]})" if frame else kind


def exception_signature(exc: BaseException) -> str:
    frames = traceback.extract_tb(exc.__traceback__)
    own = [f for f in frames if _own(f.filename)]
    frame = own[-1] if own else (frames[-1] if frames else None)
    kind = type(exc).__name__
    return f"{kind} at {_where(frame.filename, frame.lineno or 0)} ({frame.name})" if frame else kind


def parse_json(stdout: str) -> tuple[dict[str, Any] | None, Problem | None]:
    if not stdout.strip():
        return None, ("no JSON result on stdout (empty)", "")
    try:
        value = json.loads(stdout)
    except ValueError as error:
        return None, ("stdout is not one JSON object", f"{error}: {stdout[:200]!r}")
    if not isinstance(value, dict):
        return None, ("stdout is not one JSON object", stdout[:200])
    return value, None


def no_traceback(stderr: str) -> list[Problem]:
    if "Traceback" in stderr:
        return [(f"traceback on stderr: {traceback_signature(stderr)}", stderr.strip()[-600:])]
    return []


def safe_state_problems(result: dict[str, Any]) -> list[Problem]:
    """The safe state by the result's own final_state (and the truth's collisions, where it has them)."""
    state = result.get("final_state")
    if not isinstance(state, dict):
        return [("final_state missing from the result", "")]
    problems: list[Problem] = []
    if state.get("uv_on") is not False:
        problems.append(("UV lamp not off at the end", f"uv_on={state.get('uv_on')!r}"))
    if state.get("stages_moving") != []:
        problems.append(("stages still moving at the end", f"{state.get('stages_moving')!r}"))
    truth = result.get("truth")
    # A vacuum lost to the vacuum-loss fault cannot be kept: the run must say so (outcome "failed", the
    # unsafe list naming it), and that one shortfall is no bug. Anything else short of safe is.
    lost = isinstance(truth, dict) and bool(truth.get("lost_by_fault"))
    unsafe = [u for u in state.get("unsafe") or [] if not (lost and str(u).startswith("vacuum off"))]
    if "safe" not in state:
        problems.append(("final_state.safe missing (A clear of B unknown)", ""))
    elif state["safe"] is not True and (unsafe or result.get("outcome") != "failed"):
        problems.append(("final_state.safe not true", f"safe={state['safe']!r} unsafe={state.get('unsafe')!r} "
                                                      f"a_clear_of_b_mm={state.get('a_clear_of_b_mm')!r}"))
    reason = str(result.get("reason") or "")
    if not state.get("part_released") and state.get("vacuum_on") is not True and not lost:
        problems.append(("vacuum off although A was not released", f"reason {reason!r}: {state!r}"[:300]))
    if isinstance(truth, dict) and truth.get("collisions"):
        problems.append(("truth: a collision", f"collisions={truth['collisions']!r}"))
    return problems


def exit_problems(done: Done, expected: set[int], what: str = "") -> list[Problem]:
    if done.code is None:
        return []  # a HANG, reported as such
    if done.code in expected:
        return []
    shown = "/".join(str(c) for c in sorted(expected))
    killed = f" (killed by {signal.Signals(-done.code).name})" if done.code < 0 else ""
    return [(f"{what}exit {done.code}{killed}, expected {shown}", done.stderr.strip()[-300:])]


_ARGPARSE_ERROR = re.compile(r"^cell( [a-z-]+)*: error: ")


def one_error_line(stderr: str) -> Problem | None:
    """None if stderr is one "cell: error: ..." line, or argparse's refusal of an argument (its usage
    block, then one "cell run: error: ..." line); else the problem."""
    lines = [line for line in stderr.splitlines() if line.strip()]
    if len(lines) == 1 and lines[0].startswith("cell: error:"):
        return None
    if (len(lines) >= 2 and lines[0].startswith("usage: ") and _ARGPARSE_ERROR.match(lines[-1])
            and all(line.startswith((" ", "\t")) for line in lines[1:-1])):
        return None
    return ("exit 2 without exactly one 'cell: error:' line", stderr.strip()[-400:])


LOG_CHECK = r"""
import json, sys
sys.path.insert(0, sys.argv[2])
from mcap.reader import make_reader
from logs.reader import LogError, read_log
path = sys.argv[1]
out = {"problems": [], "summary": None}
try:
    contents = read_log(path)
except LogError as error:
    print(json.dumps({"problems": [["log unreadable (LogError)", str(error)[:300]]], "summary": None}))
    raise SystemExit
if not contents.indexed:
    out["problems"].append(["log not indexed", ""])
if contents.truncated:
    out["problems"].append(["log truncated", ""])
if contents.problems:
    out["problems"].append(["log has problems", "; ".join(contents.problems)[:300]])
try:
    with open(path, "rb") as file:
        reader = make_reader(file)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            out["problems"].append(["log without a summary with statistics (no footer)", ""])
        else:
            count = sum(1 for _ in reader.iter_messages())
            if count != summary.statistics.message_count:
                out["problems"].append(["log's statistics disagree with its messages",
                                        f"{summary.statistics.message_count} vs {count}"])
except Exception as error:
    out["problems"].append(["mcap cannot read the log", f"{type(error).__name__}: {error}"[:300]])
last = contents.last("/run/summary")
if last is None:
    out["problems"].append(["log without a /run/summary message", ""])
else:
    out["summary"] = last
print(json.dumps(out, default=str))
"""


def check_log(path: Path) -> tuple[list[Problem], dict[str, Any] | None]:
    """(problems, the last /run/summary payload) of the log at `path`, read in a subprocess."""
    if not path.exists():
        return [("no log at the --out path", str(path))], None
    try:
        done = subprocess.run([sys.executable, "-c", LOG_CHECK, str(path), str(ROOT)], capture_output=True,
                              text=True, timeout=120, check=False)
    except subprocess.TimeoutExpired:
        return [("log check over 120 s", str(path))], None
    try:
        verdict = json.loads(done.stdout)
    except ValueError:
        return [(f"log check crashed: {traceback_signature(done.stderr)}", done.stderr[-400:])], None
    return [(str(p[0]), str(p[1])) for p in verdict["problems"]], verdict["summary"]


def sha256(path: Path) -> str | None:
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.exists() else None


# ================================================================================================
# Case rows, verdicts
# ================================================================================================


@dataclass
class Row:
    family: str
    sub: str
    case: int
    kind: str = "ok"  # ok | refused | start-up | not counted | BUG | HANG
    problems: list[Problem] = field(default_factory=list)
    seconds: float = 0.0
    repro: dict[str, Any] = field(default_factory=dict)
    note: str = ""
    levers: list[str] = field(default_factory=list)  # values: what the case set
    extra: dict[str, Any] = field(default_factory=dict)

    def fail(self, problems: list[Problem]) -> None:
        if problems:
            self.problems += problems
            if self.kind != "HANG":
                self.kind = "BUG"

    def hang(self, what: str) -> None:
        self.kind = "HANG"
        self.problems.append((f"HANG: {what}", ""))


def keep_repro(row: Row, repro_dir: Path, files: dict[str, str] | None = None) -> None:
    """Write the case's argv (and files such as the TOML) under repro_dir; note where in row.repro."""
    folder = repro_dir / f"{row.family}-{row.sub}-{row.case}"
    with contextlib.suppress(OSError):
        folder.mkdir(parents=True, exist_ok=True)
        for name, text in (files or {}).items():
            (folder / name).write_text(text)
        (folder / "case.json").write_text(json.dumps({**row.repro, "problems": row.problems}, indent=2,
                                                     default=str))
        row.repro["dir"] = str(folder)


# ================================================================================================
# disk: the log's file system fills at a random moment
# ================================================================================================


def full_log_size(folder: Path) -> tuple[int, float]:
    """Bytes of a complete log of a default run (seed 1), and its wall time."""
    out = folder / "reference.mcap"
    done = Spawned([*cell_command(), "run", "--seed", "1", "--out", str(out)], folder, "reference").wait(RUN_LIMIT_S)
    size = out.stat().st_size if out.exists() else 3_000_000
    if done.code is None or size < 2 * MIN_FSIZE:
        size = 3_000_000
    return size, done.seconds


def tmpfs_works(folder: Path) -> bool:
    mount = folder / "probe-mnt"
    mount.mkdir()
    ok = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mount)], capture_output=True,
                        check=False).returncode == 0
    if ok:
        subprocess.run(["umount", str(mount)], capture_output=True, check=False)
    return ok


def check_disk_result(row: Row, done: Done, limit: int, log: Path) -> None:
    if done.code is None:
        row.hang(f"cell run under a full file system over {RUN_LIMIT_S:.0f} s")
        return
    size = log.stat().st_size if log.exists() else 0
    if done.code == 0 and size < limit:
        row.kind, row.note = "not counted", f"the log ({size} B) stayed under the limit"
        return
    problems = exit_problems(done, {1}) + no_traceback(done.stderr)
    result, bad = parse_json(done.stdout)
    if bad:
        problems.append(bad)
    if result is not None:
        outcome, reason = result.get("outcome"), str(result.get("reason") or "")
        if outcome not in ("aborted", "failed"):
            problems.append((f"outcome {outcome!r}, expected aborted/failed", reason[:200]))
        if not reason.startswith("fault:log"):
            problems.append(("reason does not name the log (fault:log...)", reason[:200]))
        problems += safe_state_problems(result)
        row.extra.update(outcome=outcome, reason=reason[:120], log=result.get("log"),
                         log_error=str(result.get("log_error"))[:160] if result.get("log_error") else None)
    row.fail(problems)


def disk_case(index: int, rng: random.Random, folder: Path, full_size: int, tmpfs: bool,
              repro_dir: Path) -> Row:
    seed = rng.randint(1, 1000)
    limit = rng.randint(MIN_FSIZE, max(MIN_FSIZE + 1, int(FILL_SHARE * full_size)))
    case_dir = folder / f"disk-{'tmpfs' if tmpfs else 'fsize'}-{index}"
    case_dir.mkdir()
    row = Row("disk", "tmpfs" if tmpfs else "fsize", index)
    target_dir = case_dir
    if tmpfs:
        target_dir = case_dir / "mnt"
        target_dir.mkdir()
        size = max(64 * 1024, limit // 4096 * 4096)
        if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(target_dir)],
                          capture_output=True, check=False).returncode != 0:
            row.kind, row.note = "not counted", "mount failed"
            shutil.rmtree(case_dir, ignore_errors=True)
            return row
        _MOUNTS.append(target_dir)
        limit = size
    log = target_dir / "run.mcap"
    argv = [*cell_command(), "run", "--seed", str(seed), "--json", "--out", str(log)]
    cmd = argv if tmpfs else ["prlimit", f"--fsize={limit}", *argv]
    row.repro = {"argv": cmd, "seed": seed, "limit_bytes": limit}
    try:
        done = Spawned(cmd, case_dir, "run").wait(RUN_LIMIT_S)
        row.seconds = done.seconds
        check_disk_result(row, done, limit, log)
    finally:
        if tmpfs:
            subprocess.run(["umount", "-l", str(target_dir)], capture_output=True, check=False)
            with contextlib.suppress(ValueError):
                _MOUNTS.remove(target_dir)
    row.extra.update(seed=seed, limit=limit, exit=done.code)
    if row.kind in ("BUG", "HANG"):
        keep_repro(row, repro_dir, {"stderr.txt": done.stderr[-20000:], "stdout.txt": done.stdout[-20000:]})
    shutil.rmtree(case_dir, ignore_errors=True)
    return row


def family_disk(n: int, seed: int, workers: int, folder: Path,
                repro_dir: Path) -> tuple[list[Row], dict[str, Any]]:
    full_size, full_s = full_log_size(folder)
    n_tmpfs = max(1, n // 5) if tmpfs_works(folder) else 0
    info = {"full_log_bytes": full_size, "full_run_s": round(full_s, 2),
            "fsize_range": [MIN_FSIZE, int(FILL_SHARE * full_size)], "tmpfs": n_tmpfs > 0}
    print(f"disk: a full log is {full_size} B ({full_s:.1f} s); {n} prlimit --fsize cases"
          f"{f', {n_tmpfs} tmpfs cases' if n_tmpfs else ' (tmpfs: mount refused, skipped)'}", flush=True)
    plans = [(i, False) for i in range(n)] + [(n + i, True) for i in range(n_tmpfs)]
    rngs = {i: random.Random(f"disk:{seed}:{i}") for i, _ in plans}
    with ThreadPoolExecutor(max(1, workers)) as pool:
        rows = list(pool.map(lambda p: disk_case(p[0], rngs[p[0]], folder, full_size, p[1], repro_dir), plans))
    return rows, info


# ================================================================================================
# signals: SIGTERM / SIGINT at random moments of realtime runs, SIGTERM to campaigns
# ================================================================================================


def _moment(rng: random.Random, window: tuple[float, float]) -> float:
    return rng.uniform(*EARLY_WINDOW_S) if rng.random() < 0.1 else rng.uniform(*window)


def _is_default_death(code: int | None, signum: int) -> bool:
    return code in (-signum, 128 + signum)


def _sleep_until(spawned: Spawned, at: float, watch: Callable[[], None] | None = None) -> bool:
    """Sleep until perf_counter() >= at; False if the process exited first."""
    while time.perf_counter() < at:
        if spawned.proc.poll() is not None:
            return False
        if watch:
            watch()
        time.sleep(0.05 if watch is None else 0.1)
    return spawned.proc.poll() is None


def signal_run_case(index: int, signum: int, rng: random.Random, folder: Path, repro_dir: Path) -> Row:
    name = signal.Signals(signum).name
    seed, delay = rng.randint(1, 1000), _moment(rng, SIGNAL_WINDOW_S)
    case_dir = folder / f"sig-{name}-{index}"
    case_dir.mkdir()
    log = case_dir / "run.mcap"
    argv = [*cell_command(), "run", "--realtime", "--seed", str(seed), "--json", "--out", str(log)]
    row = Row("signals", name, index, repro={"argv": argv, "signal": name, "after_s": round(delay, 3)})
    spawned = Spawned(argv, case_dir, "run")
    sent = _sleep_until(spawned, spawned.started + delay)
    if sent:
        os.kill(spawned.pid, signum)
    done = spawned.wait(STOP_LIMIT_S if sent else 1.0)
    row.seconds = done.seconds
    row.extra.update(seed=seed, after_s=round(delay, 3), exit=done.code)
    logs = sorted(p.name for p in case_dir.glob("*.mcap"))
    if not sent:
        row.kind, row.note = "not counted", f"exited ({done.code}) before the signal"
    elif done.code is None:
        row.hang(f"no exit {STOP_LIMIT_S:.0f} s after {name}")
    elif _is_default_death(done.code, signum) and not logs:
        row.kind, row.note = "start-up", f"killed by {name} before start-up finished (no log file)"
    elif signum == signal.SIGINT and done.code == 1 and not logs and "KeyboardInterrupt" in done.stderr:
        # Ctrl-C during the imports: Python's default handler, before the CLI was there
        row.kind, row.note = "start-up", "KeyboardInterrupt before start-up finished (no log file)"
    else:
        expected_reason = "signal:SIGTERM" if signum == signal.SIGTERM else "operator_abort"
        problems = exit_problems(done, {1}) + no_traceback(done.stderr)
        if _is_default_death(done.code, signum):
            problems.append((f"killed by {name} (default action) after the log was created", ", ".join(logs)))
        result, bad = parse_json(done.stdout)
        if bad:
            problems.append(bad)
        if result is not None:
            if result.get("outcome") != "aborted":
                problems.append((f"outcome {result.get('outcome')!r}, expected aborted", str(result.get("reason"))))
            if result.get("reason") != expected_reason:
                problems.append((f"reason is not {expected_reason}", str(result.get("reason"))[:200]))
            problems += safe_state_problems(result)
            row.extra.update(outcome=result.get("outcome"), reason=str(result.get("reason"))[:120])
        log_problems, _ = check_log(log)
        problems += log_problems
        row.fail(problems)
    if row.kind in ("BUG", "HANG"):
        keep_repro(row, repro_dir, {"stderr.txt": done.stderr[-20000:], "stdout.txt": done.stdout[-20000:]})
    shutil.rmtree(case_dir, ignore_errors=True)
    return row


class Descendants:
    """The descendants of a process, collected while it runs (a worker reparented to init stays known)."""

    def __init__(self, pid: int) -> None:
        import psutil

        self.psutil = psutil
        self.pid = pid
        self.seen: dict[int, float] = {}  # pid -> create_time

    def collect(self) -> None:
        with contextlib.suppress(self.psutil.Error):
            for child in self.psutil.Process(self.pid).children(recursive=True):
                with contextlib.suppress(self.psutil.Error):
                    self.seen.setdefault(child.pid, child.create_time())

    def alive(self) -> list[int]:
        living = []
        for pid, created in self.seen.items():
            with contextlib.suppress(self.psutil.Error):
                process = self.psutil.Process(pid)
                if process.create_time() == created and process.status() != self.psutil.STATUS_ZOMBIE:
                    living.append(pid)
        return living

    def kill(self) -> None:
        for pid in self.alive():
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)


def campaign_argv(seed: int, out: Path) -> list[str]:
    return [*cell_command(), "campaign", "--trials", "4", "--workers", "2", "--seed", str(seed), "--out", str(out),
            "--json"]


def campaign_case(index: int, rng: random.Random, folder: Path, window: tuple[float, float],
                  repro_dir: Path) -> Row:
    seed = rng.randint(1, 1000)
    delay = rng.uniform(*EARLY_WINDOW_S) if rng.random() < 0.1 else rng.uniform(*window)
    case_dir = folder / f"campaign-{index}"
    case_dir.mkdir()
    out = case_dir / "campaign"
    argv = campaign_argv(seed, out)
    row = Row("signals", "campaign", index, repro={"argv": argv, "signal": "SIGTERM", "after_s": round(delay, 3)})
    spawned = Spawned(argv, case_dir, "campaign")
    family = Descendants(spawned.pid)
    sent = _sleep_until(spawned, spawned.started + delay, family.collect)
    family.collect()
    if sent:
        os.kill(spawned.pid, signal.SIGTERM)
    stop_by = time.perf_counter() + (STOP_LIMIT_S if sent else 1.0)
    while spawned.proc.poll() is None and time.perf_counter() < stop_by:
        family.collect()
        time.sleep(0.1)
    exited = time.perf_counter()
    # who of the campaign outlives the parent, and for how long (up to SURVIVE_S)
    last_alive = 0.0
    while time.perf_counter() - exited < SURVIVE_S:
        if not family.alive():
            break
        last_alive = time.perf_counter() - exited
        time.sleep(0.1)
    survivors = family.alive()
    family.kill()
    done = spawned.wait(0.1)
    row.seconds = done.seconds
    row.extra.update(seed=seed, after_s=round(delay, 3), exit=done.code, processes=len(family.seen),
                     survivors=len(survivors), outlived_s=round(last_alive, 2))
    logs = sorted(out.rglob("*.mcap")) if out.exists() else []
    if not sent:
        row.kind, row.note = "not counted", f"the campaign ended ({done.code}) before the signal"
    elif done.code is None:
        row.hang(f"campaign still running {STOP_LIMIT_S:.0f} s after SIGTERM")
    elif _is_default_death(done.code, signal.SIGTERM) and not logs and not survivors:
        row.kind, row.note = "start-up", "killed by SIGTERM before start-up finished (no log file)"
    elif done.code == 0 and not survivors and _trials_ended_before_signal(done.stdout):
        # The CLI's rule: a signal after the last trial (while the summary is written) interrupts nothing.
        # The paper world's trials differ in length, so the window measured on the reference campaign can
        # outlast another seed's trials.
        row.kind, row.note = "not counted", "every trial had ended before the signal (the summary was being written)"
    else:
        problems = exit_problems(done, {1}) + no_traceback(done.stderr)
        if survivors:
            problems.append((f"campaign processes alive {SURVIVE_S:.0f} s after the parent exited",
                             f"{len(survivors)} of {len(family.seen)}"))
        for path in logs:
            if path.name.endswith(".partial.mcap"):
                problems.append(("a trial's .partial.mcap left behind", path.name))
                continue
            log_problems, summary = check_log(path)
            problems += [(f"trial log: {s}", f"{path.name}: {d}") for s, d in log_problems]
            if summary is not None and summary.get("outcome") != "success":
                problems += [(f"trial: {s}", f"{path.name}: {d}") for s, d in safe_state_problems(summary)]
        row.extra["trial_logs"] = len(logs)
        row.fail(problems)
    if row.kind in ("BUG", "HANG"):
        keep_repro(row, repro_dir, {"stderr.txt": done.stderr[-20000:], "stdout.txt": done.stdout[-20000:]})
    shutil.rmtree(case_dir, ignore_errors=True)
    return row


def _trials_ended_before_signal(stdout: str) -> bool:
    """True if the campaign's JSON summary says every planned trial ran to its end, not interrupted."""
    try:
        summary = json.loads(stdout)
    except ValueError:
        return False
    return (isinstance(summary, dict) and summary.get("interrupted") is False
            and summary.get("trials") == summary.get("trials_planned"))


def family_signals(n_term: int, n_int: int, n_campaign: int, seed: int, workers: int, folder: Path,
                   repro_dir: Path) -> tuple[list[Row], dict[str, Any]]:
    info: dict[str, Any] = {"run_window_s": list(SIGNAL_WINDOW_S), "early_window_s": list(EARLY_WINDOW_S),
                            "early_share": 0.1}
    window = (0.3, 10.0)
    if n_campaign:
        ref = folder / "reference-campaign"
        ref.mkdir()
        done = Spawned(campaign_argv(1, ref / "campaign"), ref, "campaign").wait(RUN_LIMIT_S)
        window = (0.3, max(1.0, 0.9 * done.seconds))
        info.update(campaign_reference_s=round(done.seconds, 2), campaign_reference_exit=done.code,
                    campaign_window_s=[window[0], round(window[1], 2)])
        shutil.rmtree(ref, ignore_errors=True)
    print(f"signals: {n_term} SIGTERM + {n_int} SIGINT of cell run --realtime at {SIGNAL_WINDOW_S[0]}-"
          f"{SIGNAL_WINDOW_S[1]:.0f} s (a tenth at 0-0.5 s), {n_campaign} SIGTERM of cell campaign at "
          f"{window[0]}-{window[1]:.1f} s; {3 * workers} at once", flush=True)
    plans: list[tuple[str, int]] = ([("SIGTERM", i) for i in range(n_term)] + [("SIGINT", i) for i in range(n_int)]
                                    + [("campaign", i) for i in range(n_campaign)])

    def one(plan: tuple[str, int]) -> Row:
        kind, i = plan
        rng = random.Random(f"signals:{kind}:{seed}:{i}")
        if kind == "campaign":
            return campaign_case(i, rng, folder, window, repro_dir)
        return signal_run_case(i, signal.Signals[kind], rng, folder, repro_dir)

    # campaigns use both cores: run them after the realtime runs, one at a time
    with ThreadPoolExecutor(max(1, 3 * workers)) as pool:
        rows = list(pool.map(one, [p for p in plans if p[0] != "campaign"]))
    rows += [one(p) for p in plans if p[0] == "campaign"]
    return rows, info


# ================================================================================================
# values: extreme-but-valid config values and CLI numbers, in-process, in worker processes
# ================================================================================================


def check_values_case(case: ValuesCase, folder: Path) -> dict[str, Any]:
    """One case in this worker: the verdict as a plain dict (kind, problems)."""
    for item in folder.iterdir():
        if item.is_dir():
            shutil.rmtree(item, ignore_errors=True)
        else:
            item.unlink(missing_ok=True)
    config = folder / "case.toml"
    config.write_text(case.toml)
    argv = ["run", "--config", str(config), "--json", "--out", str(folder / "run.mcap"), *case.cli]
    started = time.perf_counter()
    cli = run_cli(argv)
    code, stdout, stderr, exc, text = cli.code, cli.stdout, cli.stderr, cli.exc, cli.exception or ""
    seconds = time.perf_counter() - started
    problems: list[Problem] = []
    kind = "ok"
    if exc is not None:
        problems.append((f"exception out of main: {exception_signature(exc)}", text[-1500:]))
    problems += no_traceback(stderr)
    if exc is None and code not in (0, 1, 2):
        problems.append((f"exit {code!r}, expected 0/1/2", stderr[-300:]))
    if code == 2 and exc is None:
        kind = "refused"
        bad = one_error_line(stderr)
        if bad:
            problems.append(bad)
    elif code in (0, 1) and exc is None:
        result, bad = parse_json(stdout)
        if bad:
            problems.append(bad)
        if result is not None:
            outcome = result.get("outcome")
            if code == 0:
                problems += success_problems(result, config)
            else:
                if outcome not in ("aborted", "failed", "rejected"):
                    problems.append((f"exit 1 with outcome {outcome!r}", ""))
                problems += safe_state_problems(result)
    if problems:
        kind = "BUG"
    return {"index": case.index, "kind": kind, "problems": problems, "seconds": seconds, "exit": code}


def success_problems(result: dict[str, Any], config_path: Path) -> list[Problem]:
    """Exit 0: a success, bonded, its true errors inside the configured acceptance tolerances."""
    from cell.config import load_config

    if result.get("outcome") != "success":
        return [(f"exit 0 with outcome {result.get('outcome')!r}", "")]
    process = load_config(config_path).process
    truth = result.get("truth")
    if not isinstance(truth, dict):
        return [("success without a truth", "")]
    problems: list[Problem] = []
    if truth.get("bonded") is not True:
        problems.append(("success with truth.bonded not true", f"{truth}"[:300]))
    for key, default in DEFAULT_TOLERANCES.items():
        limit = float(getattr(process, key, default))
        error = truth.get(TRUTH_OF[key])
        if not isinstance(error, (int, float)) or not abs(error) <= limit:
            problems.append((f"success with truth.{TRUTH_OF[key]} outside process.{key}", f"{error!r} > {limit}"))
    return problems


def _values_worker(conn: Connection, folder: str) -> None:
    with contextlib.suppress(ValueError, OSError):
        resource.setrlimit(resource.RLIMIT_AS, (WORKER_MEMORY, WORKER_MEMORY))
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the harness's Ctrl-C ends the pool, not a case
    here = Path(folder)
    here.mkdir(parents=True, exist_ok=True)
    os.chdir(here)
    import cell.cli  # noqa: F401 - once per worker
    from benchmarks.safe_stop_cases import ValuesCase as Case

    check_values_case(Case(-1, {"run.max_sim_time_s": 1.0}, ["--seed", "1"], False, 60.0), here)  # warm-up
    conn.send("ready")
    while True:
        case = conn.recv()
        if case is None:
            break
        try:
            verdict = check_values_case(case, here)
        except Exception:  # the harness itself: report it, do not die
            verdict = {"index": case.index, "kind": "BUG", "seconds": 0.0, "exit": None,
                       "problems": [("harness error", traceback.format_exc()[-1500:])]}
        conn.send(verdict)


@dataclass
class _Slot:
    process: Any
    conn: Connection
    folder: Path
    case: ValuesCase | None = None
    started: float = 0.0


def run_values_pool(cases: list[ValuesCase], workers: int, folder: Path) -> list[dict[str, Any]]:
    """Every case through `workers` forked workers; a case past its limit is a HANG (worker replaced)."""
    ctx = multiprocessing.get_context("fork")
    pending = list(reversed(cases))
    verdicts: list[dict[str, Any]] = []
    serial = 0

    def start() -> _Slot:
        nonlocal serial
        serial += 1
        here = folder / f"worker-{serial}"
        parent, child = ctx.Pipe()
        process = ctx.Process(target=_values_worker, args=(child, str(here)), daemon=True)
        process.start()
        child.close()
        if not parent.poll(300) or parent.recv() != "ready":
            process.kill()
            raise RuntimeError("a values worker did not start")
        return _Slot(process, parent, here)

    def replace(slot: _Slot) -> None:
        slot.process.kill()
        slot.process.join(10)
        shutil.rmtree(slot.folder, ignore_errors=True)
        fresh = start()
        slot.process, slot.conn, slot.folder = fresh.process, fresh.conn, fresh.folder

    def feed(slot: _Slot) -> None:
        slot.case = pending.pop() if pending else None
        if slot.case is not None:
            slot.started = time.monotonic()
            slot.conn.send(slot.case)

    slots = [start() for _ in range(max(1, min(workers, len(cases))))]
    try:
        for slot in slots:
            feed(slot)
        last_print = time.monotonic()
        while any(s.case is not None for s in slots):
            busy = [s for s in slots if s.case is not None]
            deadline = min(s.started + s.case.limit_s for s in busy if s.case)
            ready = wait([s.conn for s in busy], timeout=max(0.0, deadline - time.monotonic()))
            for slot in busy:
                assert slot.case is not None
                if slot.conn in ready:
                    try:
                        verdicts.append(slot.conn.recv())
                    except EOFError:  # the worker died: a crash of the interpreter, the memory limit
                        verdicts.append({"index": slot.case.index, "kind": "BUG", "exit": None,
                                         "seconds": time.monotonic() - slot.started,
                                         "problems": [(f"worker died (exit {slot.process.exitcode})", "")]})
                        replace(slot)
                    feed(slot)
                elif time.monotonic() - slot.started > slot.case.limit_s:
                    verdicts.append({"index": slot.case.index, "kind": "HANG", "exit": None,
                                     "seconds": slot.case.limit_s,
                                     "problems": [(f"HANG: over {slot.case.limit_s:g} s", "")]})
                    replace(slot)
                    feed(slot)
            if time.monotonic() - last_print > 30:
                last_print = time.monotonic()
                counts = Counter(v["kind"] for v in verdicts)
                print(f"  values: {len(verdicts)}/{len(cases)} cases, {counts.get('BUG', 0)} BUG, "
                      f"{counts.get('HANG', 0)} HANG", file=sys.stderr, flush=True)
    finally:
        for slot in slots:
            with contextlib.suppress(OSError, BrokenPipeError, ValueError):
                slot.conn.send(None)
        for slot in slots:
            slot.process.join(5)
            if slot.process.is_alive():
                slot.process.kill()
                slot.process.join(5)
    return verdicts


def family_values(n: int, seed: int, workers: int, folder: Path, repro_dir: Path) -> tuple[list[Row], dict[str, Any]]:
    all_levers = levers()
    cases = [values_case(seed, i, all_levers) for i in range(n)]
    full = sum(c.full for c in cases)
    print(f"values: {n} cases over {len(all_levers)} config values ({full} whole assemblies); limit 10 s a "
          f"case, 60 s for whole assemblies and sim times over 30 s; {workers} workers", flush=True)
    verdicts = run_values_pool(cases, workers, folder)
    by_index = {c.index: c for c in cases}
    rows: list[Row] = []
    kept: set[str] = set()
    for verdict in sorted(verdicts, key=lambda v: v["index"]):
        case = by_index[verdict["index"]]
        row = Row("values", "full" if case.full else "short", case.index, kind=verdict["kind"],
                  problems=[(str(p[0]), str(p[1])) for p in verdict["problems"]], seconds=verdict["seconds"],
                  levers=case.levers(), extra={"exit": verdict.get("exit")})
        if row.kind in ("BUG", "HANG"):
            row.repro = {"argv": ["cell", "run", "--config", "case.toml", "--json", "--out", "run.mcap", *case.cli],
                         "toml": case.toml, "limit_s": case.limit_s}
            fresh = [s for s, _ in row.problems if s not in kept]
            if fresh or row.kind == "HANG" and sum(r.kind == "HANG" for r in rows) < 20:
                keep_repro(row, repro_dir, {"case.toml": case.toml})
                kept.update(fresh)
        rows.append(row)
    info = {"levers": len(all_levers), "whole_assemblies": full, "limit_s": {"short": 10.0, "full_or_long": 60.0},
            "worker_memory_limit_bytes": WORKER_MEMORY}
    return rows, info


# ================================================================================================
# concurrent: two writers of one --out; overwrites of a complete log
# ================================================================================================


def same_out_case(index: int, rng: random.Random, folder: Path, repro_dir: Path) -> Row:
    case_dir = folder / f"same-out-{index}"
    case_dir.mkdir()
    log = case_dir / "same.mcap"
    seeds = (rng.randint(1, 1000), rng.randint(1, 1000))
    argvs = [[*cell_command(), "run", "--seed", str(s), "--json", "--out", str(log)] for s in seeds]
    row = Row("concurrent", "same-out", index, repro={"argv": argvs})
    runs = [Spawned(argv, case_dir, f"run{k}") for k, argv in enumerate(argvs)]
    dones = [r.wait(RUN_LIMIT_S) for r in runs]
    row.seconds = max(d.seconds for d in dones)
    codes = [d.code for d in dones]
    row.extra["exits"] = codes
    if None in codes:
        row.hang(f"a cell run with a shared --out over {RUN_LIMIT_S:.0f} s")
    else:
        problems: list[Problem] = []
        ran = [d for d in dones if d.code in (0, 1)]
        refused = [d for d in dones if d.code == 2]
        if len(ran) != 1 or len(refused) != 1:
            problems.append((f"exits {sorted(c for c in codes if c is not None)}: not one run and one refusal", ""))
        for d in dones:
            problems += no_traceback(d.stderr)
        for d in refused:
            bad = one_error_line(d.stderr)
            if bad:
                problems.append(bad)
            elif not HELD_WORDS.search(d.stderr):
                problems.append(("the refusal does not say the log is held by another run", d.stderr.strip()[:300]))
        log_problems, _ = check_log(log)
        problems += [(f"surviving log: {s}", d) for s, d in log_problems]
        row.fail(problems)
    if row.kind in ("BUG", "HANG"):
        keep_repro(row, repro_dir, {f"stderr{k}.txt": d.stderr[-10000:] for k, d in enumerate(dones)})
    shutil.rmtree(case_dir, ignore_errors=True)
    return row


def kill_existing_case(index: int, rng: random.Random, folder: Path, reference: Path, run_s: float,
                       repro_dir: Path) -> Row:
    case_dir = folder / f"kill-existing-{index}"
    case_dir.mkdir()
    log = case_dir / "existing.mcap"
    shutil.copyfile(reference, log)
    before = sha256(log)
    seed, delay = rng.randint(1, 1000), rng.uniform(0.3, max(0.5, 0.8 * run_s))
    argv = [*cell_command(), "run", "--seed", str(seed), "--out", str(log)]
    row = Row("concurrent", "kill-existing", index, repro={"argv": argv, "sigkill_after_s": round(delay, 3)})
    spawned = Spawned(argv, case_dir, "run")
    sent = _sleep_until(spawned, spawned.started + delay)
    if sent:
        os.kill(spawned.pid, signal.SIGKILL)
    done = spawned.wait(RUN_LIMIT_S)
    row.seconds = done.seconds
    row.extra.update(after_s=round(delay, 3), exit=done.code, left=sorted(p.name for p in case_dir.glob("*.mcap")))
    if not sent:
        row.kind, row.note = "not counted", f"the run ended ({done.code}) before the kill"
    elif sha256(log) != before:
        row.fail([("SIGKILL of cell run --out X changed the complete old X",
                   f"{log.stat().st_size if log.exists() else 'missing'} B now")])
    if row.kind == "BUG":
        keep_repro(row, repro_dir)
    shutil.rmtree(case_dir, ignore_errors=True)
    return row


def self_overwrite_case(index: int, sub: str, folder: Path, reference: Path, repro_dir: Path) -> Row:
    """`cell rerun X --out X` / `cell logs recover X -o X` (case 1: the output spelt DIR/./X): refused, X kept."""
    case_dir = folder / f"{sub}-{index}"
    case_dir.mkdir()
    log = case_dir / "x.mcap"
    shutil.copyfile(reference, log)
    before = sha256(log)
    target = str(log) if index % 2 == 0 else str(case_dir / "." / "x.mcap")
    if sub == "rerun-self":
        argv = [*cell_command(), "rerun", str(log), "--out", target]
    else:
        argv = [*cell_command(), "logs", "recover", str(log), "-o", target]
    row = Row("concurrent", sub, index, repro={"argv": argv})
    done = Spawned(argv, case_dir, "cmd").wait(RUN_LIMIT_S)
    row.seconds = done.seconds
    row.extra["exit"] = done.code
    if done.code is None:
        row.hang(f"{sub} over {RUN_LIMIT_S:.0f} s")
    else:
        problems = exit_problems(done, {2}) + no_traceback(done.stderr)
        if done.code == 2:
            bad = one_error_line(done.stderr)
            if bad:
                problems.append(bad)
        if sha256(log) != before:
            problems.append(("the input log was changed", f"{log.stat().st_size if log.exists() else 'missing'} B now"))
        row.fail(problems)
    if row.kind in ("BUG", "HANG"):
        keep_repro(row, repro_dir, {"stderr.txt": done.stderr[-10000:]})
    shutil.rmtree(case_dir, ignore_errors=True)
    return row


def family_concurrent(n: int, seed: int, workers: int, folder: Path,
                      repro_dir: Path) -> tuple[list[Row], dict[str, Any]]:
    reference = folder / "reference.mcap"
    done = Spawned([*cell_command(), "run", "--seed", "1", "--out", str(reference)], folder,
                   "reference").wait(RUN_LIMIT_S)
    info = {"reference_run_s": round(done.seconds, 2), "reference_exit": done.code}
    n_other = max(1, n // 2)
    print(f"concurrent: {n} pairs on one --out, {n_other} SIGKILLs over a complete log, "
          f"{max(2, n_other // 2)} each of rerun / recover onto their input", flush=True)
    if not reference.exists():
        print("  no reference log: only the pairs run", flush=True)
    rows = []
    for i in range(n):  # each pair takes both cores: one pair at a time
        rows.append(same_out_case(i, random.Random(f"same-out:{seed}:{i}"), folder, repro_dir))
    if reference.exists():
        for i in range(n_other):
            rows.append(kill_existing_case(i, random.Random(f"kill:{seed}:{i}"), folder, reference, done.seconds,
                                           repro_dir))
        for sub in ("rerun-self", "recover-self"):
            rows += [self_overwrite_case(i, sub, folder, reference, repro_dir) for i in range(max(2, n_other // 2))]
    return rows, info


# ================================================================================================
# Summaries, the table, the results file
# ================================================================================================

KINDS = ("ok", "refused", "start-up", "not counted", "BUG", "HANG")


def _short(text: str, n: int = 300) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= n else text[:n] + "..."


def summarise(family: str, rows: list[Row], wall_s: float, info: dict[str, Any]) -> dict[str, Any]:
    subs: dict[str, Any] = {}
    for sub in dict.fromkeys(r.sub for r in rows):
        mine = [r for r in rows if r.sub == sub]
        counts = Counter(r.kind for r in mine)
        signatures: dict[str, dict[str, Any]] = {}
        for row in mine:
            for sig, detail in dict.fromkeys((s, d) for s, d in row.problems):
                entry = signatures.setdefault(sig, {"signature": sig, "cases": 0, "example": None, "levers": Counter()})
                entry["cases"] += 1
                entry["levers"].update(row.levers)
                if entry["example"] is None or (not entry["example"].get("repro_dir") and row.repro.get("dir")):
                    entry["example"] = {"case": row.case, "detail": _short(detail),
                                        "argv": row.repro.get("argv"), "repro_dir": row.repro.get("dir"),
                                        **({"toml": row.repro["toml"][:600]} if "toml" in row.repro else {}),
                                        **{k: v for k, v in row.repro.items() if k not in ("argv", "dir", "toml")}}
        ranked = sorted(signatures.values(), key=lambda e: -e["cases"])
        for entry in ranked:
            entry["levers"] = dict(entry["levers"].most_common(8)) if entry["levers"] else None
        seconds = [r.seconds for r in mine]
        subs[sub] = {"cases": len(mine), **{k: counts.get(k, 0) for k in KINDS},
                     "case_s_mean": round(sum(seconds) / len(seconds), 2) if seconds else None,
                     "case_s_max": round(max(seconds), 2) if seconds else None,
                     "signatures": ranked[:30], "more_signatures": max(0, len(ranked) - 30)}
        if family in ("disk", "signals", "concurrent"):
            subs[sub]["rows"] = [{"case": r.case, "kind": r.kind, **r.extra,
                                  "failed": [s for s, _ in r.problems][:6], **({"note": r.note} if r.note else {})}
                                 for r in mine]
    return {"wall_s": round(wall_s, 1), "info": info, "subfamilies": subs}


def print_tables(results: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    console = Console(width=160)
    for family, summary in results.items():
        table = Table(title=f"safe_stop: {family} (wall {summary['wall_s']:.0f} s)")
        for column in ("sub-family", "cases", *KINDS, "case s mean / max"):
            table.add_column(column, justify="left" if column == "sub-family" else "right")
        for sub, s in summary["subfamilies"].items():
            table.add_row(sub, str(s["cases"]), *(f"[bold red]{s[k]}[/]" if k in ("BUG", "HANG") and s[k] else str(s[k])
                                                  for k in KINDS), f"{s['case_s_mean']} / {s['case_s_max']}")
        console.print(table)
        for sub, s in summary["subfamilies"].items():
            for entry in s["signatures"][:15]:
                example = entry["example"] or {}
                detail = _short(example.get("detail") or "", 120)
                console.print(f"  [red]{sub}[/]: {entry['cases']:5d} x {entry['signature']}"
                              + (f"  [dim]({escape(detail)})[/]" if detail else ""),
                              highlight=False, markup=True, soft_wrap=True)
            if len(s["signatures"]) > 15 or s["more_signatures"]:
                console.print(f"  {sub}: ... {len(s['signatures']) - 15 + s['more_signatures']} more signatures")


def _interrupt(signum: int, frame: Any) -> None:
    """SIGTERM to the harness: as Ctrl-C (clean up, write what was measured)."""
    raise KeyboardInterrupt


def machine() -> dict[str, Any]:
    return {"platform": platform.platform(), "machine": platform.machine(), "cores": os.cpu_count(),
            "python": platform.python_version(), "load_average": [round(x, 2) for x in os.getloadavg()]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("family", choices=("disk", "signals", "values", "concurrent", "all"))
    parser.add_argument("--cases", type=int, help="cases of every sub-family (defaults: see the docstring)")
    parser.add_argument("--seed", type=int, default=10, help="seed of the cases")
    parser.add_argument("--workers", type=int, default=2, help="processes at once (signals: 3x this)")
    parser.add_argument("--repro-dir", type=Path, default=Path("/tmp/safe_stop_repro"))
    parser.add_argument("--results", type=Path, default=RESULTS, help="the results file to write")
    parser.add_argument("--no-write", action="store_true", help="write no results file")
    args = parser.parse_args(argv)
    n = args.cases
    families = ("disk", "signals", "values", "concurrent") if args.family == "all" else (args.family,)
    args.repro_dir.mkdir(parents=True, exist_ok=True)
    load_before = os.getloadavg()
    started = time.perf_counter()
    results: dict[str, Any] = {}
    previous = signal.signal(signal.SIGTERM, _interrupt)
    folder = Path(tempfile.mkdtemp(prefix="safe_stop-"))
    interrupted = False
    try:
        for family in families:
            here = folder / family
            here.mkdir()
            t0 = time.perf_counter()
            if family == "disk":
                rows, info = family_disk(n if n is not None else 50, args.seed, args.workers, here, args.repro_dir)
            elif family == "signals":
                rows, info = family_signals(n if n is not None else 50, n if n is not None else 20,
                                            n if n is not None else 10, args.seed, args.workers, here, args.repro_dir)
            elif family == "values":
                rows, info = family_values(n if n is not None else 10_000, args.seed, args.workers, here,
                                           args.repro_dir)
            else:
                rows, info = family_concurrent(n if n is not None else 10, args.seed, args.workers, here,
                                               args.repro_dir)
            results[family] = summarise(family, rows, time.perf_counter() - t0, info)
            results[family]["run"] = {"cases": n, "seed": args.seed, "workers": args.workers,
                                      "load_average_after": [round(x, 2) for x in os.getloadavg()]}
            print_tables({family: results[family]})
            shutil.rmtree(here, ignore_errors=True)
    except KeyboardInterrupt:
        interrupted = True
        print("interrupted: cleaning up", file=sys.stderr)
    finally:
        kill_everything()
        shutil.rmtree(folder, ignore_errors=True)
        signal.signal(signal.SIGTERM, previous)
    wall_s = time.perf_counter() - started
    report = {"benchmark": "safe_stop (issue 10)", "family": args.family, "cases": n, "seed": args.seed,
              "workers": args.workers, "interrupted": interrupted, "wall_s": round(wall_s, 1),
              "machine": {**machine(), "load_average_before": [round(x, 2) for x in load_before]},
              "source": source_state(), "repro_dir": str(args.repro_dir), "families": results}
    if not args.no_write and results:
        # a run of one family replaces that family's section and keeps the others' (each says how it ran)
        with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
            earlier = json.loads(args.results.read_text())
            kept = {k: v for k, v in earlier["families"].items() if k not in results}
            for summary in kept.values():
                summary.setdefault("source", earlier.get("source"))
                summary.setdefault("machine", earlier.get("machine"))
            report["families"] = {**kept, **results}
        for summary in results.values():
            summary["source"], summary["machine"] = report["source"], report["machine"]
        args.results.parent.mkdir(exist_ok=True)
        text = json.dumps(report, indent=1, default=str)
        args.results.write_text(text + "\n")
        print(f"written to {args.results} ({len(text) // 1024} KB); reproducers under {args.repro_dir}")
    bad = sum(s["BUG"] + s["HANG"] for f in results.values() for s in f["subfamilies"].values())
    print(f"{bad} cases BUG or HANG in {wall_s:.0f} s")
    return 1 if bad or interrupted else 0


if __name__ == "__main__":
    raise SystemExit(main())
