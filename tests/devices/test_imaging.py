"""The top view's imaging errors (error source `imaging`): textured faces fixed to their parts, uneven and
drifting light, stains of varying contrast; and, with the source off, today's frames bit for bit."""

import hashlib
import math

import numpy as np
import pytest

from devices.clock import SimClock
from devices.sim.cell import SimCell
from devices.sim.config import SimConfig
from devices.sim.geometry import Pose, rot_x, rot_y
from devices.sim.imaging import draw_imaging, stain_contrasts, uneven_illumination
from devices.sim.render import NoiseBank
from devices.sim.texture import TILE_PX, PlacedTexture, SurfaceTexture
from devices.sim.trial import Stain
from devices.sim.views import FrameConditions, TopView

IDEAL = SimConfig(world="ideal")
IMAGING = SimConfig(error_sources=("imaging",))
STAINS = (Stain(0.8, 0.3, 0.04), Stain(-0.52, 0.1, 0.03))
# The frame below as the ideal world rendered it before the imaging source existed (commit f49b8f1).
IDEAL_FRAME_SHA256 = "efe4b51dfb33745682f85ef60e42ae16111011e717e75ed503431505728d6bde"


def pinned_scene(cfg: SimConfig, imaging_rng: np.random.Generator | None = None) -> np.ndarray:
    imaging = draw_imaging(cfg, imaging_rng, STAINS) if imaging_rng is not None else None
    view = TopView(cfg.c1, cfg.parts, cfg.stains, NoiseBank(np.random.default_rng(5), cfg.c1.shape), imaging,
                   SimClock())
    a = Pose(np.array([0.031, -0.017, 0.040]), rot_y(0.4) @ rot_x(-0.3))
    b = Pose(np.array([0.0, 0.0, 0.0]), rot_y(-0.2) @ rot_x(0.5))
    return view.render((0.01, 0.02, 0.071), a, b, STAINS, FrameConditions(1.01, (0.03, -0.04)),
                       np.random.default_rng(9))


@pytest.mark.parametrize("cfg", [IDEAL, SimConfig(error_sources=("ltmi", "parts")), SimConfig(severity=0.0)])
def test_source_off_renders_todays_frame_and_draws_nothing(cfg: SimConfig) -> None:
    rng = np.random.default_rng(11)
    before = rng.bit_generator.state
    img = pinned_scene(cfg, rng)
    assert rng.bit_generator.state == before
    assert hashlib.sha256(img.tobytes()).hexdigest() == IDEAL_FRAME_SHA256
    assert hashlib.sha256(pinned_scene(cfg).tobytes()).hexdigest() == IDEAL_FRAME_SHA256


def test_source_off_keeps_the_stains_level() -> None:
    im = draw_imaging(IDEAL, np.random.default_rng(0), STAINS)
    assert not im.on
    assert im.stain_levels == (IDEAL.stains.level,) * 2
    assert im.stain_contrasts == pytest.approx((0.75, 0.75))


def test_switching_imaging_on_changes_no_other_stream() -> None:
    cells = [SimCell(cfg, 7, SimClock(), faults=["stain"])
             for cfg in (SimConfig(error_sources=()), SimConfig(error_sources=("imaging",)))]
    off, on = cells
    assert np.array_equal(off.trial.a_lower_center_mm, on.trial.a_lower_center_mm)
    assert off.trial.stains == on.trial.stains
    assert not off.imaging.on
    assert on.imaging.on
    # The other streams are private: the side view's frame and W1's start show them unchanged.
    for cell in cells:
        cell.c2.trigger()
        cell.clock.advance(0.05)
    assert np.array_equal(off.c2.read_frame().image, on.c2.read_frame().image)
    assert off.w1.true_position(0) == on.w1.true_position(0)
    assert len(on.imaging.stain_levels) == len(on.trial.stains)


def test_stain_levels_vary_within_the_table() -> None:
    stains = tuple(Stain(0.8, 0.0, 0.03) for _ in range(200))
    im = draw_imaging(IMAGING, np.random.default_rng(3), stains)
    lo, hi = IMAGING.errors.imaging.stain_level
    levels = np.array(im.stain_levels)
    assert levels.min() >= lo
    assert levels.max() <= hi
    assert levels.std() > 0.2 * (hi - lo)
    assert im.stain_contrasts == pytest.approx(stain_contrasts(im.stain_levels, IMAGING.c1.a_level))
    assert im.stain_contrasts[0] == pytest.approx(1.0 - im.stain_levels[0] / 200.0)


def test_a_stain_is_painted_at_its_own_level() -> None:
    cfg = SimConfig(error_sources=("imaging",), errors={"imaging": {"texture_contrast": 0.0,
                                                                     "illumination_unevenness": 0.0}},
                    c1={"noise_sigma_levels": 0.0, "illumination_gradient": 0.0})
    stains = (Stain(1.0, 0.0, 0.05), Stain(-1.0, 0.0, 0.05))
    im = draw_imaging(cfg, np.random.default_rng(4), stains)
    view = TopView(cfg.c1, cfg.parts, cfg.stains, NoiseBank(np.random.default_rng(0), cfg.c1.shape), im,
                   SimClock())
    a = Pose(np.array([0.0, 0.0, 0.0]), np.eye(3))
    b = Pose(np.array([30.0, 0.0, -1.0]), np.eye(3))
    img = view.render((0.0, 0.0, 0.030), a, b, stains, FrameConditions(), np.random.default_rng(1))
    for stain, level in zip(stains, im.stain_levels, strict=True):
        u, v = 639.5 + stain.x_mm / 0.0035, 511.5
        assert img[round(v), round(u)] == pytest.approx(level, abs=1.0)


def test_texture_statistics_follow_the_table() -> None:
    contrast, corr_um = 0.06, 10.0
    tex = SurfaceTexture(np.random.default_rng(0), contrast, corr_um, 3.5)
    sigma_px = corr_um / 2.0 / 3.5
    for blur_px in (0.0, 3.0, 12.0):
        f = tex.tile(blur_px) - 1.0
        total = math.sqrt(sigma_px**2 + 1.0 / 12.0 + blur_px**2)
        assert f.std() == pytest.approx(contrast * sigma_px / total, rel=0.15)  # blur levels: +-9 %
        lag = max(1, round(total))
        corr = float((f * np.roll(f, lag, axis=1)).mean() / (f * f).mean())
        assert corr == pytest.approx(math.exp(-lag * lag / (4.0 * total * total)), abs=0.06)


def test_texture_is_the_same_surface_at_every_focus() -> None:
    tex = SurfaceTexture(np.random.default_rng(1), 0.06, 10.0, 3.5)
    sharp, soft = tex.tile(0.5) - 1.0, tex.tile(4.0) - 1.0
    other = SurfaceTexture(np.random.default_rng(2), 0.06, 10.0, 3.5).tile(4.0) - 1.0
    def corr(x: np.ndarray, y: np.ndarray) -> float:
        return float((x * y).mean() / math.sqrt((x * x).mean() * (y * y).mean()))
    # The blurred view of one surface: correlation S_sharp / S_soft (~0.37) with its sharp view, none with
    # another surface.
    assert corr(sharp, soft) > 0.3
    assert abs(corr(other, sharp)) < 0.03


def test_placed_texture_wraps_the_periodic_tile() -> None:
    tile = np.arange(TILE_PX * TILE_PX, dtype=np.float32).reshape(TILE_PX, TILE_PX)
    placed = PlacedTexture(tile, (100.4, -20.6))  # anchor rounds to (100, -21)
    def reference(r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
        rows = (np.arange(r0, r1) + 21 + TILE_PX // 2) % TILE_PX
        cols = (np.arange(c0, c1) - 100 + TILE_PX // 2) % TILE_PX
        return tile[np.ix_(rows, cols)]
    for box in ((0, 50, 1000, 1280), (480, 1024, 0, 700), (0, 1024, 0, 1280), (10, 20, 30, 40)):
        assert np.array_equal(placed.block(*box), reference(*box))
        img = np.zeros((1024, 1280), np.float32)
        placed.fill(img, *box, np.float32(2.0))
        r0, r1, c0, c1 = box
        assert np.array_equal(img[r0:r1, c0:c1], 2.0 * reference(*box))
    near = PlacedTexture(tile, (600.0, 500.0))
    assert np.shares_memory(near.block(100, 900, 200, 1000), tile)  # a part's own disc: a view, no copy


def textured_frames(shift_mm: float) -> tuple[np.ndarray, np.ndarray]:
    cfg = SimConfig(error_sources=("imaging",), errors={"imaging": {"illumination_unevenness": 0.0}},
                    c1={"noise_sigma_levels": 0.0, "illumination_gradient": 0.0})
    im = draw_imaging(cfg, np.random.default_rng(6), ())
    view = TopView(cfg.c1, cfg.parts, cfg.stains, NoiseBank(np.random.default_rng(0), cfg.c1.shape), im,
                   SimClock())
    b = Pose(np.array([30.0, 0.0, -1.0]), np.eye(3))
    out = []
    for dx in (0.0, shift_mm):
        a = Pose(np.array([dx, 0.0, 0.0]), np.eye(3))
        out.append(view.render((0.0, 0.0, 0.030), a, b, (), FrameConditions(), np.random.default_rng(1)))
    return out[0], out[1]


def test_the_texture_moves_with_its_part() -> None:
    first, moved = textured_frames(10 * 0.0035)  # A moved by 10 px in +u
    region = (slice(300, 360), slice(200, 260))  # on A's ring, left of its hole
    a = first[region].astype(float)
    b = moved[region[0], slice(210, 270)].astype(float)
    assert a.std() > 3.0  # the texture is there (6 % of 200 levels, blurred a little)
    assert np.abs(a - b).max() <= 1.0  # the same surface, 10 px on
    assert np.abs(a - first[region[0], slice(210, 270)]).mean() > 2.0  # not merely flat


def test_uneven_light_stays_within_its_share() -> None:
    field = uneven_illumination((1024, 1280), 0.05, np.random.default_rng(8))
    assert float(np.abs(field - 1.0).max()) == pytest.approx(0.05, rel=1e-3)
    other = uneven_illumination((1024, 1280), 0.05, np.random.default_rng(9))
    assert not np.allclose(field, other)


def test_the_light_drifts_with_sim_time() -> None:
    im = draw_imaging(IMAGING, np.random.default_rng(10), ())
    rate = im.light_drift_per_min
    assert 0.0 < abs(rate) <= IMAGING.errors.imaging.light_drift_per_min
    assert im.light_factor(0.0) == 1.0
    assert im.light_factor(120.0) == pytest.approx(1.0 + 2.0 * rate)
    clock = SimClock()
    cfg = SimConfig(error_sources=("imaging",), c1={"noise_sigma_levels": 0.0})
    view = TopView(cfg.c1, cfg.parts, cfg.stains, NoiseBank(np.random.default_rng(0), cfg.c1.shape), im, clock)
    b = Pose(np.array([0.0, 0.0, 0.0]), np.eye(3))
    frames = []
    for _ in range(2):
        frames.append(view.render((0.0, 0.0, 0.0), None, b, (), FrameConditions(), np.random.default_rng(1)))
        clock.advance(120.0)
    ratio = frames[1].astype(float).mean() / frames[0].astype(float).mean()
    assert ratio == pytest.approx(1.0 + 2.0 * rate, abs=0.005)
