"""The failure analysis of synthetic runs matches what was written."""

from __future__ import annotations

import json

import pytest

from logs.reader import read_log
from logs.replay import PAPER_STAGES_S, analyse, format_summary, state_at_tick
from logs.testing import SyntheticRun


def test_a_successful_run_with_a_retry(success_log: tuple[bytes, SyntheticRun]) -> None:
    data, run = success_log
    analysis = analyse(read_log(data))
    assert analysis["outcome"] == "success"
    assert analysis["failed_leaf"] is None
    assert analysis["ticks"] == run.ticks
    assert analysis["stages"] == pytest.approx(run.stages_s)
    assert analysis["retries"] == run.retries == 1
    assert len(analysis["failures"]) == 1
    assert analysis["reason_chain"] == []
    assert analysis["truth"]["center_um"] == 1.5
    assert analysis["paper_stages"] == PAPER_STAGES_S
    assert sum(PAPER_STAGES_S.values()) == pytest.approx(212.0)
    json.dumps(analysis)  # the CLI prints it with --json


def test_a_failed_run_names_the_leaf_and_the_chain(failed_log: tuple[bytes, SyntheticRun]) -> None:
    data, run = failed_log
    analysis = analyse(read_log(data))
    assert analysis["outcome"] == "failed"
    assert analysis["failed_leaf"] == run.failed_leaf == "FineCentre"
    assert analysis["reason"] == "match_ambiguous"
    assert analysis["ticks"] == run.ticks
    assert analysis["retries"] == run.retries == 2
    assert analysis["stages"]["fine_centre"] == pytest.approx(run.stages_s["fine_centre"])
    chain = analysis["reason_chain"]
    assert chain[0].startswith("FineCentre [match_ambiguous]")
    assert chain[1].startswith("RetryFineCentre (Retry) FAILURE [retries_exhausted]")
    assert chain[-1].startswith("Assembly")
    text = format_summary(analysis)
    assert "failed leaf: FineCentre" in text
    assert "fine_centre" in text
    assert "53.0 s" in text


def test_a_crashed_run_is_incomplete_but_still_analysed(crashed_log: tuple[bytes, SyntheticRun]) -> None:
    data, run = crashed_log
    analysis = analyse(read_log(data))
    assert analysis["outcome"] == "incomplete"
    assert "no /run/summary" in analysis["reason"]
    assert analysis["truncated"]
    assert analysis["ticks"] == run.ticks
    assert analysis["stages"] == pytest.approx(run.stages_s)
    assert analysis["sim_time_s"] == pytest.approx(run.sim_time_s, abs=1.0)
    assert analysis["truth"]["collisions"] == 0
    assert analysis["seed"] == 7
    assert "TRUNCATED" in format_summary(analysis)


def test_a_cut_inside_a_stage_counts_it_as_open(failed_log: tuple[bytes, SyntheticRun]) -> None:
    data, _ = failed_log
    contents = read_log(data[: len(data) * 2 // 3])
    analysis = analyse(contents)
    assert analysis["outcome"] == "incomplete"
    assert len(analysis["open_stages"]) == 1
    assert analysis["stages"][analysis["open_stages"][0]] >= 0.0


def test_state_at_tick_renders_the_tree_with_last_known_statuses(
    failed_log: tuple[bytes, SyntheticRun],
) -> None:
    data, run = failed_log
    contents = read_log(data)
    state = state_at_tick(contents, run.ticks)
    lines = state["text"].splitlines()
    assert lines[0].startswith(f"tick {run.ticks}")
    assert "[FAILURE] Assembly (Sequence)" in lines[1]
    leaf = next(line for line in lines if "FineCentre (Action)" in line)
    assert leaf.startswith(" " * 12 + "[FAILURE]")
    assert "<== tip" in leaf
    assert "match_ambiguous" in leaf
    assert any("[SUCCESS] FocusOnA" in line for line in lines)  # not visited since, keeps its status
    assert any("[INVALID] FineDepth" in line for line in lines)  # never visited
    assert state["blackboard"]["/fine_centre/started"] is True
    early = state_at_tick(contents, 2)
    assert "/fine_centre/started" not in early["blackboard"]
    assert "[RUNNING] FocusOnA" in early["text"]


def test_state_beyond_the_log_says_so(failed_log: tuple[bytes, SyntheticRun]) -> None:
    data, run = failed_log
    state = state_at_tick(read_log(data), run.ticks + 50)
    assert state["last_logged_tick"] == run.ticks
    assert f"(last logged tick {run.ticks})" in state["text"]
