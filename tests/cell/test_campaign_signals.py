"""Campaigns stopped from outside and campaign folders: SIGTERM mid-trial (every trial ends in its safe stop
with a complete log, exit 1, no worker left), SIGKILL of the parent (its workers stop within 5 s), and
`--out`: a non-empty folder refused, `--resume`, `--force`, a file refused.

The real campaigns here are short (three trials of the paper profile, two workers), run as subprocesses."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from cell.campaign import run_campaign
from cell.campaign_plan import MAX_TRIALS, CampaignError, TrialSpec, plan_campaign, trial_seeds
from cell.campaign_report import CAMPAIGN_JSON, open_folder, plan_record
from cell.campaign_stop import StopRequest
from cell.cli import main
from cell.config import CellConfig
from logs.reader import read_log

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")

CELL = [sys.executable, "-m", "cell.cli"]
ARGS = ["campaign", "--trials", "3", "--workers", "2", "--seed", "5", "--profile", "paper", "--json"]


# --- processes ---------------------------------------------------------------------------------


def _children(pid: int) -> set[int]:
    """The descendants of `pid` (read from /proc)."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            parents[int(entry.name)] = int(fields[1])
    found: set[int] = set()
    frontier = {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie has exited (nobody reaps an orphan in some containers)


def _final_logs(out: Path) -> list[Path]:
    return sorted(p for p in out.rglob("trial-*.mcap") if not p.name.endswith(".partial.mcap"))


def _start(out: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen([*CELL, *ARGS, "--out", str(out), *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True, cwd=Path(__file__).resolve().parents[2])


def _in_flight(out: Path) -> list[Path]:
    return sorted(out.rglob("trial-*.partial.mcap"))


def _mid_trial(proc: subprocess.Popen[str], out: Path) -> set[int]:
    """Wait until the first trial has ended (its log has its final name) and another is in flight (its log
    still has its partial name): two trials on two workers may end within moments of each other."""
    deadline = time.monotonic() + 120
    while not (_final_logs(out) and _in_flight(out)):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no trial ended with another in flight within 120 s"
        time.sleep(0.05)
    time.sleep(0.3)  # the trial in flight is ticking: its run's signal handlers are in
    workers = _children(proc.pid)
    assert workers, "the campaign has no worker processes"
    return workers


def _gone_within(pids: set[int], seconds: float) -> float:
    start = time.monotonic()
    while any(_alive(pid) for pid in pids):
        elapsed = time.monotonic() - start
        assert elapsed < seconds, f"still alive {elapsed:.1f} s after: {sorted(p for p in pids if _alive(p))}"
        time.sleep(0.05)
    return time.monotonic() - start


def _check_logs(out: Path) -> dict[str, dict[str, Any]]:
    """Every trial log is a complete, indexed MCAP with a run summary; a run that did not succeed ended in the
    safe stop (nothing moving, UV off). Returns the summaries by log name."""
    summaries = {}
    for path in _final_logs(out):
        contents = read_log(path)
        assert contents.indexed, (path, contents.problems)
        assert not contents.truncated, (path, contents.problems)
        summary = contents.last("/run/summary")
        assert summary is not None, path
        if summary["outcome"] != "success":
            # The safe stop (aborted), or the final inspection refused a part assembled to the end (rejected:
            # the paper profile settles to Table I's tolerances, which its inspection may find a hair beyond).
            assert summary["outcome"] in ("aborted", "rejected"), summary
            assert summary["final_state"]["stages_moving"] == [], summary
            assert not summary["final_state"]["uv_on"], summary
            assert summary["final_state"]["safe"] is True, summary
        summaries[path.name] = summary
    return summaries


@pytest.fixture(scope="module")
def terminated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess[str], float]:
    """A campaign sent SIGTERM mid-trial: its folder, its exit, how long its workers outlived it."""
    out = tmp_path_factory.mktemp("terminated") / "campaign"
    proc = _start(out)
    workers = _mid_trial(proc, out)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    outlived = _gone_within(workers, 5.0)
    return out, subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr), outlived


def test_sigterm_mid_trial_ends_every_trial_in_its_safe_stop(
        terminated: tuple[Path, subprocess.CompletedProcess[str], float]) -> None:
    out, done, outlived = terminated
    assert done.returncode == 1, done.stderr
    assert "Traceback" not in done.stderr
    assert "interrupted (signal:SIGTERM)" in done.stderr
    summary = json.loads(done.stdout)
    assert summary["interrupted"] is True
    assert summary["stop_reason"] == "signal:SIGTERM"
    assert summary["trials"] < summary["trials_planned"] or "signal:SIGTERM" in summary["failures_by_reason"]
    logs = _check_logs(out)
    assert any(s["reason"] == "signal:SIGTERM" for s in logs.values()), logs  # a trial stopped mid-way
    results = [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]
    assert {Path(r["log"]).name for r in results} == set(logs)  # each trial that ran: its result and its log
    assert json.loads((out / "summary.json").read_text())["interrupted"] is True
    assert outlived < 5.0


def test_ctrl_c_to_the_whole_group_ends_every_trial_in_its_safe_stop(tmp_path: Path) -> None:
    out = tmp_path / "campaign"
    proc = _start(out)
    workers = _mid_trial(proc, out)
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the parent and every worker get it
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 1, stderr
    assert "Traceback" not in stderr
    assert "KeyboardInterrupt" not in stderr
    assert json.loads(stdout)["interrupted"] is True
    logs = _check_logs(out)
    assert any(s["reason"] == "operator_abort" for s in logs.values()), logs
    assert not any("KeyboardInterrupt" in s["reason"] for s in logs.values()), logs
    _gone_within(workers, 5.0)


def test_resume_runs_the_trials_not_complete(terminated: tuple[Path, subprocess.CompletedProcess[str], float],
                                             tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "campaign"
    shutil.copytree(terminated[0], out)
    before = {r["trial"]: r for r in map(json.loads, (out / "trials.jsonl").read_text().splitlines())}
    kept = {t: r for t, r in before.items() if r["reason"] != "signal:SIGTERM"}
    # another plan: refused, nothing changed
    assert main(["campaign", "--trials", "3", "--workers", "2", "--seed", "6", "--profile", "paper",
                 "--out", str(out), "--resume"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cell: error:"), err
    assert err.count("\n") == 1, err
    assert "seed: 6 now, 5" in err, err
    assert main(["campaign", *ARGS[1:-1], "--out", str(out), "--resume", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (summary["trials"], summary["interrupted"], summary["trials_resumed"]) == (3, False, len(kept))
    assert summary["trial_seeds"] == trial_seeds(5, 3)
    after = {r["trial"]: r for r in map(json.loads, (out / "trials.jsonl").read_text().splitlines())}
    assert sorted(after) == [0, 1, 2]
    for trial, result in kept.items():
        assert after[trial] == result  # not run again
    assert all(r["reason"] != "signal:SIGTERM" for r in after.values())
    assert len(_check_logs(out)) == 3


@pytest.mark.parametrize("engine", [
    "local",
    pytest.param("dask", marks=pytest.mark.skipif(importlib.util.find_spec("distributed") is None,
                                                  reason="dask.distributed not installed")),
])
def test_sigkill_of_the_parent_stops_its_workers_within_5_s(engine: str, tmp_path: Path) -> None:
    out = tmp_path / "campaign"
    proc = _start(out, "--engine", engine)
    workers = _mid_trial(proc, out)
    proc.kill()
    proc.communicate(timeout=30)
    outlived = _gone_within(workers, 5.0)
    print(f"workers outlived the parent by {outlived:.2f} s")
    logs = _check_logs(out)
    assert any(s["reason"] == "signal:SIGTERM" for s in logs.values()), logs  # the trial in flight stopped safely


# --- the local engine with fake trials ---------------------------------------------------------


def slow_trial(spec: TrialSpec) -> dict[str, Any]:
    time.sleep(0.3)
    return {"point": spec.point, "trial": spec.trial, "seed": spec.seed, "outcome": "success", "reason": "",
            "log": spec.out}


def test_a_stop_starts_no_further_trial() -> None:
    specs = [TrialSpec(0, i, 10 + i, {}, f"/nowhere/t{i}.mcap") for i in range(12)]
    stop = StopRequest()

    def on_result(result: dict[str, Any]) -> None:
        stop.request("operator_abort", signal.SIGINT)

    run = run_campaign(specs, workers=2, trial_fn=slow_trial, on_result=on_result, stop=stop)
    assert run.interrupted
    assert run.stop_reason == "operator_abort"
    assert 1 <= len(run.results) <= 4  # the first, and those already in flight
    assert all(r["outcome"] == "success" for r in run.results)


# --- the campaign folder -----------------------------------------------------------------------


def _fast_config(tmp_path: Path) -> Path:
    """Trials that cannot start (no such calibration file): errors, recorded in no time."""
    path = tmp_path / "fast.toml"
    path.write_text('[run]\ncalibration_file = "/nonexistent/calibration.json"\n')
    return path


def _listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def _one_error_line(capsys: pytest.CaptureFixture[str], *needles: str) -> None:
    err = capsys.readouterr().err
    assert err.startswith("cell: error:"), err
    assert err.count("\n") == 1, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in err, err


def test_a_non_empty_out_is_refused_and_force_replaces_only_campaign_outputs(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = _fast_config(tmp_path)
    out = tmp_path / "campaign"
    argv = ["campaign", "--trials", "2", "--workers", "1", "--config", str(config), "--out", str(out), "--json"]
    assert main(argv) == 0
    capsys.readouterr()
    first = _listing(out)
    assert CAMPAIGN_JSON in first
    assert "summary.json" in first
    assert main(argv) == 2  # the folder holds a campaign now
    _one_error_line(capsys, str(out), "not empty", "--resume", "--force")
    assert _listing(out) == first
    (out / "notes.txt").write_text("mine")
    assert main([*argv, "--force"]) == 2  # --force deletes only what a campaign writes
    _one_error_line(capsys, str(out), "notes.txt")
    assert (out / "notes.txt").read_text() == "mine"
    (out / "notes.txt").unlink()
    (out / "summary.md").write_text("stale")
    assert main([*argv, "--seed", "9", "--force"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["trial_seeds"] == trial_seeds(9, 2)
    assert json.loads((out / CAMPAIGN_JSON).read_text())["seed"] == 9
    assert len((out / "trials.jsonl").read_text().splitlines()) == 2
    assert "stale" not in (out / "summary.md").read_text()
    other = tmp_path / "other"
    other.mkdir()
    (other / "data.csv").write_text("1,2\n")
    assert main(["campaign", "--trials", "1", "--out", str(other), "--resume"]) == 2  # no campaign.json
    _one_error_line(capsys, str(other), CAMPAIGN_JSON)
    assert _listing(other) == ["data.csv"]


@pytest.mark.parametrize("where", ["file", "below_file"])
def test_out_a_file_is_one_error_line(where: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "a.txt"
    target.write_text("x")
    out = target if where == "file" else target / "sub" / "campaign"
    assert main(["campaign", "--trials", "1", "--out", str(out)]) == 2
    _one_error_line(capsys, str(out), "is a file")
    assert target.read_text() == "x"
    assert _listing(tmp_path) == ["a.txt"]


def test_too_many_trials_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["campaign", "--trials", "10000000000", "--out", str(tmp_path / "c")]) == 2  # argparse's bound
    err = capsys.readouterr().err
    assert "--trials" in err
    assert "Traceback" not in err
    with pytest.raises(CampaignError, match="at most"):
        plan_campaign(CellConfig(), 1, MAX_TRIALS // 2 + 1, tmp_path, sweeps=[("run.profile", ["paper", "optimised"])])
    assert main(["campaign", "--trials", "60000", "--sweep", "run.profile=paper,optimised", "--out",
                 str(tmp_path / "c")]) == 2
    _one_error_line(capsys, "120000 trials")
    assert not (tmp_path / "c").exists()


def test_a_folder_in_use_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "campaign"
    specs = plan_campaign(CellConfig(), 1, 2, out)
    record = plan_record(seed=1, trials=2, sweeps=[], faults=[], profile="optimised", config={})
    folder = open_folder(out, record, specs)
    try:
        with pytest.raises(CampaignError, match="another campaign"):
            open_folder(out, record, specs, resume=True)
    finally:
        folder.close()
    again = open_folder(out, record, specs, resume=True)  # free once the first is closed
    assert again.done == []
    again.close()
    os.remove(out / CAMPAIGN_JSON)
