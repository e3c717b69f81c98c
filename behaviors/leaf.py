"""The base class of every leaf: context at `setup()`, structured failures, blackboard access."""

from __future__ import annotations

from typing import Any

import py_trees
from py_trees.common import Access, Status

from behaviors.context import CellContext, FailureRecord, Roi
from devices.protocols import Frame


class CellLeaf(py_trees.behaviour.Behaviour):
    """A leaf of the assembly tree.

    Subclasses declare blackboard keys with `reads` / `writes` and implement `initialise` (send the goal)
    and `update` (poll and decide). A task failure is `self.fail(reason, message)`; an exception is a fault.
    """

    reads: tuple[str, ...] = ()
    writes: tuple[str, ...] = ()

    def __init__(self, name: str, reads: tuple[str, ...] = (), writes: tuple[str, ...] = ()) -> None:
        super().__init__(name)
        self.reason = ""
        self.bb = self.attach_blackboard_client(name=name)
        for key in (*self.reads, *reads):
            self.bb.register_key(key=key, access=Access.READ)
        for key in (*self.writes, *writes):
            self.bb.register_key(key=key, access=Access.WRITE)
        self._ctx: CellContext | None = None

    @property
    def ctx(self) -> CellContext:
        if self._ctx is None:
            raise RuntimeError(f"{self.name}: setup(context=...) was not called before ticking")
        return self._ctx

    def setup(self, **kwargs: Any) -> None:
        context = kwargs.get("context")
        if not isinstance(context, CellContext):
            raise TypeError(f"{self.name}: setup() expects context=CellContext, got {context!r}")
        self._ctx = context

    def initialise(self) -> None:
        self.reason = ""
        self.feedback_message = ""

    def get(self, key: str) -> Any:
        """Read a blackboard key; a missing key is a programming fault, named."""
        if not self.bb.exists(key):
            raise KeyError(f"{self.name}: blackboard key {key!r} has not been written yet")
        return self.bb.get(key)

    def set(self, key: str, value: Any) -> None:
        """Write a blackboard key; the change (old, new, writer) is kept for the log."""
        old = self.bb.get(key) if self.bb.exists(key) else None
        self.bb.set(key, value, overwrite=True)
        self.ctx.blackboard_writes.append((key, old, value, self.name))

    def fail(self, reason: str, message: str) -> Status:
        """Return FAILURE with a machine-readable reason, recorded for the log."""
        self.reason = reason
        self.feedback_message = f"{reason}: {message}"
        self.ctx.failures.append(
            FailureRecord(self.name, str(self.id), reason, message, self.ctx.clock.now_ns())
        )
        return Status.FAILURE

    def perception(self, kind: str, ok: bool, reason: str, result: dict[str, Any],
                   quality: dict[str, Any]) -> None:
        """Log a perception result with its quality figures."""
        self.ctx.emit("/perception", {"leaf": self.name, "kind": kind, "ok": ok, "reason": reason,
                                      "result": result, "quality": quality})

    def keep_frame(self, frame: Frame, reason: str, roi: Roi | None = None) -> None:
        """Keep the frame a decision used, lossless, so perception can be re-run on it (`roi`: the part
        the measurement looked at, in full-image pixels; None keeps it whole)."""
        self.ctx.emit_frame(frame.camera, frame.image, full=True, reason=f"{reason}:{self.name}", roi=roi)

    def command(self, device: str, command: str, **args: Any) -> None:
        """Log a device command."""
        self.ctx.emit("/device", {"device": device, "command": command, "args": args})
