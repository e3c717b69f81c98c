"""Edge angle measurement on synthetic front/side silhouettes with known truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception.edges import measure_edge_angle
from perception.errors import PerceptionError
from tests.perception.synth import SideScene, random_side_scene, render_side, use_edge_model


@pytest.fixture(params=["gaussian", "smoothstep"])
def edge_model(request: pytest.FixtureRequest) -> object:
    use_edge_model(request.param)
    yield request.param
    use_edge_model("gaussian")


@pytest.mark.usefixtures("edge_model")
def test_angle_error_below_0_002_deg() -> None:
    rng = np.random.default_rng(21)
    errors = []
    for _ in range(8):
        scene = random_side_scene(rng)
        fit = measure_edge_angle(render_side(scene, rng))
        errors.append(abs(fit.angle_deg - scene.angle_deg))
        assert fit.offset_px == pytest.approx(scene.v_at_center_px, abs=0.03)
        assert fit.rms_px < 0.3
        assert fit.n_points > 1200
    assert max(errors) < 0.002, errors


def test_sign_convention_positive_toward_plus_v() -> None:
    rng = np.random.default_rng(22)
    image = render_side(SideScene(angle_deg=2.0, v_at_center_px=500.0), rng)
    fit = measure_edge_angle(image)
    assert fit.angle_deg == pytest.approx(2.0, abs=0.002)
    # Right-hand columns see the edge lower in the image (larger v).
    left = image[:, 100].astype(float)
    right = image[:, 1180].astype(float)
    assert np.argmax(np.diff(-left)) < np.argmax(np.diff(-right))


def test_roi_and_full_image_coordinates() -> None:
    rng = np.random.default_rng(23)
    scene = SideScene(angle_deg=-1.3, v_at_center_px=530.25)
    image = render_side(scene, rng)
    fit = measure_edge_angle(image, roi=(200, 300, 1000, 800))
    assert fit.angle_deg == pytest.approx(-1.3, abs=0.004)
    assert fit.offset_px == pytest.approx(530.25, abs=0.05)  # still at the full image's centre column


def test_dark_object_above_the_edge_is_rejected() -> None:
    # A dark object (the sucker, a particle) hiding B's edge on 140 columns.
    rng = np.random.default_rng(24)
    scene = SideScene(angle_deg=0.7, v_at_center_px=600.0, extra_dark_rects=((500, 300, 640, 620),))
    fit = measure_edge_angle(render_side(scene, rng))
    assert fit.angle_deg == pytest.approx(0.7, abs=0.003)
    assert fit.n_points < 1280 - 100


def test_body_narrower_than_frame() -> None:
    rng = np.random.default_rng(25)
    scene = SideScene(angle_deg=-2.5, v_at_center_px=480.0, body_u_range=(150.0, 1100.0))
    fit = measure_edge_angle(render_side(scene, rng))
    assert fit.angle_deg == pytest.approx(-2.5, abs=0.003)


def test_light_level_change_does_not_move_the_edge() -> None:
    rng = np.random.default_rng(26)
    fits = [
        measure_edge_angle(render_side(SideScene(1.1, 512.3, light_gain=g, illumination=(0.05, -0.05)), rng))
        for g in (0.9, 1.1)
    ]
    assert math.isclose(fits[0].angle_deg, fits[1].angle_deg, abs_tol=0.002)


def test_no_edge_raises() -> None:
    rng = np.random.default_rng(27)
    flat = np.clip(200 + 5 * rng.standard_normal((1024, 1280)), 0, 255).astype(np.uint8)
    with pytest.raises(PerceptionError) as info:
        measure_edge_angle(flat)
    assert info.value.reason in {"no_edge", "too_few_inliers"}


def test_steep_edge_is_not_taken() -> None:
    rng = np.random.default_rng(28)
    image = render_side(SideScene(angle_deg=25.0, v_at_center_px=512.0), rng)
    with pytest.raises(PerceptionError):
        measure_edge_angle(image)


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="polarity"):
        measure_edge_angle(np.zeros((64, 64)), polarity="up")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="max_angle_deg"):
        measure_edge_angle(np.zeros((64, 64)), max_angle_deg=60.0)
