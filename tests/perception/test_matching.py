"""Template matching with confidence figures on synthetic top views."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception.matching import Match, match, ring_template
from tests.perception.synth import A_INNER_PX, TopScene, random_top_scene, render_top

R_IN = A_INNER_PX
SIZE = int(2 * (R_IN + 45)) | 1  # as behaviors.measure.MatchACentre builds it
TEMPLATE = ring_template(R_IN, R_IN + 60, SIZE)
HALF = (SIZE - 1) / 2 + 60  # +-60 px search around B's centre, as the tree does


def _roi(center: tuple[float, float]) -> tuple[int, int, int, int]:
    return (
        int(center[0] - HALF),
        int(center[1] - HALF),
        int(center[0] + HALF) + 1,
        int(center[1] + HALF) + 1,
    )


def _match_scene(scene: TopScene, rng: np.random.Generator) -> tuple[Match, float]:
    image = render_top(scene, rng)
    assert scene.a_center_px is not None
    around = scene.b_center_px if scene.b_center_px is not None else scene.a_center_px
    found = match(image, TEMPLATE, roi=_roi((around[0] + 7.3, around[1] - 11.8)))
    return found, math.dist(found.center_px, scene.a_center_px)


def test_ring_template_geometry() -> None:
    t = ring_template(20.0, 30.0, 81, blur_px=0.5, dark=10.0, bright=100.0)
    assert t.shape == (81, 81)
    assert t.dtype == np.float32
    assert t[40, 40] == pytest.approx(10.0, abs=0.01)
    assert t[40, 40 + 25] == pytest.approx(100.0, abs=0.01)
    assert t[0, 0] == pytest.approx(100.0, abs=0.01)  # A's ring goes on beyond r_outer by default
    assert ring_template(20.0, 30.0, 81, outside=0.0)[0, 0] == pytest.approx(0.0, abs=0.01)
    row = t[40].astype(float)
    # The mid-level (55) crossing of the inner rim lies 20 px right of the centre column 40.
    k = int(np.flatnonzero((row[40:-1] < 55.0) & (row[41:] >= 55.0))[0]) + 40
    crossing = k + (55.0 - row[k]) / (row[k + 1] - row[k])
    assert crossing == pytest.approx(60.0, abs=0.05)
    with pytest.raises(ValueError, match="r_inner_px < r_outer_px"):
        ring_template(30.0, 20.0, 81)
    with pytest.raises(ValueError, match="differ"):
        ring_template(20.0, 30.0, 81, dark=5.0, bright=5.0)


def test_subpixel_position_of_an_exact_copy() -> None:
    rng = np.random.default_rng(1)
    for shift in [(0.0, 0.0), (0.25, -0.4), (-0.5, 0.5), (0.13, 0.77)]:
        truth = (640.0 + shift[0], 512.0 + shift[1])
        image = render_top(TopScene(truth, None, blur_a_px=1.0, noise_sigma=0.0), rng)
        found = match(image, TEMPLATE, roi=_roi((633.0, 520.0)))
        assert found.ok, found
        assert math.dist(found.center_px, truth) < 0.05


def test_clean_a_is_accepted_and_accurate() -> None:
    rng = np.random.default_rng(2)
    for _ in range(4):
        found, error = _match_scene(random_top_scene(rng, "A"), rng)
        assert found.ok, found
        assert found.reason == ""
        assert error < 0.15
        assert found.score > 0.99
        assert found.anomaly_share == 0.0


def test_clean_a_over_b_is_accepted_with_bounded_crescent_bias() -> None:
    # B's floor showing through A's hole as a crescent pulls the match toward B by about a fifth of the
    # offset (a known limit of matching one part's template in a two-part scene); the fine-centre servo
    # still converges, as the pull vanishes with the offset.
    rng = np.random.default_rng(3)
    for _ in range(4):
        scene = random_top_scene(rng, "A_in_B")
        assert scene.a_center_px is not None
        assert scene.b_center_px is not None
        found, error = _match_scene(scene, rng)
        assert found.ok, found
        assert error < 0.25 * math.dist(scene.a_center_px, scene.b_center_px) + 0.2


def test_far_stains_stay_accepted() -> None:
    rng = np.random.default_rng(4)
    for kind in ("A", "A_in_B"):
        for _ in range(3):
            found, _ = _match_scene(random_top_scene(rng, kind, "far"), rng)
            assert found.ok, found


def test_stain_fault_is_refused() -> None:
    rng = np.random.default_rng(5)
    for kind in ("A", "A_in_B"):
        for _ in range(5):
            found, _ = _match_scene(random_top_scene(rng, kind, "rim"), rng)
            assert not found.ok, found
            assert found.reason == "ambiguous"
            assert found.anomaly_share > 0.006


def test_no_part_gives_low_score() -> None:
    rng = np.random.default_rng(6)
    noise = np.clip(30 + 5 * rng.standard_normal((1024, 1280)), 0, 255).astype(np.uint8)
    found = match(noise, TEMPLATE, roi=_roi((640.0, 512.0)))
    assert not found.ok
    assert found.reason == "low_score"


def test_peak_on_the_search_border() -> None:
    rng = np.random.default_rng(7)
    image = render_top(TopScene((640.0, 512.0), None), rng)
    found = match(image, TEMPLATE, roi=_roi((640.0 + 75.0, 512.0)))  # A lies beyond the search region
    assert not found.ok
    assert found.reason == "at_border"


def test_two_equal_candidates_are_ambiguous() -> None:
    rng = np.random.default_rng(8)
    left = render_top(TopScene((300.0, 512.0), None, a_inner_px=40.0, a_outer_px=120.0), rng)
    right = render_top(TopScene((420.0, 512.0), None, a_inner_px=40.0, a_outer_px=120.0), rng)
    image = np.concatenate([left[:, :360], right[:, 360:]], axis=1)
    small = ring_template(40.0, 60.0, 121)
    found = match(image, small, roi=(200, 400, 520, 624))
    assert found.second_peak_ratio > 0.9
    assert not found.ok
    assert found.reason == "ambiguous"


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="smaller than the template"):
        match(np.zeros((100, 100)), TEMPLATE)
    with pytest.raises(ValueError, match="flat"):
        match(np.zeros((100, 100)), np.ones((10, 10)))
