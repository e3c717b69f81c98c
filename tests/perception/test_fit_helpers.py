"""Circle fits and peak interpolation: the building blocks of the measurements."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perception.circle_fit import (
    circle_residuals,
    circles_through_triples,
    fit_circle_algebraic,
    fit_circle_geometric,
)
from perception.subpixel import gaussian_offset, parabolic_offset


def _circle_points(cu: float, cv: float, r: float, n: int, arc_rad: float = 2 * math.pi) -> np.ndarray:
    t = np.linspace(0.0, arc_rad, n, endpoint=False)
    return np.column_stack([cu + r * np.cos(t), cv + r * np.sin(t)])


@settings(max_examples=40)
@given(st.floats(-500, 500), st.floats(-500, 500), st.floats(5, 600))
def test_fits_recover_an_exact_circle(cu: float, cv: float, r: float) -> None:
    pts = _circle_points(cu, cv, r, 50)
    np.testing.assert_allclose(fit_circle_algebraic(pts), (cu, cv, r), atol=1e-6 * max(1.0, r))
    start = (cu + 3.0, cv - 2.0, r * 1.05)
    np.testing.assert_allclose(fit_circle_geometric(pts, start), (cu, cv, r), atol=1e-6 * max(1.0, r))
    assert np.abs(circle_residuals(pts, (cu, cv, r))).max() < 1e-6 * max(1.0, r)


def test_geometric_fit_on_a_noisy_quarter_arc() -> None:
    rng = np.random.default_rng(1)
    noisy = _circle_points(10.0, -4.0, 140.0, 200, arc_rad=math.pi / 2) + rng.normal(0.0, 0.2, (200, 2))
    algebraic = fit_circle_algebraic(noisy)
    geometric = fit_circle_geometric(noisy, algebraic)
    assert abs(geometric[2] - 140.0) < 1.0
    assert math.dist(geometric[:2], (10.0, -4.0)) < 1.5


def test_circles_through_triples() -> None:
    p1, p2, p3 = np.array([[1.0, 0.0]]), np.array([[0.0, 1.0]]), np.array([[-1.0, 0.0]])
    np.testing.assert_allclose(circles_through_triples(p1, p2, p3), [[0.0, 0.0, 1.0]], atol=1e-12)
    collinear = circles_through_triples(np.array([[0.0, 0.0]]), np.array([[1.0, 1.0]]), np.array([[2.0, 2.0]]))
    assert np.isnan(collinear).all()


def test_degenerate_points_raise() -> None:
    with pytest.raises(ValueError, match="degenerate"):
        fit_circle_geometric(np.zeros((5, 2)), (1.0, 1.0, 1.0))


@given(st.floats(-0.5, 0.5), st.floats(0.6, 4.0))
def test_gaussian_offset_is_exact_for_gaussian_peaks(offset: float, sigma: float) -> None:
    y = np.exp(-0.5 * ((np.array([-1.0, 0.0, 1.0]) - offset) / sigma) ** 2)
    assert float(gaussian_offset(*y)) == pytest.approx(offset, abs=1e-9)


@given(st.floats(-0.5, 0.5))
def test_parabolic_offset_is_exact_for_parabolas(offset: float) -> None:
    y = 5.0 - (np.array([-1.0, 0.0, 1.0]) - offset) ** 2
    assert float(parabolic_offset(*y)) == pytest.approx(offset, abs=1e-12)


def test_offsets_stay_in_range_and_handle_flat_and_negative_samples() -> None:
    assert float(parabolic_offset(1.0, 1.0, 1.0)) == 0.0
    assert -0.5 <= float(parabolic_offset(0.0, 1.0, 10.0)) <= 0.5
    # A non-positive sample: the log fit is impossible, the plain parabola is used.
    assert float(gaussian_offset(-1.0, 2.0, 1.0)) == pytest.approx(float(parabolic_offset(-1.0, 2.0, 1.0)))
