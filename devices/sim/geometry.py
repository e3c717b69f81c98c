"""Rigid-body geometry of the parts: rotations, poses and the flat annular surfaces of A and B.

World frame = W1's frame, mm, z up. A part's local frame has its origin at the centre of its reference
surface (A: lower surface; B: counterbore floor) and its z axis along the part's normal.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


def rot_x(angle_deg: float) -> np.ndarray:
    """Rotation matrix (3, 3) about world x by `angle_deg`."""
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_deg: float) -> np.ndarray:
    """Rotation matrix (3, 3) about world y by `angle_deg`."""
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_deg: float) -> np.ndarray:
    """Rotation matrix (3, 3) about world z by `angle_deg`."""
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_xyz(angles_deg: Sequence[float]) -> np.ndarray:
    """Rz(az) @ Ry(ay) @ Rx(ax) for angles (ax, ay, az) in deg: a small fixed misalignment."""
    ax, ay, az = angles_deg
    return rot_z(az) @ rot_y(ay) @ rot_x(ax)


def rot_axis(axis: np.ndarray, angle_deg: float) -> np.ndarray:
    """Rotation matrix (3, 3) by `angle_deg` about the unit vector `axis` (Rodrigues)."""
    k = np.asarray(axis, dtype=float)
    k = k / np.linalg.norm(k)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    a = math.radians(angle_deg)
    return np.eye(3) + math.sin(a) * K + (1.0 - math.cos(a)) * (K @ K)


def unit(v: Sequence[float] | np.ndarray) -> np.ndarray:
    """`v` scaled to length 1."""
    a = np.asarray(v, dtype=float)
    return a / np.linalg.norm(a)


def angle_between_deg(n1: np.ndarray, n2: np.ndarray) -> float:
    """Angle (deg) between two directions, robust for tiny angles (atan2 of |cross| and dot)."""
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(n1, n2))), float(np.dot(n1, n2))))


@dataclass(frozen=True)
class Pose:
    """A rigid pose: local point l maps to world `origin_mm + rotation @ l` (mm)."""

    origin_mm: np.ndarray  # (3,)
    rotation: np.ndarray  # (3, 3)

    @property
    def normal(self) -> np.ndarray:
        """The local z axis in the world (unit)."""
        return self.rotation[:, 2]

    def to_world(self, local_mm: np.ndarray) -> np.ndarray:
        """World coordinates (..., 3) of local points (..., 3), mm."""
        return np.asarray(local_mm) @ self.rotation.T + self.origin_mm

    def to_local(self, world_mm: np.ndarray) -> np.ndarray:
        """Local coordinates (..., 3) of world points (..., 3), mm."""
        return (np.asarray(world_mm) - self.origin_mm) @ self.rotation

    def compose(self, inner: Pose) -> Pose:
        """The pose of a frame given `inner` relative to this one."""
        return Pose(self.to_world(inner.origin_mm), self.rotation @ inner.rotation)

    def relative(self, other: Pose) -> Pose:
        """`other` expressed in this pose's frame."""
        return Pose(self.to_local(other.origin_mm), self.rotation.T @ other.rotation)


@dataclass(frozen=True)
class Annulus:
    """A flat annular surface at local height `height_mm` of a part: r_in <= r <= r_out (mm)."""

    name: str
    height_mm: float
    r_in_mm: float
    r_out_mm: float


def vertical_hit(pose: Pose, surface: Annulus, x_mm: float, y_mm: float) -> tuple[float, np.ndarray] | None:
    """Where a vertical line at (x, y) meets `surface` of a part at `pose`: (world z, local point), or None.

    The surface is the plane local z = height, bounded by its annulus in the part's own frame (exact for
    tilted parts, not the projected circle).
    """
    n = pose.normal
    if abs(n[2]) < 1e-9:
        return None
    centre = pose.origin_mm + surface.height_mm * n
    z = centre[2] - (n[0] * (x_mm - centre[0]) + n[1] * (y_mm - centre[1])) / n[2]
    local = pose.to_local(np.array([x_mm, y_mm, z]))
    r = math.hypot(local[0], local[1])
    if surface.r_in_mm <= r <= surface.r_out_mm:
        return z, local
    return None


def circle_points(radius_mm: float, count: int) -> np.ndarray:
    """`count` points (count, 3) on a local circle of `radius_mm` at local z = 0."""
    t = np.linspace(0.0, 2.0 * np.pi, count, endpoint=False)
    return np.stack([radius_mm * np.cos(t), radius_mm * np.sin(t), np.zeros_like(t)], axis=1)
