"""Issue #10: the safe stop holds whatever goes wrong, and says precisely what it could not achieve.

The runner's safe stop is checked against fakes (every device call may fail; nothing stops the rest) and on
the simulated cell: a log that fails mid-run (a file-size limit), an exception of any type in the tick path,
a slow lift, a vacuum lost before the first tick, and a final inspection outside tolerance (`rejected`).
"""

from __future__ import annotations

import fcntl
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import pytest

from behaviors.context import Preparation
from behaviors.params import ProcessParams
from cell.config import CellConfig, with_overrides
from cell.run_log import LogInUseError, RunLog, partial_path
from cell.runner import Run, run_assembly
from cell.safe_stop import CellKnowledge, SafeStop, SafeStopReport
from devices.clock import SimClock
from devices.fakes import FakeStage, fake_cell
from devices.protocols import DeviceError
from logs.reader import read_log
from tests.cell.worlds import IDEAL

SHORT = {"run.max_sim_time_s": 12.0}
# A's nominal place: its upper surface 1.53 mm with W4's z at 5.0 (fake_cell's start), B's floor at 0.
PREP = Preparation((3.0, 2.0), 1.53, (0.0, 0.0), 0.0)


def _stopper(devices, clock: SimClock, *, timeout_s: float = 60.0) -> SafeStop:  # type: ignore[no-untyped-def]
    knowledge = CellKnowledge(PREP, ProcessParams(), w4_z0_mm=5.0, w5_z0_mm=0.0)
    return SafeStop(devices, clock, knowledge, lift_clear_mm=1.0, tick_s=0.1, timeout_s=timeout_s)


def test_the_safe_stop_goes_on_when_every_call_of_one_device_fails() -> None:
    clock = SimClock()
    devices = fake_cell(clock)
    devices.w1.fail_next("stop", OverflowError("a driver's arithmetic"))  # type: ignore[attr-defined]
    devices.uv.fail_next("uv_off", DeviceError("uv", "no_answer", "timeout"))  # type: ignore[attr-defined]
    report = _stopper(devices, clock).stop(release_w4_z_mm=None)
    assert [c for c in devices.w4.calls if c[0] == "move_to"] == [("move_to", {"z": 6.0})]  # type: ignore[attr-defined]
    assert any("w1.stop: OverflowError" in p for p in report.problems)
    assert any("uv.uv_off" in p for p in report.problems)
    assert report.safe, report.unsafe
    assert report.a_clear_of_b_mm == pytest.approx(2.44)


def test_a_lift_refused_by_the_soft_limit_goes_as_high_as_clear_or_says_it_is_not() -> None:
    clock = SimClock()
    # A sits 10 um above B's floor (W4 z 3.49): lifting by 30 mm is refused; lifting to clear is allowed
    w4 = FakeStage("w4", ("x", "y", "z"), {"x": 0.0, "y": 0.0, "z": 3.49}, limits={"z": (0.0, 5.0)})
    report = SafeStop(fake_cell(clock, w4=w4), clock,
                      CellKnowledge(PREP, ProcessParams(), w4_z0_mm=5.0, w5_z0_mm=0.0),
                      lift_clear_mm=30.0, tick_s=0.1, timeout_s=60.0).stop(release_w4_z_mm=None)
    assert not report.safe
    assert any("soft_limit" in p for p in report.problems)
    assert any("not the 30 mm of process.lift_clear_mm" in u for u in report.unsafe)
    # with a lift the limits allow, A ends clear
    w4 = FakeStage("w4", ("x", "y", "z"), {"x": 0.0, "y": 0.0, "z": 3.49}, limits={"z": (0.0, 5.0)})
    report = _stopper(fake_cell(clock, w4=w4), clock).stop(release_w4_z_mm=None)
    assert report.safe, report.unsafe
    assert report.a_clear_of_b_mm == pytest.approx(1.0)


def test_a_stage_still_moving_after_the_timeout_is_stopped_and_reported() -> None:
    clock = SimClock()
    w4 = FakeStage("w4", ("x", "y", "z"), {"x": 0.0, "y": 0.0, "z": 3.49}, move_ticks=10_000)
    report = _stopper(fake_cell(clock, w4=w4), clock, timeout_s=5.0).stop(release_w4_z_mm=None)
    assert any("w4 still moving after 5 s" in p for p in report.problems)
    assert not report.safe
    assert report.a_clear_of_b_mm is not None
    assert report.a_clear_of_b_mm < 1.0
    assert clock.now_ns() == pytest.approx(5e9, abs=0.2e9)


def test_a_cell_that_cannot_tell_where_a_is_does_not_call_it_clear() -> None:
    clock = SimClock()
    devices = fake_cell(clock)
    stopper = SafeStop(devices, clock, None, lift_clear_mm=1.0, tick_s=0.1, timeout_s=5.0)
    report = stopper.check(SafeStopReport(), release_w4_z_mm=None)
    assert report.unsafe == ["A: the cell cannot tell whether it is clear of B"]
    # once released, the sucker's lift is measured from where it let A go
    assert stopper.check(SafeStopReport(), release_w4_z_mm=4.0).safe
    assert not stopper.check(SafeStopReport(), release_w4_z_mm=4.5).safe


def _assert_safe(state: dict[str, object]) -> None:
    assert state["safe"] is True, state
    assert (state["uv_on"], state["stages_moving"]) == (False, [])
    assert isinstance(state["a_clear_of_b_mm"], float)
    assert state["a_clear_of_b_mm"] >= 1.0 - 1e-3


def test_a_slow_lift_is_waited_for(tmp_path: Path) -> None:
    config = with_overrides(CellConfig(), {"sim.w4.z.speed_per_s": 0.02})
    result = run_assembly(config, 1, tmp_path / "slow.mcap", faults=["estop@20"])
    assert (result.outcome, result.reason) == ("aborted", "estop")
    _assert_safe(result.final_state)
    assert result.sim_time_s >= 20.0 + 1.0 / 0.02  # the lift of 1 mm at 0.02 mm/s took its 50 s


def test_an_exception_of_any_type_in_the_tick_path_ends_in_the_safe_stop(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from behaviors.motion import MoveStage

    calls = {"n": 0}
    original = MoveStage.update

    def update(self):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        if calls["n"] == 5:
            raise OverflowError("(34, 'Numerical result out of range')")
        return original(self)

    monkeypatch.setattr(MoveStage, "update", update)
    result = run_assembly(CellConfig(), 1, tmp_path / "overflow.mcap")
    assert (result.outcome, result.reason) == ("aborted", "fault:software:OverflowError")
    _assert_safe(result.final_state)
    contents = read_log(tmp_path / "overflow.mcap")
    assert contents.last("/run/summary")["reason"] == "fault:software:OverflowError"


def test_a_vacuum_lost_before_the_first_tick_is_never_switched_back_on(tmp_path: Path) -> None:
    result = run_assembly(CellConfig(), 1, tmp_path / "vacuum.mcap", faults=["vacuum-loss@0"])
    # the safe stop cannot keep a vacuum that is gone: it says so, and the run is failed, not a clean stop
    assert result.outcome == "failed"
    assert result.reason == "fault:vacuum:vacuum_loss; unsafe: vacuum off with the glue not cured: A is not held"
    assert result.final_state["unsafe"] == ["vacuum off with the glue not cured: A is not held"]
    assert result.ticks == 1
    commands = [p["command"] for p in read_log(tmp_path / "vacuum.mcap").payloads("/device")]
    assert "vacuum_on" not in commands
    assert result.final_state["vacuum_on"] is False


def test_a_part_outside_the_acceptance_tolerance_is_rejected(tmp_path: Path) -> None:
    # Seed 2 on the ideal world: on the paper world its cure aborts first (release_before_cure, issue #12).
    config = with_overrides(IDEAL, {"process.accept_center_um": 0.01})
    result = run_assembly(config, 2, tmp_path / "strict.mcap")
    assert result.outcome == "rejected"
    assert result.reason.startswith("rejected: center_um ")
    assert "beyond 0.01" in result.reason
    assert result.supervisor == "failed"
    assert read_log(tmp_path / "strict.mcap").last("/run/summary")["outcome"] == "rejected"


def test_pauses_do_not_count_toward_the_time_limit(tmp_path: Path) -> None:
    # Seed 2 on the ideal world: on the paper world its cure aborts first (release_before_cure, issue #12).
    config = with_overrides(IDEAL, {"run.max_sim_time_s": 150.0})
    result = Run(config, 2, tmp_path / "paused.mcap", pauses=[(5.0, 120.0)]).execute()
    assert result.outcome == "success"
    assert result.sim_time_s > 150.0


def test_a_pause_longer_than_the_run_may_last_is_refused_before_the_run() -> None:
    from cell.config import ConfigError

    with pytest.raises(ConfigError, match="pause-at 10:1e"):
        Run(CellConfig(), 1, Path("/nonexistent/never-written.mcap"), pauses=[(10.0, 1e12)])


def _limited(limit_bytes: int):  # type: ignore[no-untyped-def]
    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))
    return apply


@pytest.mark.parametrize("limit_bytes", [120_000, 1_500_000])
def test_a_log_that_fails_mid_run_ends_in_the_safe_stop_with_a_result(tmp_path: Path, limit_bytes: int) -> None:
    out = tmp_path / "full.mcap"
    done = subprocess.run([sys.executable, "-m", "cell.cli", "run", "--seed", "1", "--json", "--out", str(out)],
                          capture_output=True, text=True, timeout=300, preexec_fn=_limited(limit_bytes),
                          check=False)
    assert done.returncode == 1, done.stderr
    assert "Traceback" not in done.stderr
    result = json.loads(done.stdout)
    assert (result["outcome"], result["reason"]) == ("aborted", "fault:log:EFBIG")
    assert result["log_error"].startswith("EFBIG")
    _assert_safe(result["final_state"])
    assert result["final_state"]["vacuum_on"] is True
    # the fallback log beside the requested path holds the run's summary; the partial file says what it is
    assert result["log"] == str(tmp_path / "full.fallback.mcap")
    assert read_log(result["log"]).last("/run/summary")["reason"] == "fault:log:EFBIG"
    assert partial_path(out).exists()
    assert not out.exists()


def test_a_log_another_live_run_holds_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "shared.mcap"
    first = RunLog(out)
    first.open()
    try:
        with pytest.raises(LogInUseError, match="another run is writing this log"):
            RunLog(out).open()
        done = subprocess.run([sys.executable, "-m", "cell.cli", "run", "--out", str(out), "--json"],
                              capture_output=True, text=True, timeout=120, check=False)
        assert (done.returncode, done.stdout) == (2, "")
        assert done.stderr.startswith("cell: error: ")
        assert done.stderr.count("\n") == 1
        assert "another run is writing this log" in done.stderr
    finally:
        first.abandon()


def test_a_run_killed_early_leaves_the_older_log_whole(tmp_path: Path) -> None:
    out = tmp_path / "kept.mcap"
    run_assembly(with_overrides(CellConfig(), SHORT), 1, out)
    before = out.read_bytes()
    with subprocess.Popen([sys.executable, "-m", "cell.cli", "run", "--out", str(out)],
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) as proc:
        deadline = time.monotonic() + 60
        while not partial_path(out).exists():
            assert time.monotonic() < deadline
            assert proc.poll() is None
            time.sleep(0.02)
        proc.kill()
    assert out.read_bytes() == before
    # and the partial file is still the killed run's: no other run holds it, so a new run may take it
    fd = os.open(partial_path(out), os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    finally:
        os.close(fd)


def test_a_signal_while_the_program_starts_is_answered_by_the_safe_stop(tmp_path: Path) -> None:
    import signal

    out = tmp_path / "early.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "cell.cli", "run", "--realtime", "--json", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(0.4)  # importing the simulator and building the cell: before the run's own handlers
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 1, stderr
    result = json.loads(stdout)
    assert (result["outcome"], result["reason"]) == ("aborted", "signal:SIGTERM")
    _assert_safe(result["final_state"])
    assert read_log(out).last("/run/summary")["reason"] == "signal:SIGTERM"


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs")
def test_out_a_fifo_nobody_reads_is_refused_without_hanging(tmp_path: Path) -> None:
    fifo = tmp_path / "run.mcap"
    os.mkfifo(fifo)
    done = subprocess.run([sys.executable, "-m", "cell.cli", "run", "--out", str(fifo)],
                          capture_output=True, text=True, timeout=60, check=False)
    assert (done.returncode, done.stdout) == (2, "")
    assert done.stderr.startswith("cell: error: --out ")
    assert "FIFO" in done.stderr


def test_the_plain_report_says_what_the_safe_stop_could_not_achieve(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from cell.cli import main

    out = tmp_path / "[/x]lost.mcap"  # rich markup in a path is printed as text
    assert main(["run", "--fault", "vacuum-loss@3", "--out", str(out)]) == 1
    printed = capsys.readouterr().out
    text = " ".join(printed.split())  # rich wraps long lines at the terminal's width
    assert "failed: fault:vacuum:vacuum_loss" in text
    assert "safe state NOT reached: vacuum off with the glue not cured: A is not held" in text
    assert "[/x]lost.mcap" in "".join(printed.split())  # the path, wrapped or not, has no spaces
