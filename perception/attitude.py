"""A's attitude from three LTMI points, and the attitudes the front/side cameras see (eqs 1-7).

All lengths are in mm in the world (stage W1) frame, angles in degrees.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

# A cross product this small (mm^2) means the three points are (nearly) on a line: no plane.
_MIN_CROSS_MM2 = 1e-12


def _point(p: Sequence[float] | np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(p, dtype=float)
    if arr.shape != (3,):
        raise ValueError(f"{name} must be a 3-vector (x, y, z) in mm, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} has a non-finite coordinate: {arr}")
    return arr


def cross_normal(
    p1: Sequence[float] | np.ndarray, p2: Sequence[float] | np.ndarray, p3: Sequence[float] | np.ndarray
) -> np.ndarray:
    """The un-normalised plane normal of eq (3), ``P2P1 x P2P3``, in mm^2.

    Its sign follows the point order (reversing the order flips it); `normal_from_points` removes that.
    """
    a, b, c = _point(p1, "p1"), _point(p2, "p2"), _point(p3, "p3")
    return np.cross(a - b, c - b)


def normal_from_points(
    p1: Sequence[float] | np.ndarray, p2: Sequence[float] | np.ndarray, p3: Sequence[float] | np.ndarray
) -> np.ndarray:
    """The unit normal (dimensionless) of the plane through three points, oriented so that n_z > 0.

    Eq (3), n = P2P1 x P2P3, normalised. Raises ValueError when the points are (nearly) collinear or the
    plane is vertical (n_z = 0, no upward orientation).
    """
    n = cross_normal(p1, p2, p3)
    norm = float(np.linalg.norm(n))
    if norm < _MIN_CROSS_MM2:
        raise ValueError("the three points are (nearly) collinear: they define no plane")
    n = n / norm
    if n[2] == 0.0:
        raise ValueError("the plane through the three points is vertical (n_z = 0)")
    # The surface normal of a part lying in the cell points up; the point order must not matter.
    return n if n[2] > 0 else -n


def _rotation(R: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(R, dtype=float)
    if arr.shape != (3, 3):
        raise ValueError(f"{name} must be a 3x3 rotation matrix, got shape {arr.shape}")
    return arr


def view_attitudes_deg(
    n: Sequence[float] | np.ndarray, R_c2_w1: np.ndarray, R_c3_w1: np.ndarray
) -> tuple[float, float]:
    """The target attitudes (phi_x, phi_y) in degrees that the normal ``n`` shows in C2 and C3.

    Eqs (4)-(7): n_C2 = R_c2_w1 @ n, phi_x = -atan(n_xC2 / n_zC2) + 90 deg; n_C3 = R_c3_w1 @ n,
    phi_y = -atan(n_yC3 / n_zC3) + 90 deg. A level surface (n = z) gives (90, 90). The scale and sign
    of ``n`` do not matter (atan of a ratio).
    """
    vec = np.asarray(n, dtype=float)
    if vec.shape != (3,):
        raise ValueError(f"n must be a 3-vector, got shape {vec.shape}")
    n_c2 = _rotation(R_c2_w1, "R_c2_w1") @ vec
    n_c3 = _rotation(R_c3_w1, "R_c3_w1") @ vec
    if n_c2[2] == 0.0 or n_c3[2] == 0.0:
        raise ValueError("the normal is perpendicular to a camera's z axis: attitude undefined")
    phi_x = -math.degrees(math.atan(n_c2[0] / n_c2[2])) + 90.0
    phi_y = -math.degrees(math.atan(n_c3[1] / n_c3[2])) + 90.0
    return phi_x, phi_y


def guide_points_mm(
    center_xy_mm: Sequence[float],
    d_mm: float,
    *,
    rotation_deg: float = 0.0,
    offset_mm: Sequence[float] = (0.0, 0.0),
) -> np.ndarray:
    """The three guiding points (x, y) in mm around A's centre, as a (3, 2) array (eqs 1-2).

    Eq (1)-(2) with guiding coordinates (-d, 0), (0, d), (d, 0), rotated by ``rotation_deg``
    counter-clockwise about the centre (a retry probes nearby points, e.g. to step around a stain or a
    missed LTMI reading). ``center_xy_mm`` is A's centre in the world frame (x_W1-0 + u delta, ...) and
    ``offset_mm`` is added to every point: pass the LTMI offset (dx, dy) to get the W1 positions that put
    the laser spot on the points.
    """
    c = np.asarray(center_xy_mm, dtype=float)
    off = np.asarray(offset_mm, dtype=float)
    if c.shape != (2,) or off.shape != (2,):
        raise ValueError("center_xy_mm and offset_mm must be (x, y) pairs in mm")
    if not d_mm > 0.0:
        raise ValueError(f"d_mm must be positive, got {d_mm}")
    guides = np.array([[-d_mm, 0.0], [0.0, d_mm], [d_mm, 0.0]])
    t = math.radians(rotation_deg)
    rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    return c + off + guides @ rot.T


def tilt_between_deg(n1: Sequence[float] | np.ndarray, n2: Sequence[float] | np.ndarray) -> float:
    """The angle in degrees (0 to 90) between the planes with normals ``n1`` and ``n2``.

    Sign-insensitive (n and -n are the same plane) and computed with atan2(|n1 x n2|, |n1 . n2|), which
    stays accurate at the hundredth-of-a-degree tilts that matter here (acos would lose them).
    """
    a = np.asarray(n1, dtype=float)
    b = np.asarray(n2, dtype=float)
    if a.shape != (3,) or b.shape != (3,):
        raise ValueError("normals must be 3-vectors")
    if np.linalg.norm(a) == 0.0 or np.linalg.norm(b) == 0.0:
        raise ValueError("a normal of length zero has no direction")
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, b))), abs(float(np.dot(a, b)))))
