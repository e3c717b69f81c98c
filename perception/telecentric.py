"""Telecentric (orthographic) camera model of eq (11) and its Levenberg-Marquardt calibration (eqs 13-19).

World points in mm (stage W1 frame), image points in px, angles in degrees at the interface (radians
inside the solver), translations in mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from perception.rotation import angles_from_rotation_deg, rotation_from_angles


@dataclass(frozen=True)
class TelecentricCalibration:
    """Result of `calibrate_telecentric`.

    beta_deg: (beta_x, beta_y, beta_z) of eq (12), degrees. p_mm: (p_x, p_y), mm. rms_px: RMS image
    residual over all 2m equations, px. iterations: accepted Levenberg-Marquardt steps.
    """

    beta_deg: tuple[float, float, float]
    p_mm: tuple[float, float]
    rms_px: float
    iterations: int

    @property
    def R(self) -> np.ndarray:  # noqa: N802 (the paper's matrix name)
        """The calibrated camera-from-world rotation (3x3) of eq (12)."""
        return rotation_from_angles(*self.beta_deg)


def project_telecentric(
    world_mm: np.ndarray,
    beta_deg: tuple[float, float, float],
    p_mm: tuple[float, float],
    k_px_per_mm: float,
) -> np.ndarray:
    """The image points (m, 2) in px of world points (m, 3) in mm under eq (11)."""
    X = np.asarray(world_mm, dtype=float).reshape(-1, 3)
    R = rotation_from_angles(*beta_deg)
    return k_px_per_mm * (X @ R[:2].T + np.asarray(p_mm, dtype=float))


def _rotation_and_derivatives(b: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """R = Rz Ry Rx for angles b (rad) and its partial derivatives dR/db_x, dR/db_y, dR/db_z."""
    cx, sx = math.cos(b[0]), math.sin(b[0])
    cy, sy = math.cos(b[1]), math.sin(b[1])
    cz, sz = math.cos(b[2]), math.sin(b[2])
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    dRx = np.array([[0, 0, 0], [0, -sx, -cx], [0, cx, -sx]])
    dRy = np.array([[-sy, 0, cy], [0, 0, 0], [-cy, 0, -sy]])
    dRz = np.array([[-sz, -cz, 0], [cz, -sz, 0], [0, 0, 0]])
    return Rz @ Ry @ Rx, [Rz @ Ry @ dRx, Rz @ dRy @ Rx, dRz @ Ry @ Rx]


def _residuals_and_jacobian(x: np.ndarray, X: np.ndarray, uv: np.ndarray, k: float) -> tuple[np.ndarray, np.ndarray]:
    """f (2m,) of eq (13), ordered u_1..u_m, v_1..v_m, and its Jacobian Df (2m, 5)."""
    R, dR = _rotation_and_derivatives(x[:3])
    model = k * (X @ R[:2].T + x[3:5])
    f = (uv - model).T.reshape(-1)
    m = X.shape[0]
    J = np.zeros((2 * m, 5))
    for j in range(3):
        J[:, j] = -k * (X @ dR[j][:2].T).T.reshape(-1)
    J[:m, 3] = -k
    J[m:, 4] = -k
    return f, J


def _initial_guess(X: np.ndarray, uv: np.ndarray, k: float) -> np.ndarray:
    """A starting point for the iteration: a linear affine fit when the points span 3-D, else R = I.

    The affine fit u/k = r1 . X + p_x is exact for noise-free data; orthonormalising its two rows
    gives angles close to the answer, so the damped iteration converges in a few steps even for
    large rotations. Coplanar points leave r13/r23 unobservable, so start from the identity then.
    """
    A = np.hstack([X, np.ones((X.shape[0], 1))])
    if X.shape[0] >= 4 and np.linalg.matrix_rank(A) == 4:
        coef, *_ = np.linalg.lstsq(A, uv / k, rcond=None)
        rows = coef[:3].T  # (2, 3): estimated r1, r2
        M = np.vstack([rows, np.cross(rows[0], rows[1])])
        U, _, Vt = np.linalg.svd(M)
        R = U @ Vt
        if np.linalg.det(R) > 0:
            beta = np.radians(angles_from_rotation_deg(R))
            p = (uv / k - X @ R[:2].T).mean(axis=0)
            return np.r_[beta, p]
    p = (uv / k - X[:, :2]).mean(axis=0)
    return np.r_[0.0, 0.0, 0.0, p]


def calibrate_telecentric(
    world_mm: np.ndarray,
    image_px: np.ndarray,
    k_px_per_mm: float,
    *,
    max_iterations: int = 200,
    step_tolerance: float = 1e-13,
) -> TelecentricCalibration:
    """Fit (beta_x, beta_y, beta_z) in degrees and (p_x, p_y) in mm of eq (11) to point pairs.

    ``world_mm`` (m, 3) world points in mm, ``image_px`` (m, 2) their image points in px, ``k_px_per_mm``
    the known magnification (px per mm). Solves eqs (13)-(19) by damped least squares: x <- x - (Df^T Df
    + mu D)^-1 Df^T f, with D = diag(Df^T Df) (Marquardt's scaling, so angles in rad and offsets in mm are
    damped alike), mu shrunk after a step that lowers the cost and grown after one that does not. Stops
    when the 2-norm of the step falls below ``step_tolerance`` (the paper's criterion).
    """
    X = np.asarray(world_mm, dtype=float)
    uv = np.asarray(image_px, dtype=float)
    if X.ndim != 2 or X.shape[1] != 3:
        raise ValueError(f"world_mm must have shape (m, 3), got {X.shape}")
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"image_px must have shape (m, 2), got {uv.shape}")
    if X.shape[0] != uv.shape[0]:
        raise ValueError(f"world_mm has {X.shape[0]} points but image_px has {uv.shape[0]}")
    if X.shape[0] < 3:
        raise ValueError(f"need at least 3 point pairs (2m > 5 equations), got {X.shape[0]}")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(uv))):
        raise ValueError("world_mm and image_px must be finite")
    if not k_px_per_mm > 0.0:
        raise ValueError(f"k_px_per_mm must be positive, got {k_px_per_mm}")
    k = float(k_px_per_mm)

    # Centre the world points: p is then solved against a well-conditioned origin and mapped back,
    # which keeps the angle and offset columns of Df nearly orthogonal (world x, y are tens of mm).
    X0 = X.mean(axis=0)
    Xc = X - X0
    x = _initial_guess(Xc, uv, k)
    f, J = _residuals_and_jacobian(x, Xc, uv, k)
    cost = float(f @ f)
    mu = 1e-3
    iterations = 0
    for _ in range(max_iterations):
        G = J.T @ J
        g = J.T @ f
        D = np.diag(np.maximum(np.diag(G), 1e-12))
        try:
            step = np.linalg.solve(G + mu * D, g)
        except np.linalg.LinAlgError:
            mu *= 10.0
            continue
        x_new = x - step
        f_new, J_new = _residuals_and_jacobian(x_new, Xc, uv, k)
        cost_new = float(f_new @ f_new)
        if cost_new <= cost:
            x, f, J, cost = x_new, f_new, J_new, cost_new
            iterations += 1
            mu = max(mu / 3.0, 1e-12)
            if float(np.linalg.norm(step)) < step_tolerance:
                break
        else:
            mu *= 4.0
            if mu > 1e12:
                break  # no descent direction left: at the minimum to machine precision
    R = rotation_from_angles(*np.degrees(x[:3]))
    # Undo the centring: k (R X + p) = k (R (X - X0) + p_c)  =>  p = p_c - R X0.
    p = x[3:5] - R[:2] @ X0
    beta = tuple(float(b) for b in np.degrees(x[:3]))
    rms = math.sqrt(cost / (2 * X.shape[0]))
    return TelecentricCalibration(
        beta_deg=(beta[0], beta[1], beta[2]),
        p_mm=(float(p[0]), float(p[1])),
        rms_px=rms,
        iterations=iterations,
    )
