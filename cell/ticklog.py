"""What one tick of the tree did, as the `/tree/tick` and `/tree/structure` messages need it."""

from __future__ import annotations

from typing import Any

import py_trees
from py_trees.common import Status


class VisitRecorder(py_trees.visitors.VisitorBase):
    """Collects every node ticked in one tick: id, name, status, feedback and failure reason."""

    def __init__(self) -> None:
        super().__init__(full=False)
        self.visited: list[py_trees.behaviour.Behaviour] = []

    def initialise(self) -> None:
        self.visited = []

    def run(self, behaviour: py_trees.behaviour.Behaviour) -> None:
        self.visited.append(behaviour)

    def nodes(self) -> list[dict[str, str]]:
        return [{"id": str(node.id), "name": node.name, "status": node.status.name,
                 "feedback": node.feedback_message or "", "reason": reason_of(node)}
                for node in self.visited]


def reason_of(node: py_trees.behaviour.Behaviour) -> str:
    """A failed node's machine-readable reason: its own, or `child_failed:<child>` for composites."""
    if node.status != Status.FAILURE:
        return ""
    own = getattr(node, "reason", "")
    if own:
        return str(own)
    failed = [child.name for child in node.children if child.status == Status.FAILURE]
    return f"child_failed:{failed[-1]}" if failed else "failed"


def structure(root: py_trees.behaviour.Behaviour) -> dict[str, Any]:
    """The `/tree/structure` payload (without the tick)."""
    nodes = [{"id": str(node.id), "name": node.name, "type": type(node).__name__,
              "parent": str(node.parent.id) if node.parent is not None else None,
              "children": [str(child.id) for child in node.children]} for node in root.iterate()]
    return {"root_id": str(root.id), "nodes": nodes}


def handlers_of(node: py_trees.behaviour.Behaviour) -> list[str]:
    """Ancestors that failed with `node`, then the first one that did not (the handler), bottom-up."""
    chain = []
    parent = node.parent
    while parent is not None:
        chain.append(parent.name)
        if parent.status != Status.FAILURE:
            break
        parent = parent.parent
    return chain
