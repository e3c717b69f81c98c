"""Focus measures and the focus-sweep peak."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from perception.focus import FOCUS_METHODS, FocusPeak, measure, measure_roi, peak
from tests.perception.sim_frames import random_sim_scene, render_sim
from tests.perception.synth import TopScene, random_disturbance, render_top

ROI = (300, 250, 980, 770)  # A's inner rim and part of its ring


def sim_blur_px(dz_um: float) -> float:
    """The simulator's defocus model (devices.sim.views.defocus_sigma_px with its defaults)."""
    a = abs(dz_um)
    return 0.5 + (a / 20.0) ** 2 if a <= 20.0 else 1.5 + 0.08 * (a - 20.0)


def _frame(rng: np.random.Generator, blur_px: float, gain: float = 1.0) -> np.ndarray:
    scene = TopScene((640.3, 511.2), None, blur_a_px=blur_px, light_gain=gain)
    return render_top(scene, rng, roi=ROI)


@pytest.mark.parametrize("method", FOCUS_METHODS)
def test_scores_fall_with_blur(method: str) -> None:
    rng = np.random.default_rng(1)
    scores = [measure(_frame(rng, b), method) for b in (0.5, 1.5, 3.0, 6.0)]
    assert all(a > b for a, b in zip(scores, scores[1:], strict=False)), scores


@pytest.mark.parametrize("method", FOCUS_METHODS)
def test_scores_ignore_the_light_level(method: str) -> None:
    rng = np.random.default_rng(2)
    dim, bright = (measure(_frame(rng, 1.0, gain), method) for gain in (0.9, 1.1))
    assert dim == pytest.approx(bright, rel=0.05)
    # ... while one step of blur changes them clearly more.
    assert measure(_frame(rng, 1.5), method) < 0.9 * dim


def test_roi_and_measure_roi_agree() -> None:
    rng = np.random.default_rng(3)
    image = render_top(TopScene((640.0, 512.0), None), rng)
    roi = (400, 300, 700, 600)
    assert measure(image, "tenengrad", roi=roi) == measure_roi(image, roi, "tenengrad")
    assert measure(image[300:600, 400:700], "tenengrad") == pytest.approx(measure_roi(image, roi), rel=1e-6)


def test_unknown_method_and_bad_images() -> None:
    with pytest.raises(ValueError, match="unknown focus method"):
        measure(np.zeros((10, 10)), "sharpness")
    with pytest.raises(ValueError, match="2-D"):
        measure(np.zeros((10, 10, 3)), "brenner")
    assert measure(np.zeros((10, 10)), "tenengrad") == 0.0  # black frame: no light, no focus


SWEEP_Z_MM = np.arange(-0.06, 0.0601, 0.01)


@functools.cache
def _sweep_frames(z_focus_mm: float) -> tuple[np.ndarray, ...]:
    """A 10 um sweep over +-60 um, full frames at every second pixel as the tree scores them."""
    rng = np.random.default_rng(int(1e6 * abs(z_focus_mm)))
    frames = []
    for z in SWEEP_Z_MM:
        d = random_disturbance(rng)
        scene = TopScene(
            (640.3, 511.2),
            None,
            blur_a_px=sim_blur_px((z - z_focus_mm) * 1000.0),
            light_gain=d.light_gain,
            illumination=d.illumination,
        )
        frames.append(np.ascontiguousarray(render_top(scene, rng)[::2, ::2]))
    return tuple(frames)


@pytest.mark.parametrize("method", FOCUS_METHODS)
def test_sweep_finds_the_focal_plane(method: str) -> None:
    for z_focus_mm in (-0.0043, 0.0021):
        scores = [measure(frame, method) for frame in _sweep_frames(z_focus_mm)]
        found = peak(SWEEP_Z_MM, np.array(scores))
        assert found.z_mm == pytest.approx(z_focus_mm, abs=0.002)  # within 2 um
        assert max(scores) > 2.0 * min(scores)  # the contrast the tree's Autofocus asks for is 1.5
        assert not found.at_sweep_end


def test_simulator_sweep_of_b_finds_its_floor() -> None:
    # The simulator's renderer, B's floor in focus at dz = 0: every method within 2 um.
    rng = np.random.default_rng(5)
    scene = random_sim_scene(rng, "B")
    dz = np.arange(-60.0, 60.1, 10.0) + 3.7
    frames = [render_sim(scene, rng, dz_um=float(z)).image[::2, ::2] for z in dz]
    for method in FOCUS_METHODS:
        found = peak(dz, np.array([measure(f, method) for f in frames]))
        assert found.z_mm == pytest.approx(0.0, abs=2.0), method


def test_variance_and_normalized_variance_differ_under_uneven_light() -> None:
    # The same frame under a strong illumination slope: "normalized_variance" (local contrast) changes
    # less than "variance" (detail over the global mean), which weights the brighter side more.
    rng = np.random.default_rng(6)
    flat = render_top(TopScene((640.3, 511.2), None, noise_sigma=0.0), rng, roi=ROI)
    sloped = render_top(TopScene((640.3, 511.2), None, noise_sigma=0.0, illumination=(0.6, 0.0)), rng, roi=ROI)
    change = {m: abs(measure(sloped, m) / measure(flat, m) - 1.0) for m in ("variance", "normalized_variance")}
    assert change["normalized_variance"] < 0.5 * change["variance"], change


def test_peak_of_a_parabola_is_exact_and_order_free() -> None:
    z = np.linspace(-1.0, 1.0, 11)
    s = 10.0 - (z - 0.137) ** 2
    assert peak(z, s).z_mm == pytest.approx(0.137, abs=1e-12)
    shuffled = np.random.default_rng(5).permutation(11)
    assert peak(z[shuffled], s[shuffled]).z_mm == pytest.approx(0.137, abs=1e-12)
    uneven = np.array([-1.0, -0.3, 0.05, 0.4, 1.2])
    assert peak(uneven, 3.0 - (uneven - 0.1) ** 2).z_mm == pytest.approx(0.1, abs=1e-12)


def test_peak_of_a_gaussian_is_close() -> None:
    z = np.arange(-0.1, 0.1001, 0.02)
    s = 1.0 + 5.0 * np.exp(-0.5 * ((z - 0.0061) / 0.015) ** 2)
    found = peak(z, s)
    assert found.z_mm == pytest.approx(0.0061, abs=0.002)
    assert found.significance > 10.0


def test_flat_noisy_sweep_is_not_significant() -> None:
    rng = np.random.default_rng(6)
    sig = [peak(np.arange(15.0), 5.0 + 0.1 * rng.standard_normal(15)).significance for _ in range(50)]
    assert float(np.median(sig)) < 3.0


def test_peak_at_the_sweep_end_is_flagged() -> None:
    z = np.arange(5.0)
    found = peak(z, z * 2.0)
    assert found == FocusPeak(z_mm=4.0, significance=found.significance, at_sweep_end=True)


def test_peak_errors() -> None:
    with pytest.raises(ValueError, match="at least 3"):
        peak(np.array([0.0, 1.0]), np.array([1.0, 2.0]))
    with pytest.raises(ValueError, match="3 samples but scores has 2"):
        peak(np.array([0.0, 1.0, 2.0]), np.array([1.0, 2.0]))
    with pytest.raises(ValueError, match="repeated"):
        peak(np.array([0.0, 1.0, 1.0]), np.array([1.0, 2.0, 3.0]))
    with pytest.raises(ValueError, match="finite"):
        peak(np.array([0.0, 1.0, 2.0]), np.array([1.0, np.nan, 3.0]))
