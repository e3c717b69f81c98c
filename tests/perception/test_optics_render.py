"""The physically based image model (devices/sim/optics): its geometry, optics and noise are what it says."""

from __future__ import annotations

import math

import numpy as np
import pytest

from devices.sim.optics import (
    C1_OBJECTIVE,
    PartA,
    PartB,
    Sensor,
    SideScene,
    Stain,
    TopScene,
    expose,
    psf_kernel,
    render_side_view,
    render_top_view,
    side_radiance,
    top_radiance,
)


def _crossing(profile: np.ndarray, level: float) -> float:
    """Subpixel index where a monotonic ``profile`` first crosses ``level`` (linear interpolation)."""
    above = profile > level if profile[0] < level else profile < level
    i = int(np.argmax(above))
    a, b = profile[i - 1], profile[i]
    return i - 1 + (level - a) / (b - a)


def _width_10_90(profile: np.ndarray, lo: float, hi: float) -> float:
    return abs(_crossing(profile, lo + 0.9 * (hi - lo)) - _crossing(profile, lo + 0.1 * (hi - lo)))


def test_psf_is_normalised_symmetric_and_tends_to_the_geometric_pillbox() -> None:
    for dz_um in (0.0, 20.0, 60.0, 125.0):
        k = psf_kernel(C1_OBJECTIVE, dz_um).astype(float)
        assert k.sum() == pytest.approx(1.0, abs=1e-5)
        assert np.allclose(k, k[::-1, ::-1], atol=1e-7)
        assert np.allclose(k, k.T, atol=1e-7)
    # Far out of focus the blur is the circle of confusion: rms radius R / sqrt(2) of a pillbox of radius R.
    k = psf_kernel(C1_OBJECTIVE, 125.0).astype(float)
    h = k.shape[0] // 2
    y, x = np.mgrid[-h:h + 1, -h:h + 1] * C1_OBJECTIVE.subpx_um
    rms_um = math.sqrt(float((k * (x**2 + y**2)).sum()))
    assert rms_um == pytest.approx(C1_OBJECTIVE.blur_radius_um(125.0) / math.sqrt(2.0), rel=0.03)


def test_the_objectives_depth_of_field_is_the_specs_20_um() -> None:
    assert C1_OBJECTIVE.depth_of_field_um() == pytest.approx(20.0, abs=0.5)


def test_a_rings_centroid_is_at_its_centre() -> None:
    rng = np.random.default_rng(3)
    centre = (61.37, 58.81)
    scene = TopScene((128, 128), a=PartA(centre, 60.0, 170.0, dz_um=7.0, texture_contrast=0.0),
                     background_level=0.0)
    image = top_radiance(scene, rng).astype(float)
    v, u = np.mgrid[0:128, 0:128]
    w = image / image.sum()
    assert (float((w * u).sum()), float((w * v).sum())) == pytest.approx(centre, abs=0.01)
    # Its area is the ring's: pi (r2^2 - r1^2) px^2 at A's level.
    area_px = math.pi * ((170.0 / 3.5) ** 2 - (60.0 / 3.5) ** 2)
    assert image.sum() / 200.0 == pytest.approx(area_px, rel=2e-3)


def test_an_edge_crosses_50_percent_where_it_lies_and_defocus_widens_it() -> None:
    widths = []
    for dz_um in (0.0, 20.0, 60.0):
        # On a pixel's centre, the pixel reads half way between the back light (200) and the body (40).
        centred = side_radiance(SideScene((96, 40), angle_deg=0.0, v_at_center_px=47.0, dz_um=dz_um))
        assert float(centred[47, 20]) == pytest.approx(120.0, abs=0.05)
        # Anywhere: the back light's share summed down a column is the edge's position (pixel i spans
        # i - 0.5 .. i + 0.5), for any symmetric blur.
        profile = side_radiance(SideScene((96, 40), angle_deg=0.0, v_at_center_px=47.3, dz_um=dz_um))[:, 20]
        share = (profile.astype(float) - 40.0) / 160.0
        assert float(share.sum()) - 0.5 == pytest.approx(47.3, abs=0.01)
        widths.append(_width_10_90(profile.astype(float), 40.0, 200.0))
    assert widths[0] < widths[1] < widths[2]
    assert widths[2] > 2.5 * widths[0]


def test_a_tilted_edge_is_measured_at_its_angle() -> None:
    from perception.edges import measure_edge_angle

    scene = SideScene((256, 640), angle_deg=2.3, v_at_center_px=120.6, dz_um=5.0)
    fit = measure_edge_angle(render_side_view(scene, np.random.default_rng(4)), polarity="dark_below")
    assert fit.angle_deg == pytest.approx(2.3, abs=0.01)
    assert fit.offset_px == pytest.approx(120.6, abs=0.05)


def test_b_under_a_shows_its_faces_at_their_levels() -> None:
    rng = np.random.default_rng(5)
    b = PartB((128.0, 128.0), 100.0, 250.0, 400.0, texture_contrast=0.0)
    image = top_radiance(TopScene((256, 256), b=b), rng)
    assert image[128, 128] == pytest.approx(15.0, abs=0.5)  # the hole
    assert image[128, 128 + 50] == pytest.approx(130.0, abs=0.5)  # the floor (100..250 um = 29..71 px)
    assert image[128, 128 + 90] == pytest.approx(90.0, abs=0.5)  # the top face (to 400 um = 114 px)
    assert image[2, 2] == pytest.approx(30.0, abs=0.5)  # beyond B's 400 um: the background


def test_a_stain_reads_its_level() -> None:
    rng = np.random.default_rng(6)
    a = PartA((64.0, 64.0), 50.0, 220.0, texture_contrast=0.0)
    scene = TopScene((128, 128), a=a, stains=(Stain((100.0, 64.0), 80.0, 60.0),))
    image = top_radiance(scene, rng)
    assert image[64, 100] == pytest.approx(60.0, abs=1.0)
    assert image[30, 64] == pytest.approx(200.0, abs=0.5)


def test_the_sensors_noise_is_shot_plus_read_plus_quantisation() -> None:
    sensor = Sensor(full_well_e=10000.0, read_noise_e=9.0, prnu=0.0)
    rng = np.random.default_rng(7)
    for level in (20.0, 100.0, 200.0):
        frame = expose(np.full((400, 400), level, np.float32), rng, sensor).astype(float)
        assert frame.mean() == pytest.approx(level, abs=0.05)
        assert frame.std() == pytest.approx(sensor.noise_sigma_levels(level), rel=0.03)
    # Shot noise: the variance in electrons is the mean in electrons.
    assert sensor.noise_sigma_levels(200.0) == pytest.approx(
        math.sqrt((200.0 * 10000.0 / 255.0 + 81.0) * (255.0 / 10000.0) ** 2 + 1.0 / 12.0))
    saturated = expose(np.full((50, 50), 400.0, np.float32), rng, sensor)
    assert saturated.dtype == np.uint8
    assert int(saturated.min()) == 255
    dark = expose(np.zeros((50, 50), np.float32), rng, sensor)
    assert int(dark.min()) == 0
    assert float(dark.mean()) < 0.5


def test_a_frame_is_uint8_of_the_scenes_shape_and_seeded() -> None:
    scene = TopScene((96, 128), a=PartA((60.0, 50.0), 60.0, 150.0), b=PartB((61.0, 50.0), 60.0, 160.0, 300.0,
                                                                             floor_dz_um=-40.0))
    one = render_top_view(scene, np.random.default_rng(8))
    assert one.dtype == np.uint8
    assert one.shape == (96, 128)
    assert np.array_equal(one, render_top_view(scene, np.random.default_rng(8)))
