"""Attitude from three points (eqs 1-7): the paper's worked example and geometric properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from perception.attitude import (
    cross_normal,
    guide_points_mm,
    normal_from_points,
    tilt_between_deg,
    view_attitudes_deg,
)
from perception.rotation import rotation_from_angles

# Section V.A of the paper.
P1 = np.array([59.432, -45.517, -30.458])
P2 = np.array([57.307, -43.392, -30.461])
P3 = np.array([55.182, -45.517, -30.318])
EYE = np.eye(3)


def _attitudes(p1: np.ndarray, p2: np.ndarray, p3: np.ndarray) -> np.ndarray:
    return np.array(view_attitudes_deg(normal_from_points(p1, p2, p3), EYE, EYE))


def test_worked_example_height_error_moves_attitude_about_0_013_deg() -> None:
    base = _attitudes(P1, P2, P3)
    for index in (0, 2):  # z of P1 or P3, measured by the LTMI
        pts = [P1.copy(), P2.copy(), P3.copy()]
        pts[index][2] += 0.001
        change = np.abs(_attitudes(*pts) - base)
        assert change.max() == pytest.approx(0.013, abs=0.001)


def test_worked_example_x_error_moves_attitude_at_most_0_001_deg() -> None:
    base = _attitudes(P1, P2, P3)
    for index in range(3):
        pts = [P1.copy(), P2.copy(), P3.copy()]
        pts[index][0] += 0.001
        assert np.abs(_attitudes(*pts) - base).max() <= 0.001


def test_level_surface_gives_ninety_degrees() -> None:
    n = normal_from_points((1, 0, 5), (0, 1, 5), (-1, 0, 5))
    np.testing.assert_allclose(n, [0, 0, 1])
    assert view_attitudes_deg(n, EYE, EYE) == pytest.approx((90.0, 90.0))


def test_attitude_sign_follows_tilt_direction() -> None:
    # Surface rising toward +x: normal leans to -x, so phi_x = -atan(n_x / n_z) + 90 > 90.
    slope = math.tan(math.radians(1.0))
    n = normal_from_points((-1, 0, -slope), (0, 1, 0), (1, 0, slope))
    phi_x, phi_y = view_attitudes_deg(n, EYE, EYE)
    assert phi_x == pytest.approx(91.0, abs=1e-9)
    assert phi_y == pytest.approx(90.0, abs=1e-9)


def test_collinear_points_raise() -> None:
    with pytest.raises(ValueError, match="collinear"):
        normal_from_points((0, 0, 0), (1, 1, 1), (2, 2, 2))


def test_bad_shapes_raise() -> None:
    with pytest.raises(ValueError, match="p2"):
        normal_from_points((0, 0, 0), (1, 1), (2, 2, 2))
    with pytest.raises(ValueError, match="R_c3_w1"):
        view_attitudes_deg((0, 0, 1), EYE, np.eye(2))


def test_guide_points_are_eq_1_2_pattern() -> None:
    pts = guide_points_mm((10.0, 20.0), 1.0)
    np.testing.assert_allclose(pts, [[9.0, 20.0], [10.0, 21.0], [11.0, 20.0]])
    shifted = guide_points_mm((10.0, 20.0), 1.0, offset_mm=(-12.0, 3.0))
    np.testing.assert_allclose(shifted - pts, [[-12.0, 3.0]] * 3)
    turned = guide_points_mm((0.0, 0.0), 1.0, rotation_deg=90.0)
    np.testing.assert_allclose(turned, [[0.0, -1.0], [-1.0, 0.0], [0.0, 1.0]], atol=1e-12)
    with pytest.raises(ValueError, match="d_mm"):
        guide_points_mm((0.0, 0.0), 0.0)


def test_tilt_between() -> None:
    a = np.array([0.0, 0.0, 1.0])
    b = rotation_from_angles(0.3, 0.0, 0.0) @ a
    assert tilt_between_deg(a, b) == pytest.approx(0.3, abs=1e-12)
    assert tilt_between_deg(a, -b) == pytest.approx(0.3, abs=1e-12)
    assert tilt_between_deg(a, a) == 0.0


coord = st.floats(-50.0, 50.0, allow_nan=False)
angle = st.floats(-30.0, 30.0, allow_nan=False)


def _spread_points(c: tuple[float, float, float], t1: float, t2: float) -> tuple[np.ndarray, ...]:
    # Three points of a ring of radius 1 mm, well spread: never collinear.
    centre = np.asarray(c)
    r = rotation_from_angles(t1, t2, 0.0)
    local = [np.array([-1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])]
    return tuple(centre + r @ p for p in local)


@given(st.tuples(coord, coord, coord), angle, angle, angle, angle, angle)
def test_rotating_points_rotates_normal(
    c: tuple[float, float, float], t1: float, t2: float, bx: float, by: float, bz: float
) -> None:
    p1, p2, p3 = _spread_points(c, t1, t2)
    R = rotation_from_angles(bx, by, bz)
    n = normal_from_points(p1, p2, p3)
    n_rot = normal_from_points(R @ p1, R @ p2, R @ p3)
    # Up to the n_z > 0 orientation, which the rotation may flip only for tilts beyond 90 deg.
    np.testing.assert_allclose(abs(float(np.dot(n_rot, R @ n))), 1.0, atol=1e-9)


@given(st.tuples(coord, coord, coord), angle, angle)
def test_order_reversal_flips_raw_normal_not_unit_normal(c: tuple[float, float, float], t1: float, t2: float) -> None:
    p1, p2, p3 = _spread_points(c, t1, t2)
    np.testing.assert_allclose(cross_normal(p3, p2, p1), -cross_normal(p1, p2, p3), atol=1e-9)
    np.testing.assert_allclose(normal_from_points(p3, p2, p1), normal_from_points(p1, p2, p3), atol=1e-12)


@given(st.tuples(coord, coord, coord), angle, angle)
def test_normal_is_unit_upward_and_perpendicular(c: tuple[float, float, float], t1: float, t2: float) -> None:
    p1, p2, p3 = _spread_points(c, t1, t2)
    n = normal_from_points(p1, p2, p3)
    assert np.linalg.norm(n) == pytest.approx(1.0)
    assert n[2] > 0
    assert abs(float(np.dot(n, p1 - p2))) < 1e-9
    assert abs(float(np.dot(n, p3 - p2))) < 1e-9


@given(angle)
def test_single_axis_tilt_shows_fully_in_one_view(t1: float) -> None:
    # A plane tilted about y alone shows its full tilt as phi_x in C2 (identity rotations).
    n = rotation_from_angles(0.0, t1, 0.0) @ np.array([0.0, 0.0, 1.0])
    phi_x, phi_y = view_attitudes_deg(n, EYE, EYE)
    assert abs(phi_x - 90.0) == pytest.approx(abs(t1), abs=1e-9)
    assert phi_y == pytest.approx(90.0, abs=1e-9)
    assert tilt_between_deg(n, [0, 0, 1]) == pytest.approx(abs(t1), abs=1e-9)
