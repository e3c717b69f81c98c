"""Autofocus of the top view: a coarse then a fine sweep of W1's z, scored by a focus measure."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from py_trees.common import Status

from behaviors.leaf import CellLeaf
from devices.protocols import DeviceError
from perception import focus

LOST_FRAME_RETRIES = 2

CenterFn = Callable[[CellLeaf], float]


def distinct_samples(z_mm: list[float], scores: list[float]) -> tuple[np.ndarray, np.ndarray]:
    """The sweep's samples with those at the same landed z (a stage's resolution can make two planned steps
    land on one position) merged: their mean score. Positions within 1 nm are the same."""
    z = np.round(np.asarray(z_mm, dtype=float), 6)
    unique, index = np.unique(z, return_inverse=True)
    merged = np.bincount(index, weights=np.asarray(scores, dtype=float)) / np.bincount(index)
    return unique, merged


class Autofocus(CellLeaf):
    """Sweep W1 z around `center(leaf)` (mm), score each C1 frame, and end at the sub-step peak.

    Two passes: `half_range_mm` at `step_mm`, then +-1.5 steps at step/4 around the coarse peak.
    Writes the focused z (mm) to `out_key`. FAILURE `focus_not_found` when the coarse peak lies at an end
    of the sweep or stands less than `min_contrast` times above the sweep's floor.
    """

    def __init__(self, name: str, center: CenterFn, out_key: str, *, half_range_mm: float,
                 step_mm: float, method: str = "tenengrad", min_contrast: float = 1.5,
                 reads: tuple[str, ...] = ()) -> None:
        super().__init__(name, reads=reads, writes=(out_key,))
        self.center = center
        self.out_key = out_key
        self.half_range_mm = half_range_mm
        self.step_mm = step_mm
        self.method = method
        self.min_contrast = min_contrast

    def initialise(self) -> None:
        super().initialise()
        z0 = self.center(self)
        self._plan = list(np.arange(z0 - self.half_range_mm, z0 + self.half_range_mm + 1e-9, self.step_mm))
        self._pass = 1
        self._z: list[float] = []
        self._scores: list[float] = []
        self._final_z: float | None = None
        self._lost = 0
        self._next_sample()

    def _next_sample(self) -> None:
        z = self._plan[len(self._z)]
        self.ctx.devices.w1.move_to({"z": float(z)})
        self._phase = "moving"

    def update(self) -> Status:
        w1, c1 = self.ctx.devices.w1, self.ctx.devices.c1
        if w1.is_moving():
            return Status.RUNNING
        if self._final_z is not None:
            return Status.SUCCESS
        if self._phase == "moving":
            c1.trigger()
            self._phase = "exposing"
            return Status.RUNNING
        if not c1.frame_ready():
            return Status.RUNNING
        try:
            frame = c1.read_frame()
        except DeviceError as error:
            if error.code != "frame_lost" or self._lost >= LOST_FRAME_RETRIES:
                raise
            self._lost += 1
            c1.trigger()  # one lost frame: take the same sample again
            return Status.RUNNING
        self.ctx.emit_frame("c1", frame.image)
        self._z.append(w1.position()["z"])
        # Every second pixel: the focus curve keeps its peak and the measure costs a tenth.
        self._scores.append(focus.measure(np.ascontiguousarray(frame.image[::2, ::2]), self.method))
        if len(self._z) < len(self._plan):
            self._next_sample()
            return Status.RUNNING
        return self._finish_pass()

    def _finish_pass(self) -> Status:
        z_mm, scores = distinct_samples(self._z, self._scores)
        if z_mm.size < 3:  # a sweep shorter than three steps, or a stage too coarse to land on them
            return self.fail("focus_not_found", f"sweep {self._pass} landed on {z_mm.size} distinct z position(s) "
                             f"in {min(self._z):.4f}..{max(self._z):.4f} mm: a focus peak needs at least 3")
        found = focus.peak(z_mm, scores)
        # Contrast, not the MAD significance: a short sweep around the peak has no flat floor to judge by.
        contrast = float(scores.max() / max(scores.min(), 1e-12))
        ok = contrast >= self.min_contrast and not found.at_sweep_end
        self.perception("focus", ok, "", {"z_mm": found.z_mm, "pass": self._pass, "samples": len(self._z)},
                        {"significance": found.significance, "contrast": contrast,
                         "at_sweep_end": found.at_sweep_end})
        if self._pass == 1 and not ok:
            where = "at the end of the sweep" if found.at_sweep_end else f"contrast {contrast:.2f}"
            return self.fail("focus_not_found", f"no focus peak in z {self._z[0]:.3f}..{self._z[-1]:.3f} mm "
                             f"({where})")
        if self._pass == 1:
            fine = self.step_mm / 4.0
            self._plan = list(np.arange(found.z_mm - 1.5 * self.step_mm, found.z_mm + 1.5 * self.step_mm + 1e-9,
                                        fine))
            self._pass, self._z, self._scores = 2, [], []
            self._next_sample()
            return Status.RUNNING
        self._final_z = float(found.z_mm)
        self.set(self.out_key, self._final_z)
        self.ctx.devices.w1.move_to({"z": self._final_z})
        self.feedback_message = f"in focus at z = {self._final_z:.4f} mm"
        return Status.RUNNING
