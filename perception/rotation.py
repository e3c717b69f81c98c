"""Rotation matrix of a camera frame against the world (stage W1) frame, from three angles (eq 12)."""

from __future__ import annotations

import math

import numpy as np


def rotation_from_angles(beta_x_deg: float, beta_y_deg: float, beta_z_deg: float) -> np.ndarray:
    """The 3x3 rotation of eq (12) for angles in degrees: ``Rz(beta_z) @ Ry(beta_y) @ Rx(beta_x)``.

    Row 1 and row 2 are the (r11, r12, r13) and (r21, r22, r23) of the telecentric camera model (eq 11);
    row 3 completes the orthonormal matrix.
    """
    bx, by, bz = (math.radians(b) for b in (beta_x_deg, beta_y_deg, beta_z_deg))
    cx, sx = math.cos(bx), math.sin(bx)
    cy, sy = math.cos(by), math.sin(by)
    cz, sz = math.cos(bz), math.sin(bz)
    return np.array(
        [
            [cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx],
            [sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx],
            [-sy, cy * sx, cy * cx],
        ]
    )


def angles_from_rotation_deg(R: np.ndarray) -> tuple[float, float, float]:
    """The (beta_x, beta_y, beta_z) in degrees of a rotation matrix built as in eq (12).

    Unique for |beta_y| < 90 deg, which covers every camera of the cell (the angles are small).
    """
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3):
        raise ValueError(f"rotation must be 3x3, got shape {R.shape}")
    beta_y = math.asin(max(-1.0, min(1.0, -float(R[2, 0]))))
    beta_x = math.atan2(float(R[2, 1]), float(R[2, 2]))
    beta_z = math.atan2(float(R[1, 0]), float(R[0, 0]))
    return math.degrees(beta_x), math.degrees(beta_y), math.degrees(beta_z)
