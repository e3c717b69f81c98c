"""Camera leaves: trigger an exposure, wait for it, put the frame on the blackboard."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from py_trees.common import Status

from behaviors.leaf import CellLeaf
from devices.protocols import Camera, DeviceError, Frame


class GrabFrame(CellLeaf):
    """Expose `camera` and write the Frame to blackboard `key`. Retries a lost frame itself.

    With `average_frames` > 1 the frame is the pixel mean of that many exposures (noise and the
    frame-to-frame vibration fall with its square root; each exposure costs a frame time). With
    `keep_frames` > 1 the key holds that many separate frames (for a measurement that must check that
    the camera was steady).
    """

    def __init__(self, name: str, camera: str, key: str, *, lost_frame_retries: int = 2,
                 average_frames: int = 1, keep_frames: int = 1) -> None:
        super().__init__(name, writes=(key,))
        if average_frames < 1:
            raise ValueError(f"{name}: expected at least one frame to average, got {average_frames}")
        self.camera_name = camera
        self.key = key
        self.lost_frame_retries = lost_frame_retries
        self.average_frames = average_frames
        self.keep_frames = keep_frames  # > 1: the key holds a list of that many separate frames
        self._lost = 0
        self._frames: list[Frame] = []

    @property
    def camera(self) -> Camera:
        camera: Camera = getattr(self.ctx.devices, self.camera_name)
        return camera

    def initialise(self) -> None:
        super().initialise()
        self._lost = 0
        self._frames = []
        self.camera.trigger()

    def update(self) -> Status:
        if not self.camera.frame_ready():
            return Status.RUNNING
        try:
            frame = self.camera.read_frame()
        except DeviceError as error:
            if error.code != "frame_lost" or self._lost >= self.lost_frame_retries:
                raise
            self._lost += 1
            self.feedback_message = f"frame lost ({self._lost}), retaking"
            self.camera.trigger()
            return Status.RUNNING
        _check_frame(self.camera_name, frame)
        self.ctx.emit_frame(self.camera_name, frame.image)
        self._frames.append(frame)
        if len(self._frames) < max(self.average_frames, self.keep_frames):
            self.camera.trigger()
            return Status.RUNNING
        self.set(self.key, list(self._frames) if self.keep_frames > 1 else self._combined())
        return Status.SUCCESS

    def _combined(self) -> Frame:
        if len(self._frames) == 1:
            return self._frames[0]
        mean = np.mean([f.image for f in self._frames], axis=0)
        return replace(self._frames[-1], image=np.clip(np.rint(mean), 0, 255).astype(np.uint8))


def _check_frame(camera: str, frame: object) -> None:
    """A driver's frame must be a Frame with a non-empty 2-D uint8 image (devices.protocols): anything else
    (a float image with NaNs, an empty or colour array, None) is DeviceError "bad_frame" naming what came,
    so the run ends in the safe stop with the camera's name instead of a software fault in perception."""
    image = getattr(frame, "image", None)
    if not isinstance(image, np.ndarray) or image.ndim != 2 or image.dtype != np.uint8 or image.size == 0:
        shape = getattr(image, "shape", None)
        kind = getattr(image, "dtype", type(image).__name__)
        raise DeviceError(camera, "bad_frame", f"expected a non-empty 2-D uint8 image, got shape {shape} of {kind}")
