"""J1 (eq 20) measured robustly (cell.j1_calibration): a least-squares fit over a cross of W5 tilts."""

from __future__ import annotations

import numpy as np
import pytest

from cell.j1_calibration import J1CalibrationError, J1Steps, edge_on_phis_deg, fit_j1, measure_j1, pattern_deg
from cell.procedures import move
from devices.clock import SimClock
from devices.sim import SimCell, SimConfig
from perception.attitude import view_attitudes_deg
from perception.calibration import rotation_from_angles

TRUE_J1 = np.array([[0.998, 0.025], [0.023, 1.001]])


def cross_data(steps: J1Steps, noise_deg: float = 0.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    theta = np.array(pattern_deg((0.3, -0.2), steps))
    phi = 90.0 + (theta - (0.3, -0.2)) @ TRUE_J1.T + np.random.default_rng(seed).normal(0.0, noise_deg, theta.shape)
    return theta, phi


def test_the_fit_recovers_j1_and_rejects_outliers() -> None:
    steps = J1Steps()
    theta, phi = cross_data(steps, noise_deg=0.005)
    phi[3, 0] += 0.3  # a frame set whose C2 edge locked on a burr
    phi[12, 1] -= 0.25
    fit = fit_j1(theta, phi, (0.3, -0.2), steps)
    assert fit.j1 == pytest.approx(TRUE_J1, abs=0.01)
    assert fit.rejected == (1, 1)
    assert max(fit.rms_deg) < 0.01
    assert fit.standard_error.max() < 0.005
    assert "rejected" in fit.summary()


def test_a_view_without_an_edge_at_some_points_still_fits() -> None:
    steps = J1Steps()
    theta, phi = cross_data(steps, noise_deg=0.002)
    phi[[0, 9], 1] = np.nan
    fit = fit_j1(theta, phi, (0.3, -0.2), steps)
    assert fit.points == (18, 16)
    assert fit.j1 == pytest.approx(TRUE_J1, abs=0.005)


@pytest.mark.parametrize(("noise_deg", "reason"), [(0.3, "poor_fit"), (0.15, "uncertain")])
def test_a_fit_the_points_do_not_support_is_refused(noise_deg: float, reason: str) -> None:
    steps = J1Steps(max_rms_deg=0.1 if reason == "poor_fit" else 1.0, reject_sigmas=100.0)
    theta, phi = cross_data(steps, noise_deg=noise_deg, seed=3)
    with pytest.raises(J1CalibrationError) as caught:
        fit_j1(theta, phi, (0.3, -0.2), steps)
    assert caught.value.reason == reason


def test_a_j1_far_from_its_design_value_is_refused() -> None:
    steps = J1Steps()
    theta = np.array(pattern_deg((0.0, 0.0), steps))
    phi = 90.0 + theta @ np.array([[1.0, 0.3], [0.0, 1.0]]).T  # a 17 deg cross term: not this machine
    with pytest.raises(J1CalibrationError) as caught:
        fit_j1(theta, phi, (0.0, 0.0), steps)
    assert caught.value.reason == "far_from_design"


def test_too_few_points_on_an_arm_is_refused() -> None:
    steps = J1Steps()
    theta, phi = cross_data(steps)
    phi[9:, 0] = np.nan  # C2 saw no edge on the theta_y arm
    with pytest.raises(J1CalibrationError) as caught:
        fit_j1(theta, phi, (0.3, -0.2), steps)
    assert caught.value.reason == "too_few_points"


def test_the_pattern_stays_within_w5s_travel() -> None:
    steps = J1Steps()
    points = np.array(pattern_deg((3.5, 0.0), steps))
    assert np.abs(points).max() + steps.approach_deg <= steps.travel_deg
    assert len(points) == 9 + 7  # theta_x = 3.5 + 1.5 and + 2 would leave the +-5 deg travel


def test_edge_on_is_where_the_normal_is_square_to_both_optic_axes() -> None:
    assert edge_on_phis_deg(np.eye(3), np.eye(3)) == pytest.approx((90.0, 90.0))
    cfg = SimConfig()
    r2, r3 = rotation_from_angles(*cfg.c2.beta_deg), rotation_from_angles(*cfg.c3.beta_deg)
    phi = edge_on_phis_deg(r2, r3)
    # The views' optic axes (C2 along its y, C3 along its x) both lie in the plane of the rim there.
    normal = np.cross(r2[1], r3[0])
    assert (r2 @ normal)[1] == pytest.approx(0.0, abs=1e-12)
    assert (r3 @ normal)[0] == pytest.approx(0.0, abs=1e-12)
    assert view_attitudes_deg(normal, r2, r3) == pytest.approx(phi)
    assert np.abs(np.array(phi) - 90.0).max() < 2.0  # the views look within ~1 deg of level


def true_j1(config: SimConfig, seed: int, step_deg: float = 1.0) -> np.ndarray:
    """The machine's J1 by truth: B's true normal through the cameras' true rotations, W5 moved +-step."""
    clock = SimClock()
    sim = SimCell(config, seed, clock)

    def phis() -> np.ndarray:
        sim.world.sync()
        return np.array(view_attitudes_deg(sim.world.b_pose().normal, sim._front.rotation, sim._side.rotation))

    start = sim.w5.position()
    columns = []
    for axis in ("theta_x", "theta_y"):
        move(sim.w5, clock, {axis: start[axis] + step_deg})
        plus = phis()
        move(sim.w5, clock, {axis: start[axis] - step_deg})
        columns.append((plus - phis()) / (2 * step_deg))
        move(sim.w5, clock, {axis: start[axis]})
    return np.column_stack(columns)


@pytest.mark.parametrize(("world", "seed", "tolerance"), [("paper", 0, 0.02), ("ideal", 2, 0.005)])
def test_measured_j1_holds_against_the_machines_true_j1(world: str, seed: int, tolerance: float) -> None:
    """On the paper world's side views (seed 0: the old +-0.4 deg steps were 0.045 off), and the ideal one."""
    config = SimConfig.model_validate({"world": world})
    clock = SimClock()
    sim = SimCell(config, seed, clock)
    start = sim.w5.position()
    r2, r3 = rotation_from_angles(*config.c2.beta_deg), rotation_from_angles(*config.c3.beta_deg)
    lines: list[str] = []
    fit = measure_j1(sim.devices, clock, centre_phi_deg=edge_on_phis_deg(r2, r3), progress=lines.append)
    assert np.abs(fit.j1 - true_j1(config, seed)).max() <= tolerance
    assert sim.w5.position() == pytest.approx(start, abs=1e-3)
    assert any("RMS residual" in line for line in lines)
