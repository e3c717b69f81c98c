"""Motion leaves: move a stage to a goal computed when the leaf starts, and wait for it."""

from __future__ import annotations

from collections.abc import Callable

from py_trees.common import Status

from behaviors.leaf import CellLeaf
from devices.protocols import Stage

TargetFn = Callable[[CellLeaf], dict[str, float]]


class MoveStage(CellLeaf):
    """Send `stage` to the target that `target(leaf)` computes at `initialise()`; SUCCESS on arrival.

    FAILURE `stage_timeout` when the move takes longer than `timeout_s` of run time.
    """

    def __init__(self, name: str, stage: str, target: TargetFn, *, reads: tuple[str, ...] = (),
                 writes: tuple[str, ...] = (), timeout_s: float = 60.0) -> None:
        super().__init__(name, reads=reads, writes=writes)
        self.stage_name = stage
        self.target = target
        self.timeout_s = timeout_s
        self._deadline_s = 0.0

    @property
    def stage(self) -> Stage:
        stage: Stage = getattr(self.ctx.devices, self.stage_name)
        return stage

    def initialise(self) -> None:
        super().initialise()
        goal = self.target(self)
        self.command(self.stage_name, "move_to", **goal)
        self.stage.move_to(goal)
        self._deadline_s = self.ctx.now_s() + self.timeout_s
        self.feedback_message = f"moving {self.stage_name} to {goal}"

    def update(self) -> Status:
        if not self.stage.is_moving():
            return Status.SUCCESS
        if self.ctx.now_s() > self._deadline_s:
            self.stage.stop()
            return self.fail("stage_timeout", f"{self.stage_name} still moving after {self.timeout_s:.0f} s")
        return Status.RUNNING

    def terminate(self, new_status: Status) -> None:
        # Interrupted while running (a higher-priority branch or an abort): do not leave the stage
        # travelling. A leaf that already finished must not stop a motion someone else started.
        if new_status == Status.INVALID and self.status == Status.RUNNING and self.stage.is_moving():
            self.stage.stop()


def move_by(stage: str, **deltas: float) -> TargetFn:
    """Target relative to the stage's current target (e.g. lift W4 by 1 mm: move_by("w4", z=1.0))."""

    def target(leaf: CellLeaf) -> dict[str, float]:
        current = getattr(leaf.ctx.devices, stage).target()
        return {axis: current[axis] + delta for axis, delta in deltas.items()}

    return target


def from_blackboard(key: str) -> TargetFn:
    """Target read from a blackboard key holding {axis: value}."""

    def target(leaf: CellLeaf) -> dict[str, float]:
        return dict(leaf.get(key))

    return target
