"""The ball-scene calibration measures the side views' rotations whatever convention they were mounted in
(docs/rotation_convention.md): scenes whose cameras are rotated by eq (12) of the configured angles, by its
transpose, or by the paper's printed reading of them, are each measured as that matrix, the record says
which reading its betas are in, and the attitude targets then agree with the truth."""

import math

import numpy as np
import pytest

from cell.calibration import calibrate_cell
from cell.config import CellConfig
from cell.preparation import preparation_of
from cell.telecentric_routine import BallCalibrationSteps, SideViewCalibration, calibrate_views
from devices.clock import SimClock
from devices.sim import SimCell, SimConfig
from perception.attitude import view_attitudes_deg
from perception.calibration import CellCalibration
from perception.rotation import RotationReading, rotation_for_reading, rotation_from_angles

CFG = SimConfig(world="ideal")
BETAS = {"c2": CFG.c2.beta_deg, "c3": CFG.c3.beta_deg}  # the paper's published angles
TOL_DEG = 0.03  # the routine's accuracy on the ideal world (tests/cell/test_telecentric_routine.py)


def mounted(beta: tuple[float, float, float], convention: str) -> np.ndarray:
    """The camera rotation a scene is rendered with: the configured angles under `convention`."""
    if convention == "eq12_transposed":
        return rotation_from_angles(*beta).T
    return rotation_for_reading(beta, convention)  # type: ignore[arg-type]


def scene(convention: str, seed: int = 0) -> tuple[SimCell, SimClock, dict[str, np.ndarray]]:
    """An ideal-world cell whose C2 and C3 are rotated by the configured angles under `convention` (the
    simulator's own is eq12; the others replace its views' rotations, the rendering is unchanged)."""
    clock = SimClock()
    sim = SimCell(CFG, seed, clock)
    truth = {view: mounted(BETAS[view], convention) for view in ("c2", "c3")}
    sim._front.rotation = truth["c2"]
    sim._side.rotation = truth["c3"]
    return sim, clock, truth


def angle_between_deg(a: np.ndarray, b: np.ndarray) -> float:
    """The rotation angle (deg) of a^T b."""
    return math.degrees(math.acos(max(-1.0, min(1.0, (float(np.trace(a.T @ b)) - 1.0) / 2.0))))


def normals() -> list[np.ndarray]:
    """A's normals over its placement range (tilts up to 1.5 deg per axis) and the paper's example."""
    out = [np.array([0.03290393, 0.0343141, 0.9988693])]
    for tx, ty in [(0.0, 0.0), (1.5, 0.0), (0.0, -1.5), (1.5, 1.5), (-1.5, 1.0)]:
        out.append(rotation_from_angles(tx, ty, 0.0) @ np.array([0.0, 0.0, 1.0]))
    return out


CONVENTIONS = ["eq12", "eq12_transposed", "paper_printed"]


@pytest.fixture(scope="module", params=CONVENTIONS)
def calibrated(request) -> tuple[str, dict[str, np.ndarray], SideViewCalibration]:
    sim, clock, truth = scene(request.param)
    return request.param, truth, calibrate_views(sim, clock)


def test_each_scene_is_measured_as_its_own_rotation(calibrated) -> None:
    convention, truth, views = calibrated
    assert views.rotation_reading == "eq12"
    for view, R in (("c2", views.R_c2_w1), ("c3", views.R_c3_w1)):
        assert angle_between_deg(R, truth[view]) < TOL_DEG
        # ... and not as another reading of the same angles: those are 2.9 deg (C2) and 3.0 deg (C3) away
        # (eq12 against the others), or 0.02 deg (eq12_transposed against paper_printed: second order).
        for other in CONVENTIONS:
            gap = angle_between_deg(truth[view], mounted(BETAS[view], other))
            if gap > 1.0:
                assert angle_between_deg(R, mounted(BETAS[view], other)) > gap - TOL_DEG


def test_the_attitude_targets_agree_with_the_truth(calibrated) -> None:
    convention, truth, views = calibrated
    for n in normals():
        got = view_attitudes_deg(n, views.R_c2_w1, views.R_c3_w1)
        want = view_attitudes_deg(n, truth["c2"], truth["c3"])
        assert got == pytest.approx(want, abs=0.02)
        if convention != "eq12":  # assuming eq12 of the configured angles would miss them by 0.1-0.4 deg
            assumed = view_attitudes_deg(n, rotation_from_angles(*BETAS["c2"]), rotation_from_angles(*BETAS["c3"]))
            assert np.abs(np.subtract(assumed, want)).max() > 0.1


@pytest.mark.parametrize("convention", ["eq12", "paper_printed"])
def test_the_betas_come_back_in_the_reading_asked_for(convention: RotationReading) -> None:
    """On a scene mounted in reading X, betas written in reading X are the configured angles; in the other
    they are their negatives (to first order): the same matrix either way."""
    other: RotationReading = "paper_printed" if convention == "eq12" else "eq12"
    sim, clock, truth = scene(convention, seed=1)
    views = calibrate_views(sim, clock, steps=BallCalibrationSteps(rotation_reading=convention))
    assert views.rotation_reading == convention
    assert views.beta_c2_deg == pytest.approx(BETAS["c2"], abs=TOL_DEG)
    assert views.beta_c3_deg == pytest.approx(BETAS["c3"], abs=TOL_DEG)
    b2, b3 = views.beta_c2_deg, views.beta_c3_deg
    relabelled = SideViewCalibration((-b2[0], -b2[1], -b2[2]), (-b3[0], -b3[1], -b3[2]), views.c2_um_per_px,
                                     views.c3_um_per_px, other)
    np.testing.assert_allclose(relabelled.R_c2_w1, views.R_c2_w1, atol=1e-15)
    np.testing.assert_allclose(relabelled.R_c3_w1, views.R_c3_w1, atol=1e-15)


def test_a_cell_calibrated_in_the_paper_printed_reading_records_it() -> None:
    """The whole calibration on a scene mounted in the paper's printed reading, written in that reading: the
    record carries it, survives its JSON, rebuilds the measured rotations, and its J1 (measured about the
    pose where the measured rotations put B's rim edge-on) is as near the identity as on the default cell."""
    sim, clock, truth = scene("paper_printed")
    config = CellConfig.model_validate({"sim": {"world": "ideal"}})
    views = calibrate_views(sim, clock, steps=BallCalibrationSteps(rotation_reading="paper_printed"))
    cal = calibrate_cell(sim.devices, clock, preparation_of(sim), config.process, views, source="test")
    assert cal.rotation_reading == "paper_printed"
    again = CellCalibration.from_json(cal.to_json())
    assert again == cal
    assert angle_between_deg(again.R_c2_w1, truth["c2"]) < TOL_DEG
    assert angle_between_deg(again.R_c3_w1, truth["c3"]) < TOL_DEG
    assert again.beta_c2_deg == pytest.approx(BETAS["c2"], abs=TOL_DEG)
    assert np.abs(np.subtract(cal.J1, np.eye(2))).max() < 0.1
    for n in normals():
        assert view_attitudes_deg(n, again.R_c2_w1, again.R_c3_w1) == pytest.approx(
            view_attitudes_deg(n, truth["c2"], truth["c3"]), abs=0.02)
