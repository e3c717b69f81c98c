"""Issue #5, bad input gets a clear answer: valid MCAP files whose payloads are malformed.

read_log checks every payload of a microcell topic against its schema, drops those that fail and says so
(one problem line per topic: how many and the first reason); `cell replay` analyses what is left, and a log
with nothing usable on its essential topics is a LogError (exit 2, one line naming the file).
"""

from __future__ import annotations

import copy
import json
import math
import random
from pathlib import Path
from typing import Any

import jsonschema
import pytest

from benchmarks.fuzz import _WEIRD_JSON, _mutate_payload, rewrite_log
from cell.cli import main
from logs.payload_check import check_for
from logs.reader import MAX_PAYLOAD_DEPTH, LogContents, LogError, read_log
from logs.replay import analyse, format_summary, state_at_tick
from logs.schemas import TOPIC_SCHEMAS, schema_for
from logs.testing import EXAMPLE_PAYLOADS

Change = Any  # a payload (dict) or raw bytes


def _rewritten(log: bytes, changes: dict[tuple[str, int], Change], *, topics: dict[str, str] | None = None) -> bytes:
    """`log` as a valid MCAP, the payloads at (topic, index within the topic) replaced by `changes`."""
    contents = read_log(log)
    seen: dict[str, int] = {}
    messages = []
    for message in contents.messages:
        index = seen[message.topic] = seen.get(message.topic, -1) + 1
        count = len(contents.payloads(message.topic))
        payload = changes.get((message.topic, index), changes.get((message.topic, index - count), message.payload))
        data = payload if isinstance(payload, bytes) else json.dumps(payload).encode()
        messages.append(((topics or {}).get(message.topic, message.topic), message.log_time_ns, data))
    return rewrite_log(contents, messages=messages)


def _replay(path: Path, *options: str, capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(["replay", str(path), *options])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _strict(text: str) -> Any:
    def refuse(name: str) -> Any:
        raise ValueError(f"{name} is not JSON")

    return json.loads(text, parse_constant=refuse)


def test_a_malformed_tick_is_dropped_and_reported_once_per_topic(
    success_log: tuple[bytes, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    first_tick = read_log(success_log[0]).payloads("/tree/tick")[0]
    bad_node = {**first_tick, "nodes": [{"id": 5, "name": "x", "status": "SUCCESS", "feedback": "", "reason": ""}]}
    path = tmp_path / "bad-ticks.mcap"
    path.write_bytes(_rewritten(success_log[0], {("/tree/tick", 0): bad_node,
                                                 ("/tree/tick", 1): {k: v for k, v in first_tick.items()
                                                                     if k != "sim_time_ns"}}))
    contents = read_log(path)
    assert contents.dropped["/tree/tick"][0] == 2
    assert "nodes[0].id: expected a string, got 5" in contents.dropped["/tree/tick"][1]
    lines = [p for p in contents.problems if p.startswith("/tree/tick:")]
    assert len(lines) == 1
    assert lines[0].startswith("/tree/tick: 2 of ")
    assert "dropped" in lines[0]
    assert not any("messages of the" in p for p in contents.problems)  # dropped ones count as read

    code, out, err = _replay(path, capsys=capsys)
    assert (code, err) == (0, "")
    assert "log problem: /tree/tick: 2 of " in out
    code, out, _ = _replay(path, "--json", "--at-time", "1.0", capsys=capsys)
    analysis = _strict(out)
    assert code == 0
    assert analysis["dropped"]["/tree/tick"]["count"] == 2
    assert any(p.startswith("/tree/tick: 2 of ") for p in analysis["problems"])
    assert analysis["outcome"] == "success"  # the rest of the log still answers


def test_a_malformed_summary_leaves_an_analysis_of_the_rest(success_log: tuple[bytes, Any], tmp_path: Path) -> None:
    path = tmp_path / "bad-summary.mcap"
    path.write_bytes(_rewritten(success_log[0], {("/run/summary", -1): {"outcome": "maybe"}}))
    analysis = analyse(read_log(path))
    assert analysis["outcome"] == "incomplete"
    assert "/run/summary is unusable" in analysis["reason"]
    assert analysis["ticks"] > 0


def test_a_log_whose_essential_topics_are_all_unusable_is_a_log_error(
    success_log: tuple[bytes, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    contents = read_log(success_log[0])
    changes: dict[tuple[str, int], Change] = {("/tree/tick", i): {"tick": "x"}
                                              for i in range(len(contents.payloads("/tree/tick")))}
    changes[("/run/summary", 0)] = b"[1, 2]"
    path = tmp_path / "no-ticks.mcap"
    path.write_bytes(_rewritten(success_log[0], changes))
    with pytest.raises(LogError, match=r"no-ticks\.mcap: no usable /tree/tick or /run/summary message"):
        read_log(path)
    code, out, err = _replay(path, "--json", capsys=capsys)
    assert (code, out) == (2, "")
    assert err.startswith("cell: error: ")
    assert str(path) in err
    assert err.count("\n") == 1


def test_another_programs_mcap_is_a_log_error(success_log: tuple[bytes, Any], tmp_path: Path) -> None:
    contents = read_log(success_log[0])
    topics = dict.fromkeys(contents.topics, "/imu")
    path = tmp_path / "imu.mcap"
    path.write_bytes(_rewritten(success_log[0], {}, topics=topics))
    with pytest.raises(LogError, match=r"imu\.mcap: an MCAP file, but not a microcell log .*/imu"):
        read_log(path)


def test_a_topic_filter_does_not_make_an_error_of_what_was_not_read(success_log: tuple[bytes, Any]) -> None:
    data = _rewritten(success_log[0], {("/tree/tick", 0): {"tick": -1}})
    contents = read_log(data, topics=["/failure"])
    assert contents.dropped == {}
    assert contents.payloads("/failure")


@pytest.mark.parametrize("depth", [MAX_PAYLOAD_DEPTH + 1, 900, 100_000])
def test_deeply_nested_json_is_dropped_not_a_recursion_error(
    success_log: tuple[bytes, Any], tmp_path: Path, depth: int, capsys: pytest.CaptureFixture[str]
) -> None:
    first = read_log(success_log[0]).payloads("/blackboard")[0]
    nested = "[" * depth + "]" * depth
    raw = json.dumps({**first, "changes": [{**first["changes"][0], "new": "@"}]}).replace('"@"', nested).encode()
    path = tmp_path / "deep.mcap"
    path.write_bytes(_rewritten(success_log[0], {("/blackboard", 0): raw}))
    contents = read_log(path)
    count, reason = contents.dropped["/blackboard"]
    assert count == 1
    assert "nested" in reason
    assert _replay(path, "--json", "--at-tick", "3", capsys=capsys)[0] == 0


def test_non_finite_numbers_never_reach_the_json_output(
    success_log: tuple[bytes, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    summary = read_log(success_log[0]).last("/run/summary")
    assert summary is not None
    raw = json.dumps({**summary, "measured": {"center_um": "@inf", "depth_um": "@nan"}})
    raw = raw.replace('"@inf"', "1e999").replace('"@nan"', "NaN")
    truth = json.dumps({"tick": 1, "center_um": "@"}).replace('"@"', "-Infinity")
    path = tmp_path / "nan.mcap"
    path.write_bytes(_rewritten(success_log[0], {("/run/summary", -1): raw.encode(),
                                                 ("/sim/truth", 0): truth.encode()}))
    code, out, _ = _replay(path, "--json", capsys=capsys)
    analysis = _strict(out)
    assert code == 0
    assert analysis["measured"] == {"center_um": None, "depth_um": None}
    # a number field holding 1e999 (inf once decoded) is unusable: that message is dropped
    sim = json.dumps({**summary, "sim_time_s": "@"}).replace('"@"', "1e999").encode()
    path.write_bytes(_rewritten(success_log[0], {("/run/summary", -1): sim}))
    assert "sim_time_s: expected a number or null" in read_log(path).dropped["/run/summary"][1]


def test_a_structure_whose_parents_form_a_cycle_does_not_hang(failed_log: tuple[bytes, Any]) -> None:
    contents = read_log(failed_log[0])
    structure = copy.deepcopy(contents.payloads("/tree/structure")[0])
    failure = contents.payloads("/failure")[-1]
    nodes = {n["id"]: n for n in structure["nodes"]}
    leaf = nodes[failure["leaf_id"]]
    parent = nodes[leaf["parent"]]
    parent["parent"] = leaf["id"]  # leaf -> parent -> leaf -> ...
    data = _rewritten(failed_log[0], {("/tree/structure", 0): structure})
    contents = read_log(data)
    tick = next(p for p in contents.payloads("/tree/tick") if p["tick"] == failure["tick"])
    for node in tick["nodes"]:
        node["status"] = "FAILURE"
    analysis = analyse(contents)
    assert analysis["reason_chain"]
    format_summary(analysis)
    state_at_tick(contents, failure["tick"])


# --- the check itself, against jsonschema (a dev dependency) --------------------------------------------


def _open(schema: Any) -> Any:
    """`schema` without `additionalProperties: false` (the reader lets unknown fields through)."""
    if isinstance(schema, dict):
        return {k: _open(v) for k, v in schema.items() if not (k == "additionalProperties" and v is False)}
    if isinstance(schema, list):
        return [_open(v) for v in schema]
    return schema


def _has_non_finite(value: Any) -> bool:
    if isinstance(value, float):
        return not math.isfinite(value)
    if isinstance(value, dict):
        return any(_has_non_finite(v) for v in value.values())
    if isinstance(value, list):
        return any(_has_non_finite(v) for v in value)
    return False


@pytest.mark.parametrize("topic", sorted(TOPIC_SCHEMAS))
def test_the_check_agrees_with_jsonschema_on_mutated_examples(topic: str) -> None:
    check = check_for(topic)
    assert check is not None
    validator = jsonschema.Draft7Validator(_open(schema_for(topic)[1]))
    assert check(EXAMPLE_PAYLOADS[topic]) is None
    rng = random.Random(topic)
    disagreements = []
    for _ in range(400):
        payload = EXAMPLE_PAYLOADS[topic]
        for _ in range(rng.choice([1, 1, 2])):
            payload = _mutate_payload(rng, payload)
        if not isinstance(payload, dict) or _has_non_finite(payload):
            continue  # the reader refuses non-objects before the check; inf is no JSON number to it
        ours, theirs = check(payload) is None, validator.is_valid(payload)
        if ours != theirs:
            disagreements.append((payload, check(payload)))
    assert disagreements == []


def test_camera_topics_are_checked_and_foreign_topics_are_not() -> None:
    assert check_for("/camera/c1/preview") is not None
    assert check_for("/imu") is None
    assert _WEIRD_JSON  # the mutations above draw from the fuzzer's values


def test_contents_built_by_hand_still_analyse() -> None:
    assert analyse(LogContents(source="<none>"))["outcome"] == "incomplete"
