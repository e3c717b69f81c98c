"""The focus stages W2 (under the front view C2) and W3 (under the side view C3).

The paper mounts the front and side views on 1-DOF platforms W2 and W3 "to be moved independently for auto
focus". Each moves its camera along the camera's optic axis; a telecentric lens keeps its magnification, so
the stage moves only the focal plane. Until the controller commands one, the view's own focusing holds B's
edge in focus ([sim.errors.side_views] focus: on the rim point forming B's edge, or on B's mid-plane); the
first command takes the lens over from where that focusing left it, and from then on the focal plane is
where the stage is, travelling at the stage's speed (SideCameraConfig.focus_stage: the SPEC's 1 mm/s).
The stage is a rigid one (the motion error source drives W1, W4 and W5 only): a focal plane off by its
0.3 um repeatability or a micrometre of backlash is the same focus to a lens with a +-1 mm depth of field.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from devices.clock import Clock
from devices.sim.config import AxisConfig
from devices.sim.stages import SimStage


class SideFocus:
    """W2 or W3, a `devices.protocols.Stage` of one axis (`axis`: "y" for W2, "x" for W3, mm).

    The axis's position is the focal plane's depth from the views' mid-plane through B's nominal centre along
    the camera's optic axis (+ away from the camera, i.e. +y for C2, +x for C3), mm.

    Args:
        name: "w2" or "w3".
        axis: the axis's name.
        cfg: its speed, resolution, repeatability and soft limits.
        clock: the run's clock.
        rng: the stage's own stream (its landing errors).
        autofocus_mm: where the view's own focusing holds the focal plane now, mm.
        before_command: called before a command changes the motion (the world catches up first).
    """

    def __init__(self, name: str, axis: str, cfg: AxisConfig, clock: Clock, rng: np.random.Generator,
                 autofocus_mm: Callable[[], float], before_command: Callable[[], None] | None = None) -> None:
        self.name = name
        self.axes = (axis,)
        self._axis, self._cfg, self._clock, self._rng = axis, cfg, clock, rng
        self._autofocus_mm = autofocus_mm
        self._before_command = before_command
        self._stage: SimStage | None = None  # created by the first command, where the lens's focus then is

    def position(self) -> dict[str, float]:
        """The focal plane's depth now, mm (where the view's own focusing holds it until the first command)."""
        if self._stage is None:
            return {self._axis: float(self._autofocus_mm())}
        return self._stage.position()

    def target(self) -> dict[str, float]:
        """The last commanded depth, mm (the current one before any command)."""
        return self.position() if self._stage is None else self._stage.target()

    def move_to(self, targets: Mapping[str, float]) -> None:
        """Start moving the focal plane to the depth given for the axis (absolute, mm); see SimStage.move_to
        for what is refused."""
        if self._stage is None:
            if self._before_command is not None:
                self._before_command()
            start = {self._axis: float(self._autofocus_mm())}
            self._stage = SimStage(self.name, {self._axis: self._cfg}, start, self._clock, self._rng,
                                   before_command=self._before_command)
        self._stage.move_to(targets)

    def is_moving(self) -> bool:
        """True while the focal plane travels."""
        return self._stage is not None and self._stage.is_moving()

    def stop(self) -> None:
        """Stop where the stage is (idempotent; nothing to stop before the first command)."""
        if self._stage is not None:
            self._stage.stop()

    def focus_mm(self, t_ns: int | None = None) -> float | None:
        """Truth for the renderer: the focal plane's true depth at `t_ns` (default now), mm; None while the
        view's own focusing holds it."""
        if self._stage is None:
            return None
        return self._stage.true_position(t_ns)[self._axis]
