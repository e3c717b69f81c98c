"""Camera frames as foxglove.CompressedImage payloads: small JPEG previews, lossless PNG full frames.

Previews are for looking (every frame, cheap); full frames are for re-running perception on what
a failing leaf saw, so they are PNG and bit-exact.
"""

from __future__ import annotations

import base64
from typing import Any

import cv2
import numpy as np

NS_PER_S = 1_000_000_000
PREVIEW_WIDTH_PX = 320
PREVIEW_JPEG_QUALITY = 80
# Measured on a 1280 x 1024 frame with 2 % noise: zlib level 3 with the RLE strategy takes ~26 ms
# for 0.77 MB, against ~41 ms for 0.86 MB with the default strategy (noise defeats string matching).
FULL_PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 3, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]


def foxglove_time(time_ns: int) -> dict[str, int]:
    """A foxglove `time` {sec, nsec} from integer nanoseconds (negative times clamp to 0)."""
    sec, nsec = divmod(max(int(time_ns), 0), NS_PER_S)
    return {"sec": sec, "nsec": nsec}


def _check_image(image: np.ndarray) -> np.ndarray:
    """The image as a C-contiguous 2-D uint8 array, or ValueError naming what came instead."""
    if not isinstance(image, np.ndarray) or image.ndim != 2 or image.dtype != np.uint8:
        shape = getattr(image, "shape", None)
        dtype = getattr(image, "dtype", type(image).__name__)
        raise ValueError(f"Expected a 2-D uint8 image (rows, cols), got shape {shape} of {dtype}")
    if image.size == 0:
        raise ValueError(f"Expected a non-empty image, got one of shape {image.shape}")
    return np.ascontiguousarray(image)


def preview_jpeg(image: np.ndarray, *, width_px: int = PREVIEW_WIDTH_PX) -> bytes:
    """JPEG bytes of `image` (rows, cols) uint8, downscaled to `width_px` wide (never upscaled)."""
    image = _check_image(image)
    rows, cols = image.shape
    if cols > width_px:
        height_px = max(1, round(rows * width_px / cols))
        # INTER_AREA averages the pixels it drops, so the noise does not alias into the preview
        image = cv2.resize(image, (width_px, height_px), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, PREVIEW_JPEG_QUALITY])
    if not ok:
        raise ValueError(f"OpenCV could not JPEG-encode an image of shape {image.shape}")
    return buf.tobytes()


def full_png(image: np.ndarray) -> bytes:
    """Lossless PNG bytes of `image` (rows, cols) uint8 at full size."""
    image = _check_image(image)
    ok, buf = cv2.imencode(".png", image, FULL_PNG_PARAMS)
    if not ok:
        raise ValueError(f"OpenCV could not PNG-encode an image of shape {image.shape}")
    return buf.tobytes()


def compressed_image(data: bytes, image_format: str, frame_id: str, time_ns: int) -> dict[str, Any]:
    """A foxglove.CompressedImage payload (JSON flavour: `data` as base64 text)."""
    return {
        "timestamp": foxglove_time(time_ns),
        "frame_id": frame_id,
        "data": base64.b64encode(data).decode("ascii"),
        "format": image_format,
    }


def frame_camera_and_reason(payload: dict[str, Any]) -> tuple[str, str]:
    """The (camera, reason) of a logged frame: its frame_id is "<camera>" or "<camera>:<reason>"."""
    camera, _, reason = str(payload.get("frame_id", "")).partition(":")
    return camera, reason


def image_bytes(payload: dict[str, Any]) -> bytes:
    """The compressed bytes (JPEG or PNG) of a logged foxglove.CompressedImage payload."""
    return base64.b64decode(payload["data"])


def decode_image(payload: dict[str, Any]) -> np.ndarray:
    """The logged frame as a 2-D uint8 array (rows, cols), e.g. to re-run perception on it."""
    buf = np.frombuffer(image_bytes(payload), dtype=np.uint8)
    image = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError(f"Could not decode the {payload.get('format')!r} frame {payload.get('frame_id')!r}")
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return image
