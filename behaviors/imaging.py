"""Camera leaves: trigger an exposure, wait for it, put the frame on the blackboard."""

from __future__ import annotations

from py_trees.common import Status

from behaviors.leaf import CellLeaf
from devices.protocols import Camera, DeviceError


class GrabFrame(CellLeaf):
    """Expose `camera` once and write the Frame to blackboard `key`. Retries one lost frame itself."""

    def __init__(self, name: str, camera: str, key: str, *, lost_frame_retries: int = 2) -> None:
        super().__init__(name, writes=(key,))
        self.camera_name = camera
        self.key = key
        self.lost_frame_retries = lost_frame_retries
        self._lost = 0

    @property
    def camera(self) -> Camera:
        camera: Camera = getattr(self.ctx.devices, self.camera_name)
        return camera

    def initialise(self) -> None:
        super().initialise()
        self._lost = 0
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
        self.set(self.key, frame)
        self.ctx.emit_frame(self.camera_name, frame.image)
        return Status.SUCCESS
