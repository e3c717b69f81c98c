"""The supervisor is a strict state machine: allowed paths only, every transition heard with its reason."""

from __future__ import annotations

import pytest
from statemachine.exceptions import TransitionNotAllowed

from cell.supervisor import Supervisor, Transition


def test_a_normal_run_and_its_transitions() -> None:
    heard: list[Transition] = []
    sup = Supervisor(on_change=heard.append)
    for event in ("load", "start", "pause", "resume", "complete"):
        sup.send(event, reason=event)
    assert sup.state == "completed"
    assert sup.is_final
    assert [(t.source, t.target, t.event) for t in heard] == [
        ("idle", "ready", "load"), ("ready", "running", "start"), ("running", "paused", "pause"),
        ("paused", "running", "resume"), ("running", "completed", "complete")]


@pytest.mark.parametrize("state_events", [("load", "start"), ("load", "start", "pause"), ("load",), ()])
def test_estop_from_every_live_state(state_events: tuple[str, ...]) -> None:
    sup = Supervisor()
    for event in state_events:
        sup.send(event)
    sup.send("estop", reason="button")
    assert sup.state == "estopped"
    assert sup.reason == "button"


def test_unknown_or_disallowed_events_raise() -> None:
    sup = Supervisor()
    with pytest.raises(TransitionNotAllowed):
        sup.send("complete")
    sup.send("load")
    sup.send("start")
    sup.send("abort", reason="operator")
    with pytest.raises(TransitionNotAllowed):
        sup.send("resume")
