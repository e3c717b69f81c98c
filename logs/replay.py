"""Failure analysis of a log: what happened, where it failed, why, and the tree at any tick.

Everything is derived from the messages so that a log without its `/run/summary` (a crash) still
gets an analysis: outcome "incomplete", ticks counted, stage times from `/stage` pairs, and the
last failure as the best guess of where it went wrong.

The payloads come from `logs.reader.read_log`, which keeps only those that match their topic's schema,
so the fields read here have the types the schemas say; messages it dropped are in `problems`.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from logs.reader import LogContents

NS_PER_S = 1_000_000_000

# The paper's per-stage times (section V), in seconds, under the stage names microcell uses.
PAPER_STAGES_S: dict[str, float] = {
    "attitude_measure": 53.0,  # A's attitude measured (focus, centre, LTMI on P1..P3)
    "attitude_servo": 13.0,  # B's attitude servo, controller I
    "b_measure": 58.0,  # B's centre and counterbore measured
    "coarse": 10.0,  # open-loop x-y then z
    "refocus": 18.0,  # top view refocused on A and B
    "fine_centre": 11.0,  # controller II on the image error
    "p2_measure": 35.0,  # LTMI guided to P2'
    "fine_depth": 14.0,  # controller III
}
PAPER_TOTAL_S = 276.0  # includes sensor preparation, which has no stage of its own in the paper


def _stage_times(contents: LogContents, end_ns: int | None) -> tuple[dict[str, float], list[str]]:
    """Sim seconds per stage from /stage start/end pairs (repeats add up) and the stages left open."""
    stages: dict[str, float] = {}
    open_since: dict[str, int] = {}
    for payload in contents.payloads("/stage"):
        name, time_ns = payload.get("stage", "?"), int(payload.get("sim_time_ns", 0))
        if payload.get("event") == "start":
            open_since[name] = time_ns
            stages.setdefault(name, 0.0)
        elif payload.get("event") == "end" and name in open_since:
            stages[name] = stages.get(name, 0.0) + (time_ns - open_since.pop(name)) / NS_PER_S
    for name, start_ns in open_since.items():
        # a stage still running when the log ends: count it up to the last tick
        if end_ns is not None and end_ns >= start_ns:
            stages[name] = stages.get(name, 0.0) + (end_ns - start_ns) / NS_PER_S
    return stages, list(open_since)


def _handled_and_continued(failures: list[dict[str, Any]], last_tick: int | None) -> int:
    """Failures that an ancestor handled (Retry, Selector...) after which the run ticked on."""
    if last_tick is None:
        return 0
    return sum(1 for f in failures if f.get("handled_by") and int(f.get("tick", 0)) < last_tick)


def _structure_at(contents: LogContents, tick: int | None) -> dict[str, Any] | None:
    """The last /tree/structure published at or before `tick` (the last one if tick is None)."""
    found = None
    for payload in contents.payloads("/tree/structure"):
        if tick is None or int(payload.get("tick", 0)) <= tick:
            found = payload
    return found


def _tick_payload(contents: LogContents, tick: int) -> dict[str, Any] | None:
    return next((p for p in contents.payloads("/tree/tick") if p.get("tick") == tick), None)


def _reason_chain(contents: LogContents, failure: dict[str, Any]) -> list[str]:
    """The failure, then each ancestor that failed with it at that tick, then the declared handlers."""
    chain = [f"{failure.get('leaf')} [{failure.get('reason')}]: {failure.get('message')}"]
    tick = int(failure.get("tick", 0))
    structure = _structure_at(contents, tick)
    tick_payload = _tick_payload(contents, tick)
    named: set[str] = set()
    if structure is not None:
        by_id = {n["id"]: n for n in structure.get("nodes", [])}
        visited = {n["id"]: n for n in (tick_payload or {}).get("nodes", [])}
        node = by_id.get(failure.get("leaf_id", ""))
        climbed: set[str] = set()
        while node is not None and node.get("parent") is not None:
            node = by_id.get(node["parent"])
            if node is None or node["id"] in climbed:
                break  # a parent missing, or a malformed structure whose parents go round in a cycle
            climbed.add(node["id"])
            seen = visited.get(node["id"])
            if seen is None or seen.get("status") != "FAILURE":
                break  # the failure stopped here: this ancestor absorbed it
            detail = f" [{seen['reason']}]" if seen.get("reason") else ""
            feedback = f": {seen['feedback']}" if seen.get("feedback") else ""
            chain.append(f"{node['name']} ({node.get('type', '?')}) FAILURE{detail}{feedback}")
            named.add(node["name"])
    chain.extend(f"handled by {h}" for h in failure.get("handled_by", []) if h not in named)
    return chain


def _final_failure(failures: list[dict[str, Any]], failed_leaf: str | None) -> dict[str, Any] | None:
    if failed_leaf is not None:
        matching = [f for f in failures if f.get("leaf") == failed_leaf]
        if matching:
            return matching[-1]
    candidates = [f for f in failures if not f.get("handled_by")] or failures
    return candidates[-1] if candidates else None


def analyse(contents: LogContents) -> dict[str, Any]:
    """A JSON-able failure analysis of a log: outcome, where and why it failed, times, retries.

    Keys: outcome ("success" | "failed" | "aborted", or "incomplete" when the log has no
    /run/summary), reason, failed_leaf, ticks (counted /tree/tick messages), sim_time_s,
    wall_time_s, stages (sim s per stage), open_stages, paper_stages, paper_total_s, measured,
    truth, failures, retries, reason_chain, truncated, problems, dropped (per topic: the count of
    messages the reader dropped as unusable and the first reason), topics.
    """
    ticks = contents.payloads("/tree/tick")
    summary = contents.last("/run/summary")
    failures = contents.payloads("/failure")
    last_tick = int(ticks[-1]["tick"]) if ticks else None
    end_ns = int(ticks[-1].get("sim_time_ns", 0)) if ticks else None
    stages, open_stages = _stage_times(contents, end_ns)
    problems = list(contents.problems)

    if summary is not None:
        outcome = summary.get("outcome", "incomplete")
        reason = summary.get("reason", "")
        failed_leaf = summary.get("failed_leaf")
        sim_time_s = summary.get("sim_time_s")
        wall_time_s = summary.get("wall_time_s")
        measured = summary.get("measured", {})
        truth = summary.get("truth")
        if summary.get("ticks") is not None and summary["ticks"] != len(ticks):
            problems.append(f"the summary reports {summary['ticks']} ticks, the log holds {len(ticks)}")
    else:
        outcome = "incomplete"
        ended = "the file is truncated" if contents.truncated else "the file was finished"
        if "/run/summary" in contents.dropped:
            reason = "the log's /run/summary is unusable (see problems): analysed from the other messages"
        else:
            reason = f"no /run/summary in the log ({ended}): the run did not complete"
        root_failed = bool(ticks) and ticks[-1].get("root_status") == "FAILURE"
        final = _final_failure(failures, None)
        failed_leaf = (
            final.get("leaf") if final is not None and (root_failed or not final.get("handled_by")) else None
        )
        sim_time_s = end_ns / NS_PER_S if end_ns is not None else None
        wall_time_s = _wall_time_s(ticks)
        measured = {}
        last_truth = contents.last("/sim/truth")
        truth = {k: v for k, v in last_truth.items() if k != "tick"} if last_truth else None

    # A run that succeeded has no final failure, only handled ones (counted in retries).
    final_failure = _final_failure(failures, failed_leaf) if outcome != "success" else None
    return {
        "outcome": outcome,
        "reason": reason,
        "failed_leaf": failed_leaf,
        "ticks": len(ticks),
        "last_tick": last_tick,
        "sim_time_s": sim_time_s,
        "wall_time_s": wall_time_s,
        "stages": stages,
        "open_stages": open_stages,
        "paper_stages": dict(PAPER_STAGES_S),
        "paper_total_s": PAPER_TOTAL_S,
        "measured": measured,
        "truth": truth,
        "seed": summary.get("seed") if summary else _seed_from_metadata(contents),
        "failures": failures,
        "retries": _handled_and_continued(failures, last_tick),
        "reason_chain": _reason_chain(contents, final_failure) if final_failure is not None else [],
        "truncated": contents.truncated,
        "problems": problems,
        "dropped": {topic: {"count": count, "first": first} for topic, (count, first) in contents.dropped.items()},
        "topics": contents.topics,
    }


def _wall_time_s(ticks: list[dict[str, Any]]) -> float | None:
    if not ticks:
        return None
    first, last = ticks[0], ticks[-1]
    span_ns = int(last.get("wall_time_ns", 0)) - int(first.get("wall_time_ns", 0))
    return (span_ns + int(last.get("wall_duration_ns", 0))) / NS_PER_S


def _seed_from_metadata(contents: LogContents) -> int | None:
    try:
        return int(contents.metadata.get("microcell", {})["seed"])
    except (KeyError, ValueError):
        return None


def state_at_tick(contents: LogContents, tick: int) -> dict[str, Any]:
    """The tree and blackboard as they stood after tick `tick`.

    Each node keeps the status/feedback of the last tick (<= `tick`) that visited it; nodes never
    visited are INVALID. Returns {"tick", "sim_time_s", "tip", "nodes": {id: {...}},
    "blackboard": {key: value}, "text"}, where "text" is the tree as an indented text tree.
    """
    nodes: dict[str, dict[str, Any]] = {}
    tip_id, sim_time_s, reached = None, None, None
    for payload in contents.payloads("/tree/tick"):
        if int(payload.get("tick", 0)) > tick:
            break
        reached = int(payload["tick"])
        tip_id = payload.get("tip_id")
        sim_time_s = int(payload.get("sim_time_ns", 0)) / NS_PER_S
        for node in payload.get("nodes", []):
            nodes[node["id"]] = {**node, "tick": reached}
    blackboard: dict[str, Any] = {}
    for payload in contents.payloads("/blackboard"):
        if int(payload.get("tick", 0)) > tick:
            break
        for change in payload.get("changes", []):
            blackboard[change["key"]] = change.get("new")
    structure = _structure_at(contents, tick)
    lines = [f"tick {tick}" + (f" (last logged tick {reached})" if reached != tick else "")]
    if sim_time_s is not None:
        lines[0] += f", sim time {sim_time_s:.2f} s"
    lines.extend(_render_tree(structure, nodes, tip_id) if structure else _render_flat(nodes, tip_id))
    lines.append("blackboard:")
    lines.extend(f"    {key} = {_short(value)}" for key, value in sorted(blackboard.items()))
    if not blackboard:
        lines.append("    (empty)")
    return {
        "tick": tick,
        "last_logged_tick": reached,
        "sim_time_s": sim_time_s,
        "tip_id": tip_id,
        "nodes": nodes,
        "blackboard": blackboard,
        "text": "\n".join(lines),
    }


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _node_line(depth: int, name: str, kind: str, state: dict[str, Any] | None, is_tip: bool) -> str:
    status = state["status"] if state else "INVALID"
    text = f"{'    ' * depth}[{status}] {name}" + (f" ({kind})" if kind else "")
    if state and state.get("reason"):
        text += f" reason={state['reason']}"
    if state and state.get("feedback"):
        text += f" -- {state['feedback']}"
    return text + ("  <== tip" if is_tip else "")


def _render_tree(
    structure: dict[str, Any], nodes: dict[str, dict[str, Any]], tip_id: str | None
) -> list[str]:
    by_id = {n["id"]: n for n in structure.get("nodes", [])}
    lines: list[str] = []
    stack: list[tuple[str, int]] = [(structure.get("root_id", ""), 0)]
    seen: set[str] = set()
    while stack:
        node_id, depth = stack.pop()
        node = by_id.get(node_id)
        if node is None or node_id in seen:
            continue
        seen.add(node_id)  # a malformed structure with a cycle must not loop forever
        lines.append(
            _node_line(depth, node["name"], node.get("type", ""), nodes.get(node_id), node_id == tip_id)
        )
        stack.extend((child, depth + 1) for child in reversed(node.get("children", [])))
    return lines


def _render_flat(nodes: dict[str, dict[str, Any]], tip_id: str | None) -> list[str]:
    lines = ["(no /tree/structure in the log: nodes as visited)"]
    lines.extend(_node_line(0, n["name"], "", n, node_id == tip_id) for node_id, n in nodes.items())
    return lines


def _fmt_s(value: Any) -> str:
    return f"{value:.1f} s" if isinstance(value, (int, float)) else "-"


def _items(mapping: Any) -> Iterable[tuple[str, Any]]:
    return mapping.items() if isinstance(mapping, dict) else []


def format_summary(analysis: dict[str, Any]) -> str:
    """A plain-text report of `analyse()`'s result, for the terminal."""
    a = analysis
    lines = [f"outcome: {a['outcome']}" + (f" ({a['reason']})" if a.get("reason") else "")]
    if a.get("failed_leaf"):
        lines.append(f"failed leaf: {a['failed_leaf']}")
    if a.get("reason_chain"):
        lines.append("why:")
        lines.extend(f"    {'<- ' if i else ''}{step}" for i, step in enumerate(a["reason_chain"]))
    sim_s, wall_s = _fmt_s(a.get("sim_time_s")), _fmt_s(a.get("wall_time_s"))
    lines.append(f"ticks: {a['ticks']}   sim time: {sim_s}   wall time: {wall_s}")
    if a.get("seed") is not None:
        lines.append(f"seed: {a['seed']}")
    lines.append(f"failures: {len(a.get('failures', []))}   handled and retried: {a.get('retries', 0)}")
    for failure in a.get("failures", [])[-10:]:
        handled = ", ".join(failure.get("handled_by", [])) or "not handled"
        lines.append(
            f"    tick {failure.get('tick')}: {failure.get('leaf')} [{failure.get('reason')}] ({handled})"
        )
    lines.append("stages (sim s):        run    paper")
    stages = a.get("stages", {})
    paper = a.get("paper_stages", {})
    for name in [*paper, *(s for s in stages if s not in paper)]:
        run = _fmt_s(stages.get(name)) if name in stages else "-"
        ref = _fmt_s(paper.get(name)) if name in paper else ""
        note = "  (still running at the end)" if name in a.get("open_stages", []) else ""
        lines.append(f"    {name:<18} {run:>8} {ref:>8}{note}")
    lines.append(f"    {'total':<18} {_fmt_s(a.get('sim_time_s')):>8} {_fmt_s(a.get('paper_total_s')):>8}")
    for title, key in (("measured", "measured"), ("truth", "truth")):
        values = a.get(key)
        if values:
            lines.append(f"{title}: " + ", ".join(f"{k}={_short(v, 40)}" for k, v in _items(values)))
    if a.get("truncated"):
        lines.append("log: TRUNCATED (the file was cut short; what follows the cut is lost)")
    for problem in a.get("problems", []):
        lines.append(f"log problem: {problem}")
    return "\n".join(lines)
