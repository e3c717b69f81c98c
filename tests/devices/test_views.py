import math

import numpy as np
import pytest

from devices.clock import SimClock
from devices.protocols import DeviceError
from devices.sim.cameras import SimCamera
from devices.sim.config import SimConfig
from devices.sim.geometry import Pose, rot_x, rot_y
from devices.sim.render import NoiseBank
from devices.sim.views import FrameConditions, SideView, TopView, camera_rotation, defocus_sigma_px

CFG = SimConfig()


@pytest.fixture(scope="module")
def noise() -> NoiseBank:
    return NoiseBank(np.random.default_rng(0), CFG.c1.shape)


def ring_centroid(img: np.ndarray, threshold: float = 165.0) -> tuple[float, float]:
    v, u = np.nonzero(img > threshold)
    return float(u.mean()), float(v.mean())


def top_frame(noise: NoiseBank, a_xyz, w1_xyz, stains=()) -> np.ndarray:
    view = TopView(CFG.c1, CFG.parts, CFG.stains, noise)
    b = Pose(np.array([0.0, 0.0, 0.0]), np.eye(3))
    a = Pose(np.asarray(a_xyz, float), np.eye(3))
    return view.render(w1_xyz, a, b, stains, FrameConditions(), np.random.default_rng(1))


def test_top_view_maps_world_to_pixels(noise: NoiseBank) -> None:
    img = top_frame(noise, (3.0, 2.0, 1.5), (3.0, 2.0, 1.53))
    assert img.shape == (1024, 1280)
    assert img.dtype == np.uint8
    u, v = ring_centroid(img)
    assert (u, v) == (pytest.approx(639.5, abs=0.15), pytest.approx(511.5, abs=0.15))  # illumination bias
    shifted = top_frame(noise, (3.035, 1.9825, 1.5), (3.0, 2.0, 1.53))
    u2, v2 = ring_centroid(shifted)
    assert u2 - u == pytest.approx(10.0, abs=0.05)  # 35 um / 3.5 um per px, +x -> +u
    assert v2 - v == pytest.approx(-5.0, abs=0.05)  # +y -> +v


def test_levels_of_the_surfaces(noise: NoiseBank) -> None:
    # Looking at B with A far away: floor, hole, top surface.
    img = top_frame(noise, (30.0, 30.0, 1.5), (0.0, 0.0, 0.0))
    assert np.median(img[511 - 10 : 511 + 10, 639 - 10 : 639 + 10]) == pytest.approx(15, abs=3)  # hole
    ring = img[511 - 5 : 511 + 5, 639 + 250 : 639 + 260]  # 0.9 mm from the centre: floor
    assert np.median(ring) == pytest.approx(130, abs=12)


def sharpness(img: np.ndarray) -> float:
    g = np.diff(img.astype(float), axis=1)
    return float((g**2).mean())


def test_defocus_blurs(noise: NoiseBank) -> None:
    assert defocus_sigma_px(CFG.c1, 0.0) == 0.5
    assert defocus_sigma_px(CFG.c1, 20.0) == pytest.approx(1.5)
    assert defocus_sigma_px(CFG.c1, -70.0) == pytest.approx(5.5)
    assert defocus_sigma_px(CFG.c1, 5000.0) == 25.0
    focused = top_frame(noise, (3.0, 2.0, 1.5), (3.0, 2.0, 1.53))
    off = top_frame(noise, (3.0, 2.0, 1.5), (3.0, 2.0, 1.58))
    assert sharpness(focused) > sharpness(off) * 1.05


def test_stains_darken_the_ring(noise: NoiseBank) -> None:
    from devices.sim.trial import Stain

    stain = Stain(1.0, 0.0, 0.05)
    img = top_frame(noise, (3.0, 2.0, 1.5), (3.0, 2.0, 1.53), stains=[stain])
    u, v = 639.5 + 1.0 / 0.0035, 511.5
    assert img[round(v), round(u)] < 80
    assert img[round(v), round(u + 40)] > 160


@pytest.mark.parametrize("kind", ["c2", "c3"])
def test_side_view_edge_angle_is_atan_of_rotated_normal(kind: str, noise: NoiseBank) -> None:
    cfg = CFG.c2 if kind == "c2" else CFG.c3
    centre = np.array([0.0, 0.0, 0.06])
    view = SideView(cfg, kind, centre, CFG.parts, noise)
    b = Pose(np.array([0.05, -0.03, 0.01]), rot_y(1.2) @ rot_x(-0.8))
    img = view.render(b, FrameConditions(), np.random.default_rng(2)).astype(float)
    cols = np.arange(100, 1180)
    rows = np.array([np.interp(-120.0, -img[:, c], np.arange(img.shape[0])) for c in cols])
    slope, intercept = np.polyfit(cols, rows, 1)
    n = camera_rotation(cfg.beta_deg) @ b.normal
    lateral = n[0] if kind == "c2" else n[1]
    assert math.degrees(math.atan(slope)) == pytest.approx(math.degrees(math.atan(lateral / n[2])), abs=0.01)
    u0, v0, _ = view.edge_px_and_angle(b)
    assert slope * u0 + intercept == pytest.approx(v0, abs=0.1)


def test_camera_timing_sequence_and_faults() -> None:
    clock = SimClock()
    cam = SimCamera("c1", (4, 6), 3.5, 0.05, clock, lambda: np.zeros((4, 6), np.uint8))
    with pytest.raises(DeviceError, match="not_triggered"):
        cam.read_frame()
    cam.trigger()
    assert not cam.frame_ready()
    with pytest.raises(DeviceError) as info:
        cam.read_frame()
    assert info.value.code == "not_ready"
    clock.advance(0.05)
    assert cam.frame_ready()
    frame = cam.read_frame()
    assert (frame.seq, frame.t_ns, frame.camera, frame.um_per_px) == (0, 50_000_000, "c1", 3.5)
    assert not cam.frame_ready()
    cam.schedule_drop(0)
    cam.trigger()
    clock.advance(0.05)
    with pytest.raises(DeviceError) as info:
        cam.read_frame()
    assert info.value.code == "frame_lost"
    cam.trigger()
    clock.advance(0.05)
    assert cam.read_frame().seq == 2
    cam.schedule_dead(clock.now_ns())
    cam.trigger()
    clock.advance(0.05)
    with pytest.raises(DeviceError) as info:
        cam.read_frame()
    assert info.value.code == "camera_dead"
