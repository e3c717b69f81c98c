"""The command-line contract: JSON fields, exit codes, clear errors without tracebacks."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cell.cli import main
from tests.cell.worlds import IDEAL_TOML, ideal_config_file

# The runs that must succeed are on the ideal world: on the paper world the controller still fails seeds 3
# (stained) and 4 at the cure under a dim lamp (ReleaseVacuum, release_before_cure) and seed 5 at the approach
# (ApproachZ, step_too_large: W1's straightness biases the LTMI's heights), issue #12.


def test_run_json_contract_and_replay(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "run.mcap"
    assert main(["run", "--seed", "4", "--json", "--out", str(log), "--config", str(ideal_config_file(tmp_path))]) == 0
    result = json.loads(capsys.readouterr().out)
    for key in ("outcome", "reason", "failed_leaf", "ticks", "sim_time_s", "wall_time_s", "log", "stages",
                "measured", "truth"):
        assert key in result
    assert result["outcome"] == "success"
    assert set(result["truth"]) >= {"center_um", "depth_um", "attitude_deg", "collisions", "released_uncured"}
    assert main(["replay", str(log), "--json"]) == 0
    replay = json.loads(capsys.readouterr().out)
    assert (replay["outcome"], replay["ticks"], replay["failed_leaf"]) == (
        result["outcome"], result["ticks"], result["failed_leaf"])
    assert main(["replay", str(log), "--at-tick", "100"]) == 0
    assert "Root" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "--fault", "meteor"], "meteor"),
        (["run", "--config", "/nonexistent/cell.toml"], "cannot read"),
        (["replay", "/nonexistent/run.mcap"], "run.mcap"),
        (["run", "--seed", "x"], ""),
        (["frobnicate"], ""),
    ],
)
def test_bad_usage_exits_2_with_a_clear_message(argv: list[str], message: str,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err
    assert "Traceback" not in err


def test_replay_of_a_foreign_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    foreign = tmp_path / "notes.mcap"
    foreign.write_text("these are not the logs you are looking for\n")
    assert main(["replay", str(foreign)]) == 2
    assert "notes.mcap" in capsys.readouterr().err


def test_tree_prints_every_stage(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["tree"]) == 0
    text = capsys.readouterr().out
    for name in ("MeasureA", "AttitudeServo", "MeasureB", "Coarse", "CentreServo", "DepthServo", "CureRelease",
                 "SafeAbort"):
        assert name in text
    assert main(["tree", "--format", "dot"]) == 0
    assert capsys.readouterr().out.startswith("digraph")


def test_rerun_reproduces_the_trace_and_reports_a_divergence(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "run.mcap"
    assert main(["run", "--seed", "5", "--out", str(log), "--json", "--config", str(ideal_config_file(tmp_path))]) == 0
    capsys.readouterr()
    assert main(["rerun", str(log), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["identical"] is True
    changed = tmp_path / "changed.toml"
    changed.write_text(IDEAL_TOML + "[process]\nglue_gap_um = 12.0\n")
    assert main(["rerun", str(log), "--config", str(changed), "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    assert report["identical"] is False
    assert report["first_difference_tick"] > 1
    assert report["outcome"] in ("success", "aborted", "failed")


def test_reperceive_agrees_with_the_run_and_sees_a_stricter_config(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "stain.mcap"
    assert main(["run", "--seed", "3", "--fault", "stain", "--out", str(log), "--json",
                 "--config", str(ideal_config_file(tmp_path))]) == 0
    capsys.readouterr()
    assert main(["reperceive", str(log), "--json"]) == 0
    same = json.loads(capsys.readouterr().out)
    assert same["frames"] > 20
    assert same["differing"] == 0
    # B's reference is the mean of five frames, of which the log keeps one: that one differs by its noise
    assert same["max_shift_px"] < 0.15
    strict = tmp_path / "strict.toml"
    strict.write_text(IDEAL_TOML + "[process]\nfallback_min_inlier_share = 1.0\n")
    assert main(["reperceive", str(log), "--config", str(strict), "--json"]) == 0
    changed = json.loads(capsys.readouterr().out)
    assert changed["differing"] > 0
    assert {c["leaf"] for c in changed["changes"]} >= {"FitACentre"}


def test_replay_shows_control_characters_of_a_log_escaped(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # A leaf name or reason is whatever the log holds: an escape sequence must not reach the terminal.
    from logs.recorder import Recorder
    from logs.testing import EXAMPLE_PAYLOADS

    path = tmp_path / "evil.mcap"
    with Recorder(path) as recorder:
        recorder.write("/tree/tick", EXAMPLE_PAYLOADS["/tree/tick"], 1)
        recorder.write("/run/summary", {**EXAMPLE_PAYLOADS["/run/summary"], "outcome": "aborted",
                                        "reason": "bad\x1b[2Jthing\x07", "failed_leaf": "Evil\x9bLeaf"}, 2)
    assert main(["replay", str(path)]) == 0
    out = capsys.readouterr().out
    assert "\x1b" not in out
    assert "\x07" not in out
    assert "\x9b" not in out
    assert "bad\\x1b[2Jthing\\x07" in out


def test_run_profile_option_runs_the_papers_sequence_and_logs_it(tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    from logs.reader import read_log

    out = tmp_path / "paper.mcap"
    # Exit 0 (success) or 1 (rejected): the paper profile settles to Table I's tolerances (0.3 deg, 3 um),
    # which the final inspection after the release may find a hair beyond.
    code = main(["run", "--profile", "paper", "--seed", "4", "--json", "--out", str(out),
                 "--config", str(ideal_config_file(tmp_path))])
    result = json.loads(capsys.readouterr().out)
    assert (code, result["outcome"]) in ((0, "success"), (1, "rejected")), result["reason"]
    assert "refocus" in result["stages"]  # a stage of the paper's sequence only
    logged = json.loads(read_log(out).metadata["config"]["json"])
    assert logged["run"]["profile"] == "paper"  # so that replay and rerun see what ran
