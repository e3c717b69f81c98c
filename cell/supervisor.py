"""The supervisor: a strict state machine around the tree. The tree is ticked only while running."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from statemachine import State, StateMachine


@dataclass(frozen=True)
class Transition:
    """One supervisor transition, as logged on /cell/state."""

    source: str
    target: str
    event: str
    reason: str


class Supervisor(StateMachine):
    """idle -(load)-> ready -(start)-> running <-> paused -> completed | failed | aborted; estop from anywhere live.

    Unknown or disallowed events raise `TransitionNotAllowed` (strict). `on_change` hears every
    transition with its reason.
    """

    idle = State(initial=True)
    ready = State()
    running = State()
    paused = State()
    completed = State(final=True)
    failed = State(final=True)
    aborted = State(final=True)
    estopped = State(final=True)

    load = idle.to(ready)
    start = ready.to(running)
    pause = running.to(paused)
    resume = paused.to(running)
    complete = running.to(completed)
    fail = running.to(failed) | paused.to(failed) | ready.to(failed)
    abort = running.to(aborted) | paused.to(aborted) | ready.to(aborted)
    estop = idle.to(estopped) | ready.to(estopped) | running.to(estopped) | paused.to(estopped)

    def __init__(self, on_change: Callable[[Transition], None] | None = None) -> None:
        self._on_change = on_change
        self.history: list[Transition] = []
        self.reason = ""
        super().__init__()

    def after_transition(self, event: str, source: State, target: State, reason: str = "",
                         **_: Any) -> None:
        record = Transition(source.id, target.id, str(getattr(event, "id", event)), reason)
        self.history.append(record)
        if reason:
            self.reason = reason
        if self._on_change is not None:
            self._on_change(record)

    @property
    def state(self) -> str:
        """The current state's id."""
        return str(self.current_state_value)

    @property
    def is_final(self) -> bool:
        return self.state in ("completed", "failed", "aborted", "estopped")
