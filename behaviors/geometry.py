"""Conversions between the top-view image and the world (W1) frame, from calibration only."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from perception.calibration import CellCalibration


def image_centre_px(shape: tuple[int, int]) -> tuple[float, float]:
    """(u, v) of the pixel on C1's optic axis for an image of (rows, cols)."""
    rows, cols = shape
    return (cols - 1) / 2.0, (rows - 1) / 2.0


def top_px_to_world_mm(center_px: tuple[float, float], w1: Mapping[str, float], shape: tuple[int, int],
                       cal: CellCalibration) -> tuple[float, float]:
    """World x, y (mm) of a top-view pixel (u, v) seen with W1 at `w1` (x, y in mm)."""
    u0, v0 = image_centre_px(shape)
    mm_per_px = cal.c1_um_per_px / 1000.0
    return w1["x"] + (center_px[0] - u0) * mm_per_px, w1["y"] + (center_px[1] - v0) * mm_per_px


def world_to_top_px(xy_mm: tuple[float, float], w1: Mapping[str, float], shape: tuple[int, int],
                    cal: CellCalibration) -> tuple[float, float]:
    """Expected top-view pixel (u, v) of a world point (x, y mm) with W1 at `w1`."""
    u0, v0 = image_centre_px(shape)
    px_per_mm = 1000.0 / cal.c1_um_per_px
    return u0 + (xy_mm[0] - w1["x"]) * px_per_mm, v0 + (xy_mm[1] - w1["y"]) * px_per_mm


def ltmi_w1_target_mm(point_xy_mm: tuple[float, float], cal: CellCalibration) -> tuple[float, float]:
    """W1 x, y (mm) that puts the LTMI's laser spot on a world point (uses the calibrated offset)."""
    dx, dy = cal.ltmi_offset_mm
    return point_xy_mm[0] - dx, point_xy_mm[1] - dy


def roi_around(center_px: tuple[float, float], half_px: float, shape: tuple[int, int]) -> tuple[int, int, int, int]:
    """(u0, v0, u1, v1) window of half-size `half_px` around a pixel, clipped to the image."""
    rows, cols = shape
    u, v = center_px
    return (max(0, int(u - half_px)), max(0, int(v - half_px)),
            min(cols, int(u + half_px) + 1), min(rows, int(v + half_px) + 1))


def coaxial_offset_um(normal: tuple[float, float, float], height_um: float) -> np.ndarray:
    """Top-view (x, y) offset, um, of a point `height_um` up the tilted axis `normal` from its foot.

    A's inner circle is seen on its upper surface, B's hole on its floor: when A sits coaxially on a
    tilted B, the top view sees A's centre displaced by (gap + thickness) along the normal's tilt.
    """
    n = np.asarray(normal, dtype=float)
    return height_um * n[:2] / n[2]


def as_array(value: object) -> np.ndarray:
    return np.asarray(value, dtype=float)
