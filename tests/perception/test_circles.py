"""Circle measurement on synthetic top-view images with known truth."""

from __future__ import annotations

import math
import zlib

import numpy as np
import pytest

from perception.circles import CircleFit, measure_circle
from perception.errors import PerceptionError
from perception.radial_edges import ray_edge_candidates, ray_profiles
from tests.perception.sim_frames import sim_top_frame
from tests.perception.synth import (
    A_INNER_PX,
    A_OUTER_PX,
    B_BORE_PX,
    B_HOLE_PX,
    TopScene,
    random_top_scene,
    render_top,
)

# (scene kind, stains, which part's centre is the truth, radius range px, polarity)
CASES = {
    "A inner": ("A", "none", "a", (130.0, 160.0), "dark_inside"),
    "A outer": ("A", "none", "a", (410.0, 445.0), "bright_inside"),
    "A inner, stains": ("A", "few", "a", (130.0, 160.0), "dark_inside"),
    "A inner, stain fault": ("A", "rim", "a", (130.0, 160.0), "dark_inside"),
    "B hole": ("B", "none", "b", (130.0, 160.0), "dark_inside"),
    "B counterbore": ("B", "none", "b", (420.0, 450.0), "bright_inside"),
    "B hole, polarity any": ("B", "none", "b", (128.6, 157.1), "any"),
    # A over B: B's hole rim inside A's hole and B's counterbore rim outside A's outer rim run within a
    # few px of A's rims, which the occluding-edge model separates from A's.
    "A-in-B inner": ("A_in_B", "none", "a", (128.6, 157.1), "any"),
    "A-in-B outer": ("A_in_B", "none", "a", (415.0, 432.0), "any"),
    "A-in-B inner, stain fault": ("A_in_B", "rim", "a", (128.6, 157.1), "any"),
}
IMAGES_PER_CASE = 5


def _error_px(fit: CircleFit, truth: tuple[float, float]) -> float:
    return math.hypot(fit.center_px[0] - truth[0], fit.center_px[1] - truth[1])


@pytest.mark.parametrize("name", list(CASES))
def test_centre_error_below_0_05_px(name: str) -> None:
    kind, stains, part, radius_range, polarity = CASES[name]
    rng = np.random.default_rng(zlib.crc32(name.encode()))  # str hash() is salted per process
    errors = []
    for _ in range(IMAGES_PER_CASE):
        scene = random_top_scene(rng, kind, stains)
        truth = scene.a_center_px if part == "a" else scene.b_center_px
        assert truth is not None
        fit = measure_circle(render_top(scene, rng), radius_range, polarity=polarity)  # type: ignore[arg-type]
        errors.append(_error_px(fit, truth))
        assert radius_range[0] <= fit.radius_px <= radius_range[1]
        assert fit.inlier_share > 0.6
        assert fit.rms_px < 1.0
    assert max(errors) < (0.08 if kind == "A_in_B" else 0.05), errors


def test_radius_is_accurate() -> None:
    rng = np.random.default_rng(3)
    scene = TopScene((640.2, 511.7), None, blur_a_px=1.0)
    image = render_top(scene, rng)
    inner = measure_circle(image, (130, 160))
    outer = measure_circle(image, (410, 445))
    assert inner.radius_px == pytest.approx(A_INNER_PX, abs=0.1)
    assert outer.radius_px == pytest.approx(A_OUTER_PX, abs=0.1)
    assert inner.n_points > 300


def test_stain_fault_lowers_inlier_share_but_not_accuracy() -> None:
    rng = np.random.default_rng(11)
    scene = random_top_scene(rng, "A", "rim")
    fit = measure_circle(render_top(scene, rng), (130, 160))
    assert scene.a_center_px is not None
    assert _error_px(fit, scene.a_center_px) < 0.05
    assert fit.inlier_share < 0.95  # the stained rays were rejected, not averaged in


def test_roi_returns_full_image_coordinates() -> None:
    rng = np.random.default_rng(4)
    scene = TopScene(None, (700.4, 480.6), blur_b_px=1.0)
    image = render_top(scene, rng)
    roi = (500, 280, 900, 690)
    fit = measure_circle(image, (130, 160), roi=roi)
    assert _error_px(fit, (700.4, 480.6)) < 0.05
    assert fit.radius_px == pytest.approx(B_HOLE_PX, abs=0.15)


def test_partly_outside_roi_lowers_inlier_share() -> None:
    rng = np.random.default_rng(5)
    scene = TopScene(None, (640.0, 500.0), blur_b_px=1.0)
    image = render_top(scene, rng)
    fit = measure_circle(image, (420, 450), roi=(0, 0, 1280, 800))  # cuts off the lowest 135 px
    assert _error_px(fit, (640.0, 500.0)) < 0.1
    assert fit.radius_px == pytest.approx(B_BORE_PX, abs=0.15)
    assert fit.inlier_share < 0.85


def test_no_circle_raises_with_reason() -> None:
    rng = np.random.default_rng(6)
    flat = np.clip(100 + 5 * rng.standard_normal((1024, 1280)), 0, 255).astype(np.uint8)
    with pytest.raises(PerceptionError) as info:
        measure_circle(flat, (130, 160))
    assert info.value.reason == "no_circle"
    assert isinstance(info.value, ValueError)


def test_circle_of_other_radius_is_not_returned() -> None:
    rng = np.random.default_rng(7)
    image = render_top(TopScene((640.0, 512.0), None), rng)
    with pytest.raises(PerceptionError) as info:
        measure_circle(image, (250, 300))  # between A's rims: nothing there
    assert info.value.reason in {"no_circle", "too_few_inliers", "radius_out_of_range"}


def test_a_over_b_uses_the_occluding_edge_model() -> None:
    # The edge points alone are pulled toward B's rims (by up to ~0.6 px); the model is not.
    rng = np.random.default_rng(8)
    for _ in range(4):
        scene = random_top_scene(rng, "A_in_B")
        assert scene.a_center_px is not None
        image = render_top(scene, rng)
        fit = measure_circle(image, (128.6, 157.1))
        assert fit.model == "occluding_edge"
        assert _error_px(fit, scene.a_center_px) < 0.08
        assert fit.radius_px == pytest.approx(A_INNER_PX, abs=0.15)
        single = measure_circle(image, (128.6, 157.1), edge_model="single")
        assert single.model == "edge_peaks"


def test_merged_rims_of_a_nearly_coaxial_a_over_b() -> None:
    # Offsets of 0.3-2.5 px: B's hole rim within ~2 blur sigmas of A's inner rim, one merged peak.
    rng = np.random.default_rng(18)
    errors = []
    for _ in range(6):
        base = random_top_scene(rng, "A_in_B")
        assert base.b_center_px is not None
        offset, phi = rng.uniform(0.3, 2.5), rng.uniform(0.0, 2.0 * math.pi)
        a = (base.b_center_px[0] + offset * math.cos(phi), base.b_center_px[1] + offset * math.sin(phi))
        scene = TopScene(**{**base.__dict__, "a_center_px": a})
        errors.append(_error_px(measure_circle(render_top(scene, rng), (128.6, 157.1)), a))
    assert max(errors) < 0.1, errors


def test_lone_edges_keep_the_edge_point_fit() -> None:
    rng = np.random.default_rng(19)
    for kind, stains, radius_range in (("A", "rim", (128.6, 157.1)), ("B", "none", (420.0, 450.0))):
        for _ in range(3):
            scene = random_top_scene(rng, kind, stains)
            assert measure_circle(render_top(scene, rng), radius_range).model == "edge_peaks"


def test_stains_on_a_fifth_of_the_edge() -> None:
    rng = np.random.default_rng(20)
    for kind in ("A", "A_in_B"):
        for _ in range(4):
            scene = random_top_scene(rng, kind, "edge")
            assert scene.a_center_px is not None
            fit = measure_circle(render_top(scene, rng), (128.6, 157.1))
            assert _error_px(fit, scene.a_center_px) < 0.1


@pytest.mark.parametrize(
    ("kind", "part", "radius_range"),
    [("A", "a", (128.6, 157.1)), ("B", "b", (420.0, 450.0)), ("A_in_B", "a", (128.6, 157.1)),
     ("A_in_B", "a", (415.0, 432.0))],
)
def test_simulator_frames(kind: str, part: str, radius_range: tuple[float, float]) -> None:
    # The simulator's own renderer: smoothstep edges, vignetting, its noise, tilted parts.
    rng = np.random.default_rng(21)
    for _ in range(3):
        frame = sim_top_frame(rng, kind)
        truth = frame.a_center_px if part == "a" else frame.b_center_px
        assert truth is not None
        assert _error_px(measure_circle(frame.image, radius_range), truth) < 0.08


def test_bad_arguments() -> None:
    image = np.zeros((100, 100), np.uint8)
    with pytest.raises(ValueError, match="radius_px_range"):
        measure_circle(image, (50, 10))
    with pytest.raises(ValueError, match="roi"):
        measure_circle(image, (10, 20), roi=(0, 0, 200, 50))
    with pytest.raises(ValueError, match="2-D"):
        measure_circle(np.zeros((10, 10, 3)), (3, 4))
    with pytest.raises(ValueError, match="polarity"):
        measure_circle(image, (10, 20), polarity="dark")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="edge_model"):
        measure_circle(image, (10, 20), edge_model="double")  # type: ignore[arg-type]


def test_empty_radius_window_is_a_perception_error() -> None:
    # A pass whose previous circle went far off the expected radius asks for an empty window; seen once in
    # the fault matrix as a cv2.error from remap (a software fault) instead of a measurement failure.
    image = np.zeros((100, 100), np.float32)
    with pytest.raises(PerceptionError) as info:
        ray_edge_candidates(image, (50.0, 50.0), 40.0, 10.0, 360, 1)
    assert info.value.reason == "radius_out_of_range"
    profiles, _ = ray_profiles(image, (50.0, 50.0), np.zeros(0), 36, 10.0)
    assert profiles.shape == (36, 0)


@pytest.mark.parametrize("offset_px", [(0.46, 0.0), (-0.3, 0.35), (0.0, -0.55)])
def test_a_all_but_coaxial_over_b_needs_the_occluding_model(offset_px: tuple[float, float]) -> None:
    # A centred over B's hole of its own radius (where the fine-centre servo ends): the rims merge all
    # round, no second edge stands out, and the edge points are pulled toward B by ~0.3 of the offset.
    rng = np.random.default_rng(31)
    a = (640.3, 512.2)
    scene = TopScene(a, (a[0] + offset_px[0], a[1] + offset_px[1]), blur_a_px=1.1, blur_b_px=1.0)
    image = render_top(scene, rng)
    fit = measure_circle(image, (128.6, 157.1), edge_model="occluding")
    assert fit.model == "occluding_edge"
    assert math.dist(fit.center_px, a) < 0.06
    with pytest.raises(ValueError, match="edge_model"):
        measure_circle(image, (128.6, 157.1), edge_model="coaxial")  # type: ignore[arg-type]
