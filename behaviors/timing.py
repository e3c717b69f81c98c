"""`StageTimer`: marks the start and end of a process stage in the log (sim time per stage)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import py_trees
from py_trees.common import Status

StageEmit = Callable[[str, str], None]


class StageTimer(py_trees.decorators.Decorator):
    """Pass the child's status through; emit `/stage` start and end events around it."""

    def __init__(self, stage: str, child: py_trees.behaviour.Behaviour) -> None:
        super().__init__(name=f"Stage[{stage}]", child=child)
        self.stage = stage
        self._emit: Callable[[str, dict[str, Any]], None] | None = None
        self._open = False

    def setup(self, **kwargs: Any) -> None:
        context = kwargs.get("context")
        self._emit = getattr(context, "emit", None)

    def initialise(self) -> None:
        self._open = True
        if self._emit:
            self._emit("/stage", {"stage": self.stage, "event": "start", "status": "RUNNING"})

    def update(self) -> Status:
        return self.decorated.status

    def terminate(self, new_status: Status) -> None:
        if self._open and new_status != Status.RUNNING:
            self._open = False
            if self._emit:
                self._emit("/stage", {"stage": self.stage, "event": "end", "status": new_status.name})
