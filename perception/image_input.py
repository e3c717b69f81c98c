"""Validation of input images and regions of interest, shared by every measurement."""

from __future__ import annotations

import numpy as np

# (u0, v0, u1, v1): columns u0..u1-1 and rows v0..v1-1 of the full image, in px.
Roi = tuple[int, int, int, int]


def as_float_image(image: np.ndarray) -> np.ndarray:
    """The 2-D image as a C-contiguous float32 array (grey levels unchanged); ValueError otherwise."""
    arr = np.asarray(image)
    if arr.ndim != 2:
        raise ValueError(f"image must be 2-D (rows, columns), got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError("image is empty")
    if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise ValueError(f"image must be integer or float, got dtype {arr.dtype}")
    out = np.ascontiguousarray(arr, dtype=np.float32)
    if np.issubdtype(arr.dtype, np.floating) and not np.all(np.isfinite(out)):
        raise ValueError("image contains NaN or infinite values")
    return out


def check_roi(shape: tuple[int, ...], roi: Roi | None) -> Roi:
    """The ROI as integers, checked to be a non-empty window inside an image of ``shape``."""
    h, w = shape[0], shape[1]
    if roi is None:
        return (0, 0, w, h)
    if len(roi) != 4:
        raise ValueError(f"roi must be (u0, v0, u1, v1), got {roi!r}")
    u0, v0, u1, v1 = (int(round(float(x))) for x in roi)
    if not (0 <= u0 < u1 <= w and 0 <= v0 < v1 <= h):
        raise ValueError(f"roi {roi!r} is empty or outside the {w}x{h} image")
    return (u0, v0, u1, v1)


def crop(image: np.ndarray, roi: Roi | None) -> tuple[np.ndarray, tuple[int, int]]:
    """The ROI window of ``image`` and its top-left (u0, v0) offset in full-image px."""
    u0, v0, u1, v1 = check_roi(image.shape, roi)
    return np.ascontiguousarray(image[v0:v1, u0:u1]), (u0, v0)
