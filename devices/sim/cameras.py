"""Simulated cameras: trigger, a frame ready one exposure later, rendered when read; drop/dead faults."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from devices.clock import NS_PER_S, Clock
from devices.protocols import DeviceError, Frame


class SimCamera:
    """A camera implementing `devices.protocols.Camera`.

    Args:
        name: "c1", "c2" or "c3".
        shape: (rows, cols) of its frames.
        um_per_px: pixel size in the object (telecentric), um.
        frame_time_s: trigger to frame ready, s.
        clock: the run's clock.
        render: draws the scene as it is now, (rows, cols) uint8.
    """

    def __init__(self, name: str, shape: tuple[int, int], um_per_px: float, frame_time_s: float, clock: Clock,
                 render: Callable[[], np.ndarray]) -> None:
        self.name = name
        self.shape = shape
        self._um_per_px = um_per_px
        self._frame_ns = round(frame_time_s * NS_PER_S)
        self._clock = clock
        self._render = render
        self._triggered_ns: int | None = None
        self._seq = -1
        self._drops: list[int] = []
        self._dead_at_ns: int | None = None

    def schedule_drop(self, at_ns: int) -> None:
        """The first frame read at or after `at_ns` is lost (DeviceError "frame_lost", once)."""
        self._drops.append(at_ns)
        self._drops.sort()

    def schedule_dead(self, at_ns: int) -> None:
        """Every read at or after `at_ns` raises DeviceError "camera_dead"."""
        self._dead_at_ns = at_ns if self._dead_at_ns is None else min(self._dead_at_ns, at_ns)

    def trigger(self) -> None:
        """Start one exposure (restarts a pending one); the frame is ready frame_time_s later."""
        self._triggered_ns = self._clock.now_ns()
        self._seq += 1

    def frame_ready(self) -> bool:
        """True once the triggered exposure can be read."""
        return self._triggered_ns is not None and self._clock.now_ns() >= self._triggered_ns + self._frame_ns

    def read_frame(self) -> Frame:
        """The triggered frame, rendered now (the scene at read time); the trigger is consumed.

        Raises DeviceError: "camera_dead", "not_triggered", "not_ready", or "frame_lost" (the frame is gone).
        """
        now = self._clock.now_ns()
        if self._dead_at_ns is not None and now >= self._dead_at_ns:
            raise DeviceError(self.name, "camera_dead", "no response from the camera")
        if self._triggered_ns is None:
            raise DeviceError(self.name, "not_triggered", "read_frame() without trigger()")
        if now < self._triggered_ns + self._frame_ns:
            wait_s = (self._triggered_ns + self._frame_ns - now) / NS_PER_S
            raise DeviceError(self.name, "not_ready", f"frame not ready for another {wait_s:.3f} s")
        self._triggered_ns = None
        if self._drops and self._drops[0] <= now:
            self._drops.pop(0)
            raise DeviceError(self.name, "frame_lost", f"frame {self._seq} lost in transfer")
        image = self._render()
        image.setflags(write=False)
        return Frame(camera=self.name, image=image, t_ns=now, seq=self._seq, um_per_px=self._um_per_px)
