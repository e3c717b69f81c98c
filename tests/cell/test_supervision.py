"""Supervision: pause/resume at safe points keeps the tree's progress; Ctrl-C and e-stop end safe."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cell.config import CellConfig
from cell.run_log import partial_path
from cell.runner import Run, run_assembly
from devices.sim.error_budget import ERROR_SOURCES
from logs.reader import read_log
from tests.cell.worlds import IDEAL

# The paper world without its vibration: the glue sets A where the relative vibration has it at the cure's
# instant (bursts to ~1 um), and a pause moves that instant, which is physics, not supervision. Every other
# source stays on (W4's drift during the holds included). Seed 4 on the ideal world.
PAPER_WITHOUT_VIBRATION = CellConfig.model_validate(
    {"sim": {"error_sources": [source for source in ERROR_SOURCES if source != "vibration"]}})


@pytest.mark.parametrize(("seed", "config"), [(1, PAPER_WITHOUT_VIBRATION), (4, IDEAL)], ids=["1", "4-ideal"])
def test_twenty_pauses_change_nothing_but_time(seed: int, config: CellConfig, tmp_path: Path) -> None:
    plain = run_assembly(config, seed, tmp_path / "plain.mcap")
    rng = random.Random(seed)
    pauses = sorted((rng.uniform(1.0, plain.sim_time_s - 5.0), rng.uniform(0.5, 8.0)) for _ in range(20))
    paused = Run(config, seed, tmp_path / "paused.mcap", pauses=pauses).execute()
    assert paused.outcome == plain.outcome == "success"
    assert paused.truth is not None
    assert plain.truth is not None
    assert paused.truth["center_um"] == pytest.approx(plain.truth["center_um"], abs=0.5)
    assert paused.truth["depth_um"] == pytest.approx(plain.truth["depth_um"], abs=0.6)
    assert paused.truth["attitude_deg"] == pytest.approx(plain.truth["attitude_deg"], abs=0.02)
    states = list(read_log(tmp_path / "paused.mcap").payloads("/cell/state"))
    assert sum(s["event"] == "pause" for s in states) == 20
    assert sum(s["event"] == "resume" for s in states) == 20
    # the holds add their time; the work itself may take a few periods more or less once re-timed
    assert paused.sim_time_s >= sum(hold for _, hold in pauses) + 0.8 * plain.sim_time_s


def test_pause_during_the_cure_waits_for_its_end(tmp_path: Path) -> None:
    # The ideal world: on the paper world seed 2's cure aborts under a dim lamp (release_before_cure, issue #12).
    run_assembly(IDEAL, 2, tmp_path / "plain.mcap")
    contents = read_log(tmp_path / "plain.mcap")
    cure = next(p for p in contents.payloads("/stage") if p["stage"] == "cure_release" and p["event"] == "start")
    at_s = cure["sim_time_ns"] / 1e9 + 2.0
    paused = Run(IDEAL, 2, tmp_path / "paused.mcap", pauses=[(at_s, 3.0)]).execute()
    assert paused.outcome == "success"
    log = read_log(tmp_path / "paused.mcap")
    pause = next(p for p in log.payloads("/cell/state") if p["event"] == "pause")
    ticks = {p["tick"]: p for p in log.payloads("/tree/tick")}
    # the lamp had finished its dose before the pause: the pause came after the cure leaf ended
    cure_done = next(p["tick"] for p in log.payloads("/device") if p["command"] == "uv_off")
    assert pause["tick"] >= cure_done
    assert ticks[pause["tick"]]["sim_time_ns"] / 1e9 > at_s

def test_estop_ends_estopped_and_safe(tmp_path: Path) -> None:
    result = run_assembly(CellConfig(), 1, tmp_path / "estop.mcap", faults=["estop@60"])
    assert (result.outcome, result.supervisor, result.reason) == ("aborted", "estopped", "estop")
    assert result.truth is not None
    assert result.truth["collisions"] == 0
    assert read_log(tmp_path / "estop.mcap").last("/run/summary") is not None


@pytest.mark.parametrize(("signum", "reason"), [(signal.SIGINT, "operator_abort"),
                                               (signal.SIGTERM, "signal:SIGTERM"),
                                               (signal.SIGHUP, "signal:SIGHUP")])
def test_a_signal_aborts_safely_and_closes_the_log(tmp_path: Path, signum: int, reason: str) -> None:
    log = tmp_path / "signalled.mcap"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "cell.cli", "run", "--seed", "1", "--realtime", "--json",
                             "--out", str(log)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)
    partial = partial_path(log)
    deadline = time.monotonic() + 30
    while not partial.exists() or partial.stat().st_size < 50_000:  # ticking: a flush has reached the file
        assert time.monotonic() < deadline, "the run did not start"
        time.sleep(0.05)
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    result = json.loads(out)
    assert (result["outcome"], result["reason"], result["supervisor"]) == ("aborted", reason, "aborted")
    state = result["final_state"]
    assert (state["safe"], state["uv_on"], state["stages_moving"], state["vacuum_on"]) == (True, False, [], True)
    assert state["a_clear_of_b_mm"] >= 1.0
    assert "Traceback" not in err
    contents = read_log(log)
    assert not contents.truncated
    assert contents.last("/run/summary")["reason"] == reason
    assert not partial.exists()
