"""Template matching with confidence figures on synthetic top views."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception.matching import Match, RingTemplate, match, ring_template, ring_template_mask
from tests.perception.sim_frames import sim_top_frame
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


def _match_scene(scene: TopScene, rng: np.random.Generator, **kwargs: object) -> tuple[Match, float]:
    """Match ``scene`` as the tree does, +-60 px around B's centre (A's, if B is not in view); only the
    search region is rendered (the match sees nothing else), in its own coordinates."""
    assert scene.a_center_px is not None
    around = scene.b_center_px if scene.b_center_px is not None else scene.a_center_px
    u0, v0, u1, v1 = _roi((around[0] + 7.3, around[1] - 11.8))
    window = render_top(scene, rng, roi=(u0, v0, u1, v1))
    found = match(window, TEMPLATE, **kwargs)  # type: ignore[arg-type]
    truth = (scene.a_center_px[0] - u0, scene.a_center_px[1] - v0)
    return found, math.dist(found.center_px, truth)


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
    assert isinstance(t, RingTemplate)
    assert (t.r_inner_px, t.r_outer_px) == (20.0, 30.0)
    assert isinstance(t[1:-1], RingTemplate)
    assert t[1:-1].r_inner_px == 20.0


def test_ring_template_mask() -> None:
    m = ring_template_mask(20.0, 81)
    assert m.shape == (81, 81)
    assert m.dtype == np.uint8
    assert m[40, 40] == 0  # the hole does not count ...
    assert m[40, 40 + 19] == 1  # ... but for 1.5 px inside the rim
    assert m[40, 40 + 18] == 0
    assert m[0, 0] == 1
    with pytest.raises(ValueError, match="inside_px"):
        ring_template_mask(20.0, 81, inside_px=25.0)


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
        assert error < 0.05
        assert found.score > 0.85
        assert found.anomaly_share == 0.0
        assert found.refinement == "rim"
        assert found.ncc_center_px is not None


def test_clean_a_over_b_is_accepted_and_accurate() -> None:
    # B's floor shows through A's hole as a crescent; the masked correlation is still pulled toward it
    # (up to ~0.7 px), the rim refinement is not.
    rng = np.random.default_rng(3)
    for _ in range(4):
        scene = random_top_scene(rng, "A_in_B")
        found, error = _match_scene(scene, rng)
        assert found.ok, found
        assert error < 0.08
        raw, raw_error = _match_scene(scene, rng, refine="none")
        assert raw.refinement == ""
        assert raw.center_px == raw.ncc_center_px
        assert raw_error < 1.0


def test_mask_halves_the_crescent_pull() -> None:
    rng = np.random.default_rng(13)
    masked, unmasked = [], []
    for _ in range(3):
        scene = random_top_scene(rng, "A_in_B")
        masked.append(_match_scene(scene, rng, refine="none")[1])
        unmasked.append(_match_scene(scene, rng, refine="none", mask=None)[1])
    assert max(masked) < 0.7 * max(unmasked), (masked, unmasked)


def test_simulator_frames_are_matched() -> None:
    rng = np.random.default_rng(14)
    for kind in ("A", "A_in_B"):
        for _ in range(2):
            frame = sim_top_frame(rng, kind)
            assert frame.a_center_px is not None
            around = frame.b_center_px if frame.b_center_px is not None else frame.a_center_px
            found = match(frame.image, TEMPLATE, roi=_roi((around[0] - 9.1, around[1] + 4.4)))
            assert found.ok, found
            assert math.dist(found.center_px, frame.a_center_px) < 0.08


def test_stained_matches_are_refused_or_accurate() -> None:
    # The stain fault and big stains on A's inner rim, A alone and over B: 96 seeded cases, never
    # accepted with an error over 1 px (the benchmark runs 600); random small stains mostly accepted.
    rng = np.random.default_rng(15)
    accepted_big = refused = 0
    for kind in ("A", "A_in_B"):
        for stains in ("rim", "edge"):
            for _ in range(24):
                found, error = _match_scene(random_top_scene(rng, kind, stains), rng)
                accepted_big += found.ok and error > 1.0
                refused += not found.ok
    assert accepted_big == 0
    assert refused >= 90
    small = [_match_scene(random_top_scene(rng, "A_in_B", "few"), rng) for _ in range(12)]
    assert sum(f.ok for f, _ in small) >= 8
    assert all(e < 0.3 for f, e in small if f.ok)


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
            assert found.reason in ("low_score", "ambiguous")
            assert found.score < 0.7 or found.anomaly_share > 0.006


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
    image = render_top(TopScene((640.0, 512.0), None), np.random.default_rng(9))
    with pytest.raises(ValueError, match="mask shape"):
        match(image, TEMPLATE, roi=_roi((640.0, 512.0)), mask=np.ones((5, 5)))
    with pytest.raises(ValueError, match="empty"):
        match(image, TEMPLATE, roi=_roi((640.0, 512.0)), mask=np.zeros(TEMPLATE.shape))
    with pytest.raises(ValueError, match="refine"):
        match(image, TEMPLATE, roi=_roi((640.0, 512.0)), refine="yes")


def test_a_matched_all_but_coaxial_over_b_is_refined_by_the_occluding_model() -> None:
    # Where the fine-centre servo ends: A within half a px of B's centre, its inner rim merged with B's hole
    # rim all round. The plain rim refinement is pulled ~0.17 px toward B; "occluding" is not.
    rng = np.random.default_rng(31)
    a = (640.3, 512.2)
    image = render_top(TopScene(a, (a[0] + 0.46, a[1]), blur_a_px=1.1, blur_b_px=1.0), rng)
    roi = (int(a[0]) - 250, int(a[1]) - 250, int(a[0]) + 251, int(a[1]) + 251)
    found = match(image, TEMPLATE, roi=roi, edge_model="occluding")
    assert found.ok
    assert found.refinement == "occluding_rim"
    assert math.dist(found.center_px, a) < 0.06
    with pytest.raises(ValueError, match="edge_model"):
        match(image, TEMPLATE, roi=roi, edge_model="both")  # type: ignore[arg-type]
