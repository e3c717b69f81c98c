"""Rotation matrix of a camera frame against the world (stage W1) frame, from three angles (eq 12).

The matrix is C_R_W1: it takes a vector's world (W1) components to its camera components (eq 9), so its
rows r1 and r2 are what the telecentric camera model reads an image point from, u = k (r1 . X + p_x),
v = k (r2 . X + p_y) (eq 11), and it is the matrix eqs (4)-(5) turn A's normal with, n_C = C_R_W1 n. The
cell fits the camera model and uses the same matrix in eqs (4)-(5), so the rotation it measures on the
scene is, by construction, the one it turns normals with.

Two readings of three angles (beta_x, beta_y, beta_z) exist in the paper (docs/rotation_convention.md):

- ``"eq12"``: R = Rz(beta_z) Ry(beta_y) Rx(beta_x), the r_ij of eq (12) as printed. The cell's camera
  model is parametrised this way and the calibration record's angles are written in it by default.
- ``"paper_printed"``: R = Rz(-beta_z) Ry(-beta_y) Rx(-beta_x) = (Rx(beta_x) Ry(beta_y) Rz(beta_z))^T, eq (12)
  at the negated angles. This is the reading under which the paper's published betas (section V.A) give its
  printed C2_R_W1 and C3_R_W1, every entry within the printed 4-decimal rounding (within 4.6e-5). Eq (12)
  at the same betas gives (to first order) their transpose, up to 0.040 off; eq (12)'s plain transpose
  is 3.6e-4 off on three entries, outside the rounding, so the printed digits also fix the angle order.

Both readings cover every rotation, so a fit to a scene finds the same matrix and the same residual in
either: the scene decides the rotation, the reading only labels it with three numbers.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal, get_args

import numpy as np

RotationReading = Literal["eq12", "paper_printed"]
"""How three angles (beta_x, beta_y, beta_z) in degrees map to a rotation: see the module docstring."""

ROTATION_READINGS: tuple[RotationReading, ...] = get_args(RotationReading)


def rotation_from_angles(beta_x_deg: float, beta_y_deg: float, beta_z_deg: float) -> np.ndarray:
    """The 3x3 rotation C_R_W1 of eq (12) for angles in degrees: ``Rz(beta_z) @ Ry(beta_y) @ Rx(beta_x)``.

    Row 1 and row 2 are the (r11, r12, r13) and (r21, r22, r23) of the telecentric camera model (eq 11):
    they map a world point (mm) to the image axes; row 3 completes the orthonormal matrix. This is the
    ``"eq12"`` reading; the paper's published betas give its printed matrices under ``"paper_printed"``
    (`rotation_for_reading`), not under this one.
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
    """The (beta_x, beta_y, beta_z) in degrees of a rotation matrix built as in eq (12) (``"eq12"``).

    Unique for |beta_y| < 90 deg, which covers every camera of the cell (the angles are small).
    """
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3):
        raise ValueError(f"rotation must be 3x3, got shape {R.shape}")
    beta_y = math.asin(max(-1.0, min(1.0, -float(R[2, 0]))))
    beta_x = math.atan2(float(R[2, 1]), float(R[2, 2]))
    beta_z = math.atan2(float(R[1, 0]), float(R[0, 0]))
    return math.degrees(beta_x), math.degrees(beta_y), math.degrees(beta_z)


def _check_reading(reading: str) -> None:
    if reading not in ROTATION_READINGS:
        raise ValueError(f"unknown rotation reading {reading!r}: expected one of {', '.join(ROTATION_READINGS)}")


def rotation_for_reading(beta_deg: Sequence[float], reading: RotationReading) -> np.ndarray:
    """The 3x3 rotation C_R_W1 of (beta_x, beta_y, beta_z) in degrees under `reading`.

    ``"eq12"``: Rz(beta_z) Ry(beta_y) Rx(beta_x); ``"paper_printed"``: the same at the negated angles, the
    reading that turns the paper's published betas into its printed matrices.
    """
    _check_reading(reading)
    bx, by, bz = (float(b) for b in beta_deg)
    if reading == "paper_printed":
        return rotation_from_angles(-bx, -by, -bz)
    return rotation_from_angles(bx, by, bz)


def angles_for_reading_deg(R: np.ndarray, reading: RotationReading) -> tuple[float, float, float]:
    """The (beta_x, beta_y, beta_z) in degrees that give the rotation `R` under `reading` (the inverse of
    `rotation_for_reading`, unique for |beta_y| < 90 deg)."""
    _check_reading(reading)
    bx, by, bz = angles_from_rotation_deg(R)
    if reading == "paper_printed":
        return -bx, -by, -bz
    return bx, by, bz
