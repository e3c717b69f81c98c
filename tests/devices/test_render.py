import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from devices.sim.render import NoiseBank, _ring_alpha, finish, paint_half_plane, paint_ring, ramp_width_px


def reference_ring(shape, uc, vc, r_out, r_in, sigma, level, base):
    """The same coverage evaluated everywhere (no band shortcuts)."""
    rows, cols = shape
    img = np.full(shape, base, np.float32)
    du = np.arange(cols, dtype=np.float32) - np.float32(uc)
    dv = np.arange(rows, dtype=np.float32) - np.float32(vc)
    alpha = _ring_alpha(du, dv, r_out, r_in, 1.0 / ramp_width_px(sigma))
    return img + alpha * (np.float32(level) - img)


@settings(max_examples=25, deadline=None)
@given(
    uc=st.floats(-100, 400), vc=st.floats(-100, 300),
    r_out=st.floats(5, 300), hole=st.floats(0.05, 0.8) | st.none(), sigma=st.floats(0.3, 25),
)
def test_band_painter_equals_the_full_evaluation(uc, vc, r_out, hole, sigma) -> None:
    shape = (240, 320)
    r_in = None if hole is None else hole * r_out
    img = np.full(shape, 30, np.float32)
    paint_ring(img, uc, vc, r_out, r_in, sigma, 200.0)
    ref = reference_ring(shape, uc, vc, r_out, r_in, sigma, 200.0, 30.0)
    assert np.abs(img - ref).max() < 1e-3


@pytest.mark.parametrize("sigma", [0.3, 0.5, 1.0, 3.0])
def test_edge_matches_a_gaussian_blur_over_square_pixels(sigma: float) -> None:
    n, ss = 200, 8
    yb, xb = np.mgrid[: n * ss, : n * ss]
    centre, radius = (100.3, 99.6), 70.0
    inside = ((xb + 0.5) / ss - 0.5 - centre[0]) ** 2 + ((yb + 0.5) / ss - 0.5 - centre[1]) ** 2 < radius**2
    blurred = cv2.GaussianBlur(inside.astype(np.float32), (0, 0), sigma * ss)
    expected = blurred.reshape(n, ss, n, ss).mean(axis=(1, 3))
    img = np.zeros((n, n), np.float32)
    paint_ring(img, *centre, radius, None, sigma, 1.0)
    assert np.abs(img - expected).max() < 0.045


def test_half_plane_edge_angle() -> None:
    img = np.full((200, 400), 200.0, np.float32)
    paint_half_plane(img, 200.0, 100.0, math.radians(3.0), 1.0, 40.0)
    # Row of the 120-level crossing per column, by linear interpolation.
    cols = np.arange(400)
    rows = [np.interp(-120.0, -img[:, c], np.arange(200)) for c in cols]
    slope = np.polyfit(cols, rows, 1)[0]
    assert math.degrees(math.atan(slope)) == pytest.approx(3.0, abs=0.01)
    assert rows[200] == pytest.approx(100.0, abs=0.05)


def test_noise_bank_and_finish() -> None:
    rng = np.random.default_rng(3)
    bank = NoiseBank(rng, (100, 120))
    noise = bank.sample(rng, 5.0)
    assert noise.shape == (100, 120)
    assert noise.std() == pytest.approx(5.0, rel=0.1)
    img = np.full((100, 120), 100.0, np.float32)
    out = finish(img, np.ones((100, 120), np.float32), noise)
    assert out.dtype == np.uint8
    assert abs(float(out.mean()) - 100.0) < 1.0
    saturated = finish(np.full((100, 120), 300.0, np.float32), np.ones((100, 120), np.float32), noise)
    assert saturated.min() == 255
