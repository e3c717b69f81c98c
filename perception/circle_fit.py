"""Circle fits to 2-D points in px: algebraic, geometric, RANSAC and iterative trimming."""

from __future__ import annotations

import numpy as np


def fit_circle_algebraic(points_px: np.ndarray) -> tuple[float, float, float]:
    """Kasa least-squares circle (cu, cv, radius) in px through (n, 2) points; n >= 3.

    Solves u^2 + v^2 + D u + E v + F = 0 linearly: fast and good enough as a start for a full circle;
    `fit_circle_geometric` removes its small bias.
    """
    P = np.asarray(points_px, dtype=float)
    mean = P.mean(axis=0)
    Q = P - mean  # centring keeps the normal equations well conditioned at radius ~ 400 px
    A = np.column_stack([Q, np.ones(len(Q))])
    b = -(Q**2).sum(axis=1)
    (D, E, F), *_ = np.linalg.lstsq(A, b, rcond=None)
    cu, cv = -D / 2.0, -E / 2.0
    r2 = cu * cu + cv * cv - F
    if r2 <= 0.0:
        raise ValueError("degenerate point set: no circle")
    return float(cu + mean[0]), float(cv + mean[1]), float(np.sqrt(r2))


def fit_circle_geometric(
    points_px: np.ndarray, start: tuple[float, float, float], iterations: int = 10
) -> tuple[float, float, float]:
    """Circle (cu, cv, radius) in px minimising the sum of squared point-to-circle distances.

    Gauss-Newton from ``start``; the geometric distance is the statistically right error for edge
    points whose noise is radial, and unlike the algebraic fit it has no bias toward smaller circles.
    Solved through the 3x3 normal equations: the fit runs a few dozen times per measurement.
    """
    P = np.asarray(points_px, dtype=float)
    x = np.array(start, dtype=float)
    for _ in range(iterations):
        du, dv = P[:, 0] - x[0], P[:, 1] - x[1]
        rho = np.hypot(du, dv)
        rho[rho == 0.0] = 1e-12
        res = rho - x[2]
        cu, cv = du / rho, dv / rho
        # J = [-cu, -cv, -1]; normal equations J^T J step = -J^T res.
        JtJ = np.array(
            [
                [cu @ cu, cu @ cv, cu.sum()],
                [cu @ cv, cv @ cv, cv.sum()],
                [cu.sum(), cv.sum(), float(len(P))],
            ]
        )
        Jtr = np.array([cu @ res, cv @ res, res.sum()])
        try:
            step = np.linalg.solve(JtJ, Jtr)
        except np.linalg.LinAlgError as exc:
            raise ValueError("degenerate point set: no circle") from exc
        x += step
        if float(np.abs(step).max()) < 1e-7:
            break
    return float(x[0]), float(x[1]), float(x[2])


def circle_residuals(points_px: np.ndarray, circle: tuple[float, float, float]) -> np.ndarray:
    """Signed radial distance (px) of each point from the circle, positive outside."""
    P = np.asarray(points_px, dtype=float)
    return np.hypot(P[:, 0] - circle[0], P[:, 1] - circle[1]) - circle[2]


def circles_through_triples(p1: np.ndarray, p2: np.ndarray, p3: np.ndarray) -> np.ndarray:
    """Circumscribed circles (k, 3) = (cu, cv, r) of k point triples given as three (k, 2) arrays.

    Collinear triples give NaN rows.
    """
    ax, ay = p1[:, 0], p1[:, 1]
    bx, by = p2[:, 0], p2[:, 1]
    cx, cy = p3[:, 0], p3[:, 1]
    d = 2.0 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    a2, b2, c2 = ax * ax + ay * ay, bx * bx + by * by, cx * cx + cy * cy
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / d
        uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / d
    r = np.hypot(ax - ux, ay - uy)
    out = np.column_stack([ux, uy, r])
    out[np.abs(d) < 1e-9] = np.nan
    return out
