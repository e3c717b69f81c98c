"""A simulated cell brought to where the optimised profile measures A's thickness: A hovering over B.

The coarse alignment of behaviors.stages_optimised leaves A's lower surface HOVER_CLEARANCE_MM above B's top,
over B's measured centre but off B's true one by A's nominal uncertainty (+-0.2 mm per axis: the optimised
profile never measures A's centre before the fine centring). This module puts A there directly, from truth,
with W4 commands (two: the second corrects W4's misaligned axes), so that the thickness measurement is tested
on the frames the tree would see without running the tree's earlier stages. Tests and benchmarks only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from behaviors.stages_optimised import HOVER_CLEARANCE_MM
from devices.clock import SimClock
from devices.sim import SimCell, SimConfig

A_OFFSET_MAX_MM = 0.2
"""A's centre off B's, uniform +- per axis: A's x-y is known only nominally when it hovers."""


@dataclass
class HoverScene:
    """A cell with A hovering over B, its clock, and where A's centre is meant to be (B's true centre plus
    the drawn offset), world x-y mm."""

    cell: SimCell
    clock: SimClock
    b_centre_xy_mm: tuple[float, float]

    @property
    def a_thickness_um(self) -> float:
        """A's true (as made) thickness, um."""
        return self.cell.as_made.parts.a_thickness_mm * 1000.0

    def settle(self, max_s: float = 60.0) -> None:
        """Advance the clock until every stage (focus stages included) has stopped."""
        devices = self.cell.devices
        stages = [devices.w1, devices.w4, devices.w5, self.cell.w2, self.cell.w3]
        for _ in range(int(max_s / 0.1)):
            if not any(stage.is_moving() for stage in stages):
                return
            self.clock.advance(0.1)
        raise AssertionError(f"stages still moving after {max_s} s")


def hover_scene(seed: int, world: Literal["paper", "ideal"] = "paper", *, offset_mm: tuple[float, float] | None = None,
                clearance_mm: float = HOVER_CLEARANCE_MM, config: SimConfig | None = None) -> HoverScene:
    """Trial `seed` with A's lower-surface centre `clearance_mm` above B's top-surface centre, A's centre
    off B's by `offset_mm` (default: drawn from the seed, uniform +-A_OFFSET_MAX_MM per axis)."""
    clock = SimClock()
    cell = SimCell(config or SimConfig(world=world), seed, clock)
    if offset_mm is None:
        rng = np.random.default_rng([seed, 0x5CA1E])
        offset_mm = tuple(float(x) for x in rng.uniform(-A_OFFSET_MAX_MM, A_OFFSET_MAX_MM, size=2))  # type: ignore[assignment]
    assert offset_mm is not None
    world = cell.world
    top = np.zeros(3)
    for _ in range(2):  # A starts above and beside B: a straight path down to the hover stays clear of it
        world.sync()
        a, b = world.a_pose(), world.b_pose()
        top = b.origin_mm + cell.as_made.parts.b_counterbore_depth_mm * b.normal
        step = np.array([top[0] + offset_mm[0], top[1] + offset_mm[1], top[2] + clearance_mm]) - a.origin_mm
        w4 = cell.w4.target()
        cell.w4.move_to({"x": w4["x"] + step[0], "y": w4["y"] + step[1], "z": w4["z"] + step[2]})
        _wait(cell, clock)
    return HoverScene(cell, clock, (float(top[0]), float(top[1])))


def _wait(cell: SimCell, clock: SimClock) -> None:
    for _ in range(2000):
        if not cell.w4.is_moving():
            return
        clock.advance(0.1)
    raise AssertionError("W4 still moving after 200 s")


def focus_on_a(scene: HoverScene) -> None:
    """Truth: move W2 and W3 to put both focal planes through A's centre, and wait for them."""
    cell = scene.cell
    cell.world.sync()
    a = cell.world.a_pose()
    for stage, view, axis, component in ((cell.w2, cell._front, "y", 1), (cell.w3, cell._side, "x", 0)):
        centre = np.asarray(cell.config.placement.b_nominal_floor_center_mm, dtype=float)
        centre = centre + np.array([0.0, 0.0, cell.config.parts.b_counterbore_depth_mm])
        stage.move_to({axis: float((view.rotation @ (a.origin_mm - centre))[component])})
    scene.settle()


def grab(scene: HoverScene, camera: str, frames: int = 4) -> np.ndarray:
    """The pixel mean of `frames` exposures of `camera` ("c2" or "c3"), uint8."""
    cam = scene.cell.camera(camera)
    images = []
    for _ in range(frames):
        cam.trigger()
        scene.clock.advance(cam._frame_ns / 1e9)
        images.append(cam.read_frame().image.astype(np.float64))
    out: np.ndarray = np.clip(np.rint(np.mean(images, axis=0)), 0, 255).astype(np.uint8)
    return out
