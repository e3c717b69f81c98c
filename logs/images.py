"""Camera frames as foxglove.CompressedImage payloads: small JPEG previews, lossless PNG full frames.

Previews are for looking (every frame, cheap); full frames are for re-running perception on what
a failing leaf saw, so they are PNG and bit-exact. `preview_message` and `full_message` build a
logged message's JSON bytes straight from the image: pure functions of their arguments, so the
recorder runs them on its encoding thread (OpenCV releases the GIL while it resizes and encodes).
"""

from __future__ import annotations

import base64
import json
from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np

NS_PER_S = 1_000_000_000
PREVIEW_WIDTH_PX = 320
PREVIEW_JPEG_QUALITY = 80
# Lossless PNG of the simulated frames (2 % noise), measured: libpng's default tries all five row filters
# per row, about half of the time, for nothing on noise; with no filter, zlib level 1 with the RLE
# strategy takes ~1.5 ms for a 495 x 495 decision crop (100 kB) and ~16 ms for a 1280 x 1024 frame
# (0.74 MB), against ~2.8 ms (94 kB) and ~30 ms (0.77 MB) with all filters, and ~0.2 ms (165 kB) and
# ~2 ms (1.31 MB) stored uncompressed (level 0), which would about double a log's frames.
FULL_PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]
if hasattr(cv2, "IMWRITE_PNG_FILTER"):  # OpenCV >= 4.10
    FULL_PNG_PARAMS += [cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE]


def foxglove_time(time_ns: int) -> dict[str, int]:
    """A foxglove `time` {sec, nsec} from integer nanoseconds (negative times clamp to 0)."""
    sec, nsec = divmod(max(int(time_ns), 0), NS_PER_S)
    return {"sec": sec, "nsec": nsec}


def check_image(image: np.ndarray) -> None:
    """ValueError naming what came instead of a non-empty 2-D uint8 image (rows, cols)."""
    if not isinstance(image, np.ndarray) or image.ndim != 2 or image.dtype != np.uint8:
        shape = getattr(image, "shape", None)
        dtype = getattr(image, "dtype", type(image).__name__)
        raise ValueError(f"Expected a 2-D uint8 image (rows, cols), got shape {shape} of {dtype}")
    if image.size == 0:
        raise ValueError(f"Expected a non-empty image, got one of shape {image.shape}")


def _check_image(image: np.ndarray) -> np.ndarray:
    """The image as a C-contiguous 2-D uint8 array, or ValueError naming what came instead."""
    check_image(image)
    return np.ascontiguousarray(image)


def preview_jpeg(image: np.ndarray, *, width_px: int = PREVIEW_WIDTH_PX) -> bytes:
    """JPEG bytes of `image` (rows, cols) uint8, downscaled to `width_px` wide (never upscaled)."""
    image = _check_image(image)
    rows, cols = image.shape
    if cols > width_px:
        height_px = max(1, round(rows * width_px / cols))
        # INTER_AREA averages the pixels it drops, so the noise does not alias into the preview. OpenCV
        # vectorises only its exact halving: 1280 -> 640 -> 320 takes ~0.1 ms, one 4x step ~0.6 ms.
        while image.shape[1] >= 2 * width_px and image.shape[0] >= 2 * height_px:
            image = cv2.resize(image, (image.shape[1] // 2, image.shape[0] // 2), interpolation=cv2.INTER_AREA)
        if image.shape != (height_px, width_px):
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


def compressed_image_json(
    data: bytes, image_format: str, frame_id: str, time_ns: int, roi_px: Sequence[int] | None = None
) -> bytes:
    """The compact JSON bytes of `compressed_image(...)` (plus `roi_px` if given), as `logs.jsonenc.encode`
    spells them, built without JSON-escaping the base64 text (which needs none): the same bytes, faster."""
    sec, nsec = divmod(max(int(time_ns), 0), NS_PER_S)
    head = f'{{"timestamp":{{"sec":{sec},"nsec":{nsec}}},"frame_id":{json.dumps(frame_id)},"data":"'
    tail = f'","format":{json.dumps(image_format)}'
    if roi_px is not None:
        tail += ',"roi_px":[' + ",".join(str(int(c)) for c in roi_px) + "]"
    return b"".join((head.encode("ascii"), base64.b64encode(data), tail.encode("ascii"), b"}"))


def preview_message(image: np.ndarray, camera: str, time_ns: int) -> bytes:
    """The JSON bytes of a preview message: `image`'s ~320 px JPEG, frame_id `camera`."""
    return compressed_image_json(preview_jpeg(image), "jpeg", camera, time_ns)


def full_message(image: np.ndarray, frame_id: str, time_ns: int, roi_px: Sequence[int] | None = None) -> bytes:
    """The JSON bytes of a full-frame message: `image` as lossless PNG, and where it lies (`roi_px`) if a crop."""
    return compressed_image_json(full_png(image), "png", frame_id, time_ns, roi_px)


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
