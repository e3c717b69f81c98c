"""A and its sucker in the front and side views (devices.sim.side_slab), and the focus stages W2, W3
(devices.sim.side_focus): the envelope of the tilted slab, the bow and roughness found along the chord, the
defocus of A's edges until the focus stage brings the focal plane to A, and frames without A unchanged."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from devices.clock import SimClock
from devices.protocols import Stage
from devices.sim.cell import SimCell
from devices.sim.config import PartsConfig, SimConfig
from devices.sim.frame_conditions import FrameConditions
from devices.sim.geometry import Pose, rot_x, rot_y
from devices.sim.part_tolerances import nominal_parts
from devices.sim.render import NoiseBank
from devices.sim.side_slab import SlabView, relative_profile
from devices.sim.side_view import SideView
from tests.perception.hover_scene import hover_scene

CFG = SimConfig()
CENTRE = np.array([0.0, 0.0, CFG.parts.b_counterbore_depth_mm])
PX_MM = CFG.c2.um_per_px / 1000.0
LEVEL_CAMERA = CFG.c2.model_copy(update={"beta_deg": (0.0, 0.0, 0.0)})


def level_slab(parts: PartsConfig | None = None) -> SlabView:
    """C2 looking straight along +y, A's parts as drawn."""
    return SlabView(nominal_parts(parts or CFG.parts), np.eye(3), 0, CENTRE, CFG.c2.shape, CFG.c2.um_per_px,
                    CFG.c2.blur_sigma_px)


@pytest.mark.parametrize("tilt_deg", [0.0, 0.7, -1.9])
def test_the_band_is_the_thickness_plus_the_envelope_of_the_tilt_toward_the_camera(tilt_deg: float) -> None:
    # Tilted about x (toward C2): the chord's ends differ in height, h = t cos a + 2 sin|a| sqrt(R^2 - s^2).
    slab = level_slab()
    a = Pose(CENTRE + np.array([0.05, 0.1, 0.25]), rot_x(tilt_deg))
    edges = slab.slab_edges(a, (0.0, 0.0), None)
    u_a = 639.5 + 0.05 / PX_MM
    r, t = CFG.parts.a_outer_radius_mm, CFG.parts.a_thickness_mm
    alpha = math.radians(tilt_deg)
    for col in (100, 300, 900, 1150):
        s = (col - u_a) * PX_MM
        expected = (t * math.cos(alpha) + 2.0 * abs(math.sin(alpha)) * math.sqrt(r * r - s * s)) / PX_MM
        assert edges.bottom_v_px[col] - edges.top_v_px[col] == pytest.approx(expected, abs=2e-3)
    assert edges.ends_u_px == pytest.approx((u_a - r / PX_MM, u_a + r / PX_MM), abs=0.05)


def test_a_tilt_across_the_view_slants_the_band_and_keeps_its_perpendicular_thickness() -> None:
    slab = level_slab()
    a = Pose(CENTRE + np.array([0.0, 0.0, 0.25]), rot_y(1.2))
    edges = slab.slab_edges(a, (0.0, 0.0), None)
    cols = np.arange(150, 1130)
    slope = np.polyfit(cols, edges.top_v_px[cols], 1)[0]
    assert slope == pytest.approx(math.tan(math.radians(1.2)), rel=1e-3)
    vertical = float(np.mean(edges.bottom_v_px[cols] - edges.top_v_px[cols]))
    assert vertical * math.cos(math.atan(slope)) * PX_MM == pytest.approx(CFG.parts.a_thickness_mm, rel=1e-4)


def test_a_domed_face_seen_edge_on_rises_above_its_rim_and_not_when_tilted() -> None:
    # The bow lifts the upper face's middle by bow (1 - s^2/R^2): edge-on, the silhouette shows it; tilted by
    # a degree, the chord's higher end (on the rim, where the bow is 0) forms the edge.
    parts = dataclasses.replace(nominal_parts(CFG.parts), a_bow_um=1.0)
    flat, domed = nominal_parts(CFG.parts), parts
    s_mm, r = 0.6, CFG.parts.a_outer_radius_mm
    for tilt_deg, lift_um in ((0.0, 1.0 * (1.0 - (s_mm / r) ** 2)), (1.0, 0.0)):
        m = rot_x(tilt_deg)
        top_flat = relative_profile(flat, m, 0, PX_MM).top_mm
        profile = relative_profile(domed, m, 0, PX_MM)
        k = int(np.argmin(np.abs(profile.s_mm - s_mm)))
        assert (profile.top_mm[k] - top_flat[k]) * 1000.0 == pytest.approx(lift_um, abs=0.01)


def test_a_frame_without_a_in_the_field_is_unchanged_to_the_bit() -> None:
    # A far above the frame (its start height), the sucker above it: not one pixel of B's frame moves.
    noise = NoiseBank(np.random.default_rng(1), CFG.c2.shape)
    cell = SimCell(CFG, 3, SimClock())
    view = SideView(CFG.c2, "c2", CENTRE, CFG.parts, noise, None, cell.as_made)
    b = Pose(np.zeros(3), rot_x(0.5))
    a = Pose(np.array([0.2, 0.0, 1.45]), rot_x(1.0))
    sucker = Pose(a.origin_mm + np.array([0.0, 0.0, 0.03]), np.eye(3))
    plain = view.render(b, FrameConditions(), np.random.default_rng(2))
    with_a = view.render(b, FrameConditions(), np.random.default_rng(2), a=a, sucker=sucker)
    np.testing.assert_array_equal(plain, with_a)


def test_the_sucker_darkens_its_columns_above_a_and_not_beside_it() -> None:
    noise = NoiseBank(np.random.default_rng(1), CFG.c2.shape)
    view = SideView(LEVEL_CAMERA.model_copy(update={"noise_sigma_levels": 0.0, "illumination_gradient": 0.0}),
                    "c2", CENTRE, CFG.parts, noise, None, nominal_parts(CFG.parts))
    a = Pose(CENTRE + np.array([0.0, 0.0, 0.25]), np.eye(3))
    sucker = Pose(a.origin_mm + np.array([0.0, 0.0, CFG.parts.a_thickness_mm]), np.eye(3))
    img = view.render(Pose(np.zeros(3), np.eye(3)), FrameConditions(), np.random.default_rng(0), a=a, sucker=sucker)
    half_px = CFG.parts.sucker_outer_radius_mm / PX_MM
    row = 200  # 0.78 mm above A
    assert img[row, int(639.5 - half_px + 5):int(639.5 + half_px - 5)].max() <= CFG.c2.body_level + 1
    assert img[row, int(639.5 + half_px + 5)] >= CFG.c2.background_level - 1
    band_row = int(round(511.5 - (0.25 + 0.5 * CFG.parts.a_thickness_mm) / PX_MM))
    assert img[band_row, 100] <= CFG.c2.body_level + 1  # A's band beside the sucker


def test_a_is_blurred_until_the_focus_stage_brings_the_focal_plane_to_it() -> None:
    scene = hover_scene(2)
    cell = scene.cell
    view = cell._front  # the renderer's own truth: A's edges as drawn
    a, b = cell.world.seen_poses("c2")
    autofocus = cell.w2.position()["y"]
    assert abs(autofocus) > 3.0  # B's edge-forming rim point, ~4 mm from B's mid-plane
    blurred = view.slab_edges(a, b=b)
    assert np.nanmin(blurred.top_sigma_px) > 5.0
    depth = float((view.rotation @ (a.origin_mm - CENTRE))[1])
    t0 = scene.clock.now_ns()
    cell.w2.move_to({"y": depth})
    scene.settle()
    travel_s = (scene.clock.now_ns() - t0) / 1e9
    assert travel_s == pytest.approx(abs(depth - autofocus) / CFG.c2.focus_stage.speed_per_s, abs=0.11)
    sharp = view.slab_edges(a, focus_mm=cell.w2.focus_mm())
    # Beside the sucker the chord's ends lie within 1.2 mm of A's centre, about the lens's depth of field.
    u_a = 639.5 + float((view.rotation @ (a.origin_mm - CENTRE))[0]) / PX_MM
    beside = np.abs(np.arange(CFG.c2.shape[1]) - u_a) > CFG.parts.sucker_outer_radius_mm / PX_MM
    assert np.nanmax(sharp.top_sigma_px[beside]) < 2.0
    assert np.nanmax(sharp.bottom_sigma_px[beside]) < 2.0


def test_the_focus_stages_are_stages_in_the_cells_extras() -> None:
    cell = SimCell(CFG, 0, SimClock())
    for name, axis in (("w2", "y"), ("w3", "x")):
        stage = cell.devices.extras[name]
        assert isinstance(stage, Stage)
        assert stage.axes == (axis,)
        assert stage.focus_mm() is None  # the lens's own focusing holds it until the first command
        assert stage.target() == stage.position()


def test_the_ideal_world_has_no_defocus_and_its_focus_stage_starts_on_the_mid_plane() -> None:
    scene = hover_scene(2, "ideal")
    a, b = scene.cell.world.seen_poses("c2")
    assert scene.cell.w2.position() == {"y": 0.0}
    edges = scene.cell._front.slab_edges(a, b=b)
    assert np.nanmax(edges.top_sigma_px) == CFG.c2.blur_sigma_px
