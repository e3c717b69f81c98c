"""The telecentric calibration of C2 and C3 on the ball scene (paper eqs 8-19, section V.A)."""

import json
from importlib import resources

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cell.telecentric_routine import (
    VIEW_AXES,
    BallCalibrationError,
    BallCalibrationSteps,
    SideViewCalibration,
    calibrate_views,
    grid_targets,
    solve_view,
    view_pixel_um,
)
from devices.clock import SimClock
from devices.sim import SimCell, SimConfig
from devices.sim.config import SideCameraConfig
from devices.sim.render import NoiseBank
from devices.sim.views import SideView, camera_rotation

CFG = SimConfig()
TOL_DEG = 0.03


def side_view(kind: str, beta_deg: tuple[float, float, float]) -> SideView:
    cfg = SideCameraConfig(beta_deg=beta_deg)
    return SideView(cfg, kind, np.array([0.0, 0.0, 0.06]), CFG.parts,  # type: ignore[arg-type]
                    NoiseBank(np.random.default_rng(0), (16, 16)))


def test_view_axes_are_proper_rotations() -> None:
    for P in VIEW_AXES.values():
        assert np.allclose(P @ P.T, np.eye(3))
        assert np.linalg.det(P) == pytest.approx(1.0)


@pytest.mark.parametrize("kind", ["c2", "c3"])
@pytest.mark.parametrize("beta", [(0.92, 0.048, -1.13), (0.16, 1.15, 0.95), (-2.0, 1.5, 3.0), (0.0, 0.0, 0.0)])
def test_solve_view_inverts_the_simulators_projection(kind: str, beta: tuple[float, float, float]) -> None:
    view = side_view(kind, beta)
    world = np.random.default_rng(1).uniform(-0.5, 0.5, (15, 3)) + np.array([0.3, -0.2, 0.1])
    image = np.array([view.project_px(p) for p in world])
    got, fit = solve_view(kind, world, image, 400.0)  # type: ignore[arg-type]
    assert got == pytest.approx(beta, abs=1e-9)
    assert fit.rms_px < 1e-9
    # The solver works on N = P R P^T: near the identity for the small true angles.
    assert np.abs(fit.beta_deg).max() < np.abs(beta).max() + 0.1
    # The sign convention is the simulator's: R = Rz(bz) Ry(by) Rx(bx), as scipy's intrinsic "ZYX".
    bz, by, bx = Rotation.from_matrix(camera_rotation(beta)).as_euler("ZYX", degrees=True)
    assert got == pytest.approx((bx, by, bz), abs=1e-9)


def test_grid_is_three_dimensional_and_visits_every_point_once() -> None:
    steps = BallCalibrationSteps()
    targets = grid_targets(steps)
    points = np.array([[t["x"], t["y"], t["z"]] for t in targets])
    assert len(points) == 27
    assert len({tuple(p) for p in points}) == 27
    assert np.linalg.matrix_rank(points - points.mean(axis=0)) == 3  # not coplanar
    assert np.abs(points - np.array(steps.w1_centre_mm)).max() == pytest.approx(0.7)


@pytest.mark.parametrize("kind", ["c2", "c3"])
@pytest.mark.parametrize("um_per_px", [2.2, 2.5, 2.8])
def test_view_pixel_um_inverts_the_simulators_projection(kind: str, um_per_px: float) -> None:
    view = SideView(SideCameraConfig(beta_deg=(0.92, 0.048, -1.13), um_per_px=um_per_px),
                    kind,  # type: ignore[arg-type]
                    np.array([0.0, 0.0, 0.06]), CFG.parts, NoiseBank(np.random.default_rng(0), (16, 16)))
    world = np.array([[t["x"], t["y"], t["z"]] for t in grid_targets(BallCalibrationSteps())]) - [3.0, 2.0, 1.5]
    image = np.array([view.project_px(p) for p in world])
    got, anisotropy = view_pixel_um(world, image)
    assert got == pytest.approx(um_per_px, rel=1e-12)
    assert anisotropy < 1e-12


def test_view_pixel_um_sees_non_square_pixels() -> None:
    world = np.random.default_rng(2).uniform(-0.5, 0.5, (27, 3))
    image = world[:, [0, 2]] * np.array([400.0, -404.0]) + 600.0  # the v axis 1 % finer than the u axis
    _, anisotropy = view_pixel_um(world, image)
    assert anisotropy == pytest.approx(0.01, rel=0.01)


@pytest.fixture(scope="module")
def default_run() -> tuple[tuple, tuple, list[str], SimCell, dict[str, float], SideViewCalibration]:
    clock = SimClock()
    sim = SimCell(CFG, 0, clock)
    start = sim.w1.position()
    lines: list[str] = []
    views = calibrate_views(sim, clock, progress=lines.append)
    return views.beta_c2_deg, views.beta_c3_deg, lines, sim, start, views


def test_recovers_the_true_rotations_on_the_ideal_world() -> None:
    # The ideal world's W1 moves along its own axes exactly; in the paper world its straightness and
    # crosstalk turn them by up to ~0.06 deg, and the routine measures the cameras against W1's axes as they
    # move (test_the_rotations_are_the_cameras_against_w1s_moving_axes checks that).
    clock = SimClock()
    lines: list[str] = []
    views = calibrate_views(SimCell(SimConfig(world="ideal"), 0, clock), clock, progress=lines.append)
    assert views.beta_c2_deg == pytest.approx(CFG.c2.beta_deg, abs=TOL_DEG)
    assert views.beta_c3_deg == pytest.approx(CFG.c3.beta_deg, abs=TOL_DEG)
    assert any("27 W1 positions" in line for line in lines)
    assert any(line.strip().startswith("c2:") and "beta = " in line for line in lines)
    assert any(line.strip().startswith("c3:") and "beta = " in line for line in lines)


def test_measures_the_views_pixel_sizes_on_the_default_sim(default_run) -> None:
    *_, views = default_run
    assert views.c2_um_per_px == pytest.approx(CFG.c2.um_per_px, rel=1e-3)
    assert views.c3_um_per_px == pytest.approx(CFG.c3.um_per_px, rel=1e-3)


@pytest.mark.parametrize(("c2_um_per_px", "c3_um_per_px"), [(2.3, 2.7), (2.7, 2.3)])
def test_pixel_sizes_off_their_design_value_are_measured(c2_um_per_px: float, c3_um_per_px: float) -> None:
    config = SimConfig.model_validate({"world": "ideal", "c2": {"um_per_px": c2_um_per_px},
                                       "c3": {"um_per_px": c3_um_per_px, "beta_deg": CFG.c3.beta_deg}})
    clock = SimClock()
    views = calibrate_views(SimCell(config, 4, clock), clock)
    assert BallCalibrationSteps().design_um_per_px == 2.5  # the routine started from the design value
    assert views.c2_um_per_px == pytest.approx(c2_um_per_px, rel=1e-3)
    assert views.c3_um_per_px == pytest.approx(c3_um_per_px, rel=1e-3)
    assert views.beta_c2_deg == pytest.approx(CFG.c2.beta_deg, abs=TOL_DEG)
    assert views.beta_c3_deg == pytest.approx(CFG.c3.beta_deg, abs=TOL_DEG)


def test_a_pixel_size_far_from_its_design_value_is_refused() -> None:
    config = SimConfig.model_validate({"world": "ideal"})
    clock = SimClock()
    with pytest.raises(BallCalibrationError) as caught:  # the cell's 2.5 um/px against a design of 2.9
        calibrate_views(SimCell(config, 4, clock), clock, steps=BallCalibrationSteps(design_um_per_px=2.9))
    assert caught.value.reason in ("pixel_far_from_design", "too_few_ball_points")


def test_leaves_the_scene_off_and_w1_where_it_was(default_run) -> None:
    _, _, _, sim, start, _ = default_run
    assert not sim.ball_scene
    assert sim.w1.position() == pytest.approx(start, abs=1e-4)  # to the command resolution


def test_shipped_calibration_holds_what_the_routine_measures(default_run) -> None:
    b2, b3, *_, views = default_run
    shipped = json.loads(resources.files("cell").joinpath("data", "calibration_default.json").read_text())
    assert shipped["beta_c2_deg"] == pytest.approx(b2, abs=1e-6)
    assert shipped["beta_c3_deg"] == pytest.approx(b3, abs=1e-6)
    assert shipped["c2_um_per_px"] == pytest.approx(views.c2_um_per_px, rel=1e-9)
    assert shipped["c3_um_per_px"] == pytest.approx(views.c3_um_per_px, rel=1e-9)


def test_unknown_mount_offset_is_absorbed() -> None:
    config = SimConfig.model_validate({"world": "ideal", "ball": {"mount_offset_mm": (-2.88, -2.09, -1.35)}})
    clock = SimClock()
    views = calibrate_views(SimCell(config, 1, clock), clock)
    assert views.beta_c2_deg == pytest.approx(CFG.c2.beta_deg, abs=TOL_DEG)
    assert views.beta_c3_deg == pytest.approx(CFG.c3.beta_deg, abs=TOL_DEG)


def test_no_ball_in_view_fails_and_switches_the_scene_off() -> None:
    config = SimConfig.model_validate({"ball": {"mount_offset_mm": (-3.0, -2.0, 1.53)}})  # 3 mm too high
    clock = SimClock()
    sim = SimCell(config, 2, clock)
    with pytest.raises(BallCalibrationError) as caught:
        calibrate_views(sim, clock, steps=BallCalibrationSteps(levels=2))
    assert caught.value.reason == "too_few_ball_points"
    assert not sim.ball_scene


def rotations_against_w1s_axes(sim: SimCell, steps: BallCalibrationSteps) -> tuple[tuple, tuple]:
    """Truth: each view's rotation against W1's as-built axes. The motion source's straightness/crosstalk
    moves W1's true position by up to 1 um per mm of another axis's travel: a linear map of the reported
    position, whose rotation part (up to ~0.06 deg) no ball scene can tell from the camera's own rotation.
    It is what the controller needs (A's normal is measured along the same W1 axes). The ball's images of
    the grid's true positions, fitted against the reported ones, give it."""
    motion = sim.w1._motion
    axes = ("x", "y", "z")
    crosstalk = np.array([[motion.crosstalk(a, b) if (motion and a != b) else 0.0 for b in axes] for a in axes])
    start = np.array([sim.w1.position()[a] for a in axes])
    reported = np.array([[t[a] for a in axes] for t in grid_targets(steps)])
    true = reported + (reported - start) @ crosstalk.T + np.asarray(sim.config.ball.mount_offset_mm)
    out = []
    for kind, view in (("c2", sim._front), ("c3", sim._side)):
        image = np.array([view.project_px(p) for p in true])
        out.append(solve_view(kind, reported, image, 400.0)[0])  # type: ignore[arg-type]
    return out[0], out[1]


@pytest.mark.parametrize("seed", [0, 1])
def test_rotations_against_w1s_as_built_axes_on_the_paper_world(seed: int) -> None:
    """On the paper world the routine measures each view against W1's axes as they move, to TOL_DEG (seeds
    0 and 1 are 0.058 and 0.062 deg from the views' rotations against the world: W1's crosstalk, see
    test_recovers_the_true_rotations_on_the_default_sim)."""
    clock = SimClock()
    sim = SimCell(CFG, seed, clock)
    want_c2, want_c3 = rotations_against_w1s_axes(sim, BallCalibrationSteps())
    lines: list[str] = []
    views = calibrate_views(sim, clock, progress=lines.append)
    assert views.beta_c2_deg == pytest.approx(want_c2, abs=TOL_DEG)
    assert views.beta_c3_deg == pytest.approx(want_c3, abs=TOL_DEG)
    assert any("rejected" in line for line in lines)
