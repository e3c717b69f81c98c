"""The side views' error source (side_views): B's silhouette from its true rim, burrs fixed to B, defocus
per column, and the ideal world's frames unchanged."""

import hashlib
import math

import numpy as np
import pytest

from devices.clock import SimClock
from devices.sim.cell import SimCell
from devices.sim.config import SimConfig
from devices.sim.error_budget import SideViewErrors
from devices.sim.frame_conditions import FrameConditions
from devices.sim.geometry import Pose, rot_x, rot_y, rot_z
from devices.sim.render import NoiseBank
from devices.sim.side_edge import Rim, SideEdge, draw_side_edge
from devices.sim.side_view import SideView

CFG = SimConfig()
TOP_MM = CFG.parts.b_counterbore_depth_mm
CENTRE = np.array([0.0, 0.0, TOP_MM])  # the view centre: B's nominal top centre, B's floor at the origin
LEVEL_CAMERA = CFG.c2.model_copy(update={"beta_deg": (0.0, 0.0, 0.0), "blur_sigma_px": 0.05})


@pytest.fixture(scope="module")
def noise() -> NoiseBank:
    return NoiseBank(np.random.default_rng(0), CFG.c2.shape)


def flat_rim(chamfer_mm: float = 0.01, bump_at_rad: float | None = None) -> Rim:
    angles = np.arange(8192) * (2.0 * math.pi / 8192)
    height = np.zeros(angles.size)
    if bump_at_rad is not None:  # a 5 um high, ~60 um long burr
        d = np.angle(np.exp(1j * (angles - bump_at_rad)))
        height = 0.005 * np.exp(-0.5 * (d * 4.0 / 0.015) ** 2)
    return Rim(chamfer_mm, angles, height, 0 if bump_at_rad is None else 1)


def sharp_edge(rim: Rim) -> SideEdge:
    return SideEdge(rim, depth_of_field_mm=1.0, blur_px_per_mm=0.0)


def test_silhouette_is_the_highest_rim_point_of_each_column(noise: NoiseBank) -> None:
    # Brute force: project many points of B's top rim circle and keep the highest one per column.
    rim = flat_rim(chamfer_mm=0.012)
    view = SideView(CFG.c2.model_copy(update={"blur_sigma_px": 0.05}), "c2", CENTRE, CFG.parts, noise,
                    sharp_edge(rim))
    b = Pose(np.array([0.07, -0.05, 0.004]), rot_y(1.3) @ rot_x(-1.7))
    profile = view.edge_profile(b)
    radius = CFG.parts.b_outer_radius_mm - 0.012
    theta = np.linspace(0.0, 2.0 * math.pi, 2_000_000, endpoint=False)
    local = np.stack([radius * np.cos(theta), radius * np.sin(theta), np.full_like(theta, TOP_MM)], axis=1)
    q = (b.to_world(local) - CENTRE) @ view.rotation.T
    u = 639.5 + q[:, 0] / 0.0025
    v = 511.5 - q[:, 2] / 0.0025
    for col in (0, 200, 640, 1000, 1279):
        near = np.abs(u - col) < 0.01
        assert profile.v_px[col] == pytest.approx(v[near].min(), abs=0.02)


@pytest.mark.parametrize("tilt_deg", [2.0, -2.0])
def test_a_tilt_toward_or_away_from_the_camera_curves_the_edge(tilt_deg: float, noise: NoiseBank) -> None:
    # Level camera, B tilted about x: the front view (along +y) sees half an ellipse, the higher rim (+y,
    # the far side, for a positive tilt) forming it, its top row at B's centre column.
    view = SideView(LEVEL_CAMERA, "c2", CENTRE, CFG.parts, noise, sharp_edge(flat_rim()))
    b = Pose(np.zeros(3), rot_x(tilt_deg))
    profile = view.edge_profile(b)
    radius = CFG.parts.b_outer_radius_mm - 0.01
    s = (np.arange(1280) - 639.5) * 0.0025
    lift = np.sqrt(radius**2 - s**2) * math.sin(math.radians(abs(tilt_deg)))
    expected_v = 511.5 - (TOP_MM * math.cos(math.radians(tilt_deg)) - TOP_MM + lift) / 0.0025
    np.testing.assert_allclose(profile.v_px, expected_v, atol=0.05)
    sag_px = profile.v_px[0] - profile.v_px[639]
    assert sag_px > 4.0  # ~11 um lower at the field's ends than in its middle
    assert np.all(np.sign(profile.depth_mm) == np.sign(tilt_deg))


def test_defocus_grows_with_the_depth_of_the_rim_point_forming_the_edge(noise: NoiseBank) -> None:
    edge = SideEdge(flat_rim(), depth_of_field_mm=1.0, blur_px_per_mm=4.0)
    cam = LEVEL_CAMERA.model_copy(update={"blur_sigma_px": 1.0})
    profile = SideView(cam, "c2", CENTRE, CFG.parts, noise, edge).edge_profile(Pose(np.zeros(3), rot_x(1.0)))
    radius = CFG.parts.b_outer_radius_mm - 0.01
    s = (np.arange(1280) - 639.5) * 0.0025
    c, sn = math.cos(math.radians(1.0)), math.sin(math.radians(1.0))
    depth = np.sqrt(radius**2 - s**2) * c - TOP_MM * sn  # the far rim point, tilted up by 1 deg
    np.testing.assert_allclose(profile.depth_mm, depth, atol=1e-6)
    np.testing.assert_allclose(profile.sigma_px, 1.0 + 4.0 * (depth - 1.0), atol=1e-5)
    refocused = SideEdge(edge.rim, 1.0, 4.0, focus_depth_mm=3.8)
    sharp = SideView(cam, "c2", CENTRE, CFG.parts, noise, refocused).edge_profile(Pose(np.zeros(3), rot_x(1.0)))
    assert np.all(sharp.sigma_px == 1.0)  # every edge point within 1 mm of a focal plane 3.8 mm deep


@pytest.mark.parametrize("tilt_deg", [1.0, -1.0])
def test_the_autofocus_follows_the_rim_that_forms_the_edge_whichever_side_it_is(tilt_deg: float,
                                                                                  noise: NoiseBank) -> None:
    edge = SideEdge(flat_rim(), depth_of_field_mm=1.0, blur_px_per_mm=4.0, focus_on_edge=True)
    cam = LEVEL_CAMERA.model_copy(update={"blur_sigma_px": 1.0})
    profile = SideView(cam, "c2", CENTRE, CFG.parts, noise, edge).edge_profile(Pose(np.zeros(3), rot_x(tilt_deg)))
    # The far rim (tilt up) or the near one (tilt down) forms the edge, ~4 mm from the mid-plane; in focus
    # across the field (its depth changes by 0.3 mm from the centre to the sides of the 3.2 mm field).
    assert abs(float(np.median(profile.depth_mm))) > 3.5
    assert np.all(profile.sigma_px == 1.0)


def test_burrs_are_fixed_to_b(noise: NoiseBank) -> None:
    # A burr at rim angle 90 deg (B's local +y): B tilted so that its far (+y) rim forms the edge; turning B
    # about its own axis carries the burr to the column under the turned rim point.
    view = SideView(LEVEL_CAMERA, "c2", CENTRE, CFG.parts, noise, sharp_edge(flat_rim(bump_at_rad=math.pi / 2)))
    plain = SideView(LEVEL_CAMERA, "c2", CENTRE, CFG.parts, noise, sharp_edge(flat_rim()))
    radius = CFG.parts.b_outer_radius_mm - 0.01
    for turn_deg in (0.0, 10.0, -15.0):
        b = Pose(np.zeros(3), rot_x(2.0) @ rot_z(turn_deg))
        lift = plain.edge_profile(b).v_px - view.edge_profile(b).v_px
        rim_point = b.to_world(np.array([0.0, radius, TOP_MM]))
        col = 639.5 + (rim_point[0] - CENTRE[0]) / 0.0025
        assert float(np.argmax(lift)) == pytest.approx(col, abs=1.5)
        assert lift.max() == pytest.approx(0.005 * math.cos(math.radians(2.0)) / 0.0025, rel=0.05)


def test_the_rim_draws_follow_the_table() -> None:
    table = SideViewErrors()
    edge = draw_side_edge(4.0, table, np.random.default_rng(3))
    rim = edge.rim
    assert 0.005 <= rim.chamfer_mm <= 0.015
    rim_mm = 2.0 * math.pi * (4.0 - rim.chamfer_mm)
    assert 10 <= rim.burr_count <= 45  # Poisson(1 per mm * 25 mm)
    assert rim.height_mm.max() <= (table.burr_height_um + 5 * table.roughness_sigma_um) / 1000.0
    smooth = draw_side_edge(4.0, table.model_copy(update={"burr_height_um": 0.0}), np.random.default_rng(3))
    rough_um = smooth.rim.height_mm * 1000.0
    assert rough_um.std() == pytest.approx(0.8, rel=0.15)
    step_um = rim_mm * 1000.0 / rough_um.size
    lag = round(15.0 / step_um)  # one correlation length: exp(-1/2) for a Gaussian autocorrelation
    corr = float(np.mean(rough_um * np.roll(rough_um, lag)) / np.mean(rough_um * rough_um))
    assert corr == pytest.approx(math.exp(-0.5), abs=0.1)
    again = draw_side_edge(4.0, table, np.random.default_rng(3))
    np.testing.assert_array_equal(again.rim.height_mm, rim.height_mm)


def test_the_ideal_world_frames_are_as_before() -> None:
    # Pinned: the side frames of seed 1 in the ideal world, as rendered before the side-view errors existed.
    cell = SimCell(SimConfig(world="ideal"), 1, SimClock())
    digests = {name: hashlib.sha256(cell._render_side(name).tobytes()).hexdigest()[:16] for name in ("c2", "c3")}
    assert digests == {"c2": "84bc90f50e2ca217", "c3": "16c0f7ea619f533d"}


def test_the_source_off_changes_nothing_and_on_changes_only_the_side_frames() -> None:
    off = SimCell(SimConfig(error_sources=()), 1, SimClock())
    ideal = SimCell(SimConfig(world="ideal"), 1, SimClock())
    on = SimCell(SimConfig(error_sources=("side_views",)), 1, SimClock())
    assert off._front._edge is None
    assert on._front._edge is on._side._edge
    for name in ("c2", "c3"):
        frame = ideal._render_side(name)
        np.testing.assert_array_equal(off._render_side(name), frame)
        assert not np.array_equal(on._render_side(name), frame)
    np.testing.assert_array_equal(on._render_c1(), ideal._render_c1())
    for name in ("c1", "c2", "c3"):  # the cameras' own streams drew the same
        assert on._camera_rng[name].bit_generator.state == ideal._camera_rng[name].bit_generator.state
    np.testing.assert_array_equal(on.trial.b_rotation, ideal.trial.b_rotation)


def test_the_paper_edge_is_near_the_true_angle_and_the_ball_scene_unchanged(noise: NoiseBank) -> None:
    cell = SimCell(SimConfig(error_sources=("side_views",)), 4, SimClock())
    b = cell.world.b_pose()
    for view in (cell._front, cell._side):
        profile = view.edge_profile(b)
        _, _, angle = view.edge_px_and_angle(b)
        slope = np.polyfit(np.arange(1280), profile.v_px, 1)[0]
        assert math.degrees(math.atan(slope)) == pytest.approx(math.degrees(angle), abs=0.5)
        assert np.all(profile.sigma_px >= CFG.c2.blur_sigma_px)
    ideal = SimCell(SimConfig(world="ideal"), 4, SimClock())
    cond, centre = FrameConditions(), np.array([0.1, 0.2, 0.3])
    np.testing.assert_array_equal(cell._front.render_ball(centre, 0.5, 40.0, cond, np.random.default_rng(1)),
                                  ideal._front.render_ball(centre, 0.5, 40.0, cond, np.random.default_rng(1)))
