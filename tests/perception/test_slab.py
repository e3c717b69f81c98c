"""A's thickness from the front and side views (perception.slab) on frames the simulator renders, with A
hovering over B as the optimised profile leaves it (tests/perception/hover_scene.py), the side views
refocused on A, four exposures averaged per view."""

from __future__ import annotations

import numpy as np
import pytest

from perception.errors import PerceptionError
from perception.slab import measure_slab
from tests.perception.hover_scene import focus_on_a, grab, hover_scene

UM_PER_PX = 2.5  # the simulated side views' true pixel size
RADIUS_PX = 1500.0 / UM_PER_PX  # A's nominal outer radius


def measured_um(seed: int, world: str = "paper") -> tuple[float, list[tuple[float, float]]]:
    """(A's true thickness, [(error um, standard error um) of C2, C3])."""
    scene = hover_scene(seed, world)  # type: ignore[arg-type]
    focus_on_a(scene)
    views = []
    for camera in ("c2", "c3"):
        fit = measure_slab(grab(scene, camera), RADIUS_PX)
        views.append((fit.thickness_px * UM_PER_PX - scene.a_thickness_um, fit.thickness_sigma_px * UM_PER_PX))
    return scene.a_thickness_um, views


@pytest.mark.parametrize("seed", range(8))
def test_each_view_measures_a_within_0_3_um_on_the_paper_world(seed: int) -> None:
    # 40 seeds of the leaf on the paper world: p95 0.15 um, worst 0.19 um combined; single views up to 0.22 um
    # (the roughness of A's upper face under a tilt of ~2 deg toward the camera, its own and the lens's).
    _, views = measured_um(seed)
    for error_um, sigma_um in views:
        assert abs(error_um) < 0.3
        assert 0.0 < sigma_um < 0.3
    weights = np.array([1.0 / max(s, 0.05) ** 2 for _, s in views])
    combined = float(np.sum(weights * np.array([e for e, _ in views])) / np.sum(weights))
    assert abs(combined) < 0.3


def test_the_ideal_world_measures_a_within_0_1_um() -> None:
    for seed in (0, 3):
        _, views = measured_um(seed, "ideal")
        assert all(abs(error_um) < 0.1 for error_um, _ in views)


@pytest.mark.parametrize("camera", ["c2", "c3"])
def test_a_blurred_by_the_lens_focused_on_b_is_not_found(camera: str) -> None:
    # Without refocusing, the lens holds B's rim ~4 mm away in focus: A's 12 px band, blurred by a sigma of
    # 7 px or more, no longer reaches the dark half of the grey levels.
    scene = hover_scene(4)
    with pytest.raises(PerceptionError) as caught:
        measure_slab(grab(scene, camera), RADIUS_PX)
    assert caught.value.reason == "no_slab"


def test_a_frame_without_a_is_no_slab() -> None:
    scene = hover_scene(1, clearance_mm=1.6)  # A high above the frame's top: B alone in the views
    with pytest.raises(PerceptionError) as caught:
        measure_slab(grab(scene, "c2"), RADIUS_PX)
    assert caught.value.reason == "no_slab"


def test_a_band_without_a_sucker_above_it_is_no_slab() -> None:
    img = np.full((1024, 1280), 200, np.uint8)
    img[600:, :] = 40  # B
    img[400:412, 50:1230] = 40  # a band with nothing above it
    with pytest.raises(PerceptionError, match="without the sucker"):
        measure_slab(img, RADIUS_PX)


def test_the_result_is_in_full_frame_coordinates_for_a_region() -> None:
    scene = hover_scene(5)
    focus_on_a(scene)
    image = grab(scene, "c3")
    whole = measure_slab(image, RADIUS_PX)
    top = int(whole.top_v_px)
    part = measure_slab(image, RADIUS_PX, roi=(0, top - 60, image.shape[1], top + 60))
    assert part.thickness_px == pytest.approx(whole.thickness_px, abs=0.02)
    assert part.top_v_px == pytest.approx(whole.top_v_px, abs=0.05)
    assert part.centre_u_px == pytest.approx(whole.centre_u_px, abs=0.5)
