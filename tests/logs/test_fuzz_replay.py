"""Fuzzed logs: `read_log` + `analyse` succeed or raise LogError, `cell replay F` exits 0 or 2 with one clear
line, never a traceback, and no case takes 2 s. A few hundred cases on small synthetic runs here;
`benchmarks/fuzz.py replay` runs 10,000+ on a real run's log as well.

Byte-level damage (cuts, flips, zeroed / duplicated / deleted ranges, garbage, broken record headers,
spliced logs, foreign files) and valid MCAP files whose payloads have the wrong shape (once bugs, each with
its reproducer below: read_log now checks every payload against its topic's schema and drops what fails)
must all pass.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from benchmarks.fuzz import Case, Corpus, build_corpus, execute, replay_case, rewrite_log, warm_up
from logs.reader import LogContents, read_log

# Damage to logs as microcell writes them (zstd chunks with CRCs) and files that are no log at all.
BYTE_FAMILIES = {"bytes:synthetic": 0.6, "multi": 0.15, "splice": 0.1, "foreign": 0.1, "special": 0.05}
# Valid MCAP files microcell did not write: the same run uncompressed and without CRCs (a flipped byte
# reaches the JSON), and other programs' logs (other topics and encodings, or microcell topics with
# other fields).
OTHER_MCAP_FAMILIES = {"bytes:plain": 0.8, "foreign_mcap": 0.2}


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> Corpus:
    built = build_corpus(None)
    warm_up("replay", tmp_path_factory.mktemp("warm-up"), built)  # no case is timed with the first imports
    return built


def _run(corpus: Corpus, families: dict[str, float], seed: int, count: int, folder: Path, *,
         stop_at_bug: bool = False) -> dict[str, Any]:
    kinds: dict[str, int] = {}
    bugs = []
    slowest = 0.0
    for index in range(count):
        case = replay_case(seed, index, corpus, families)
        verdict, seconds = execute(case, folder)
        slowest = max(slowest, seconds)
        kinds[verdict.kind] = kinds.get(verdict.kind, 0) + 1
        bugs.extend((index, case.family, signature, detail) for signature, detail in verdict.problems)
        if bugs and stop_at_bug:
            break
    return {"kinds": kinds, "bugs": bugs, "slowest": slowest}


def test_damaged_bytes_are_read_or_refused_cleanly(corpus: Corpus, tmp_path: Path) -> None:
    outcome = _run(corpus, BYTE_FAMILIES, seed=5, count=250, folder=tmp_path)
    assert not outcome["bugs"], outcome["bugs"][:5]
    assert outcome["kinds"].get("ok", 0) >= 150, outcome["kinds"]
    assert outcome["kinds"].get("error", 0) >= 5, outcome["kinds"]
    assert outcome["slowest"] < 2.0


def test_other_valid_mcap_files_are_read_or_refused_cleanly(corpus: Corpus, tmp_path: Path) -> None:
    outcome = _run(corpus, OTHER_MCAP_FAMILIES, seed=5, count=200, folder=tmp_path, stop_at_bug=True)
    assert not outcome["bugs"], outcome["bugs"][:5]


@pytest.mark.parametrize("path_kind", ["missing", "directory"])
def test_unusable_paths_are_clean_errors(tmp_path: Path, path_kind: str) -> None:
    verdict, _ = execute(Case("replay", 0, "special", None, path_kind), tmp_path)
    assert verdict.kind == "error"
    assert verdict.problems == []


def test_an_empty_file_is_a_clean_error(tmp_path: Path) -> None:
    verdict, _ = execute(Case("replay", 0, "special", b""), tmp_path)
    assert verdict.kind == "error"
    assert verdict.problems == []


def test_valid_logs_with_malformed_payloads_are_analysed_or_refused_cleanly(corpus: Corpus, tmp_path: Path) -> None:
    outcome = _run(corpus, {"payloads": 1.0}, seed=5, count=120, folder=tmp_path, stop_at_bug=True)
    assert not outcome["bugs"], outcome["bugs"][:5]


# --- one reproducer per bug found (fixed: the reader's schema check; regression tests now) --------------


def _with(corpus: Corpus, topic: str, change: Callable[[dict[str, Any]], Any], *, which: int = -1) -> bytes:
    """The small synthetic run, rewritten as a valid MCAP with one payload of `topic` changed."""
    contents: LogContents = corpus.decoded["synthetic_small"]
    messages = [(m.topic, m.log_time_ns, dict(m.payload)) for m in contents.messages]
    positions = [i for i, m in enumerate(messages) if m[0] == topic]
    at = positions[which]
    changed = change(messages[at][2])
    encoded = []
    for i, (t, log_time, payload) in enumerate(messages):
        data = changed if i == at else payload
        encoded.append((t, log_time, data if isinstance(data, bytes) else json.dumps(data).encode()))
    return rewrite_log(contents, messages=encoded)


def _drop(key: str) -> Callable[[dict[str, Any]], dict[str, Any]]:
    return lambda p: {k: v for k, v in p.items() if k != key}


def _put(key: str, value: Any) -> Callable[[dict[str, Any]], dict[str, Any]]:
    return lambda p: {**p, key: value}


BUGS: dict[str, tuple[str, Callable[[dict[str, Any]], Any], int, str]] = {
    # name: (topic, change, which message of the topic, the CLI variant (see check_replay_file), where)
    "deep JSON nesting: RecursionError out of logs/reader.py _collect (json.loads)":
        ("/tree/tick", lambda p: b'{"a": ' + b"[" * 10_000 + b"]" * 10_000 + b"}", -1, 0),
    "last /tree/tick without 'tick': KeyError, logs/replay.py analyse":
        ("/tree/tick", _drop("tick"), -1, 0),
    "/stage sim_time_ns a string: ValueError, logs/replay.py _stage_times":
        ("/stage", _put("sim_time_ns", "x"), 0, 0),
    "/stage name a list: TypeError (unhashable), logs/replay.py _stage_times":
        ("/stage", _put("stage", ["a"]), 0, 0),
    "/failure handled_by of ints: TypeError, logs/replay.py format_summary (plain `cell replay`)":
        ("/failure", _put("handled_by", [1]), 0, 1),
    "/tree/tick without sim_time_ns: KeyError, cell/cli.py _cmd_replay --at-time":
        ("/tree/tick", _drop("sim_time_ns"), 0, 3),
    "/tree/tick 'tick' NaN: ValueError, cell/cli.py _cmd_replay --at-time / logs/replay.py state_at_tick":
        ("/tree/tick", _put("tick", float("nan")), 0, 3),
    "/tree/tick node without 'id': KeyError, logs/replay.py state_at_tick (--at-tick)":
        ("/tree/tick", lambda p: {**p, "nodes": [{"name": "x"}]}, 0, 2),
    "/blackboard change not an object: AttributeError, logs/replay.py state_at_tick (--at-tick)":
        ("/blackboard", _put("changes", ["x"]), 0, 2),
    "/tree/structure node without 'name' (one flipped byte): KeyError, logs/replay.py _render_tree (--at-tick)":
        ("/tree/structure", lambda p: {**p, "nodes": [{k.replace("name", "nbme"): v for k, v in n.items()}
                                                      for n in p["nodes"]]}, 0, 2),
    "/tree/structure nodes null: TypeError, logs/replay.py _render_tree (--at-tick)":
        ("/tree/structure", _put("nodes", None), 0, 2),
    "/tree/structure 'tick' a list: TypeError, logs/replay.py _structure_at":
        ("/tree/structure", _put("tick", [1]), 0, 0),
    "-Infinity in a payload: `cell replay --json` prints -Infinity, not JSON":
        ("/run/summary", _put("sim_time_s", float("-inf")), -1, 0),
}


@pytest.mark.parametrize("name", list(BUGS))
def test_known_payload_bug(corpus: Corpus, tmp_path: Path, name: str) -> None:
    topic, change, which, variant = BUGS[name]
    data = _with(corpus, topic, change, which=which)
    read_log(data)  # the file itself is a valid MCAP
    verdict, _ = execute(Case("replay", variant, "payloads", data), tmp_path)
    assert verdict.problems == []
