"""The paper's rotation convention (docs/rotation_convention.md): which reading of its published betas gives
its printed C2_R_W1 and C3_R_W1, and how the calibration record says which reading its betas are in."""

import json
import math
from importlib import resources

import numpy as np
import pytest
from scipy.optimize import least_squares

from perception.attitude import normal_from_points, view_attitudes_deg
from perception.calibration import CalibrationError, CellCalibration, calibrate_telecentric
from perception.rotation import (
    ROTATION_READINGS,
    angles_for_reading_deg,
    angles_from_rotation_deg,
    rotation_for_reading,
    rotation_from_angles,
)

# Section V.A: the published angles (deg) and the printed matrices (4 decimals).
BETA_C2_DEG = (0.92, 0.048, -1.13)
BETA_C3_DEG = (0.16, 1.15, 0.95)
PRINTED_C2_R_W1 = np.array([[0.9998, -0.0197, -0.0012], [0.0197, 0.9997, 0.0160], [0.0008, -0.0161, 0.9999]])
PRINTED_C3_R_W1 = np.array([[0.9997, 0.0166, -0.0200], [-0.0166, 0.9999, 0.0031], [0.0201, -0.0028, 0.9998]])
CASES = [(BETA_C2_DEG, PRINTED_C2_R_W1), (BETA_C3_DEG, PRINTED_C3_R_W1)]
HALF_UNIT = 5e-5  # half a unit of the printed 4th decimal: the printed precision
# Its worked example's three LTMI points (mm), a representative A normal (tilted ~2.7 deg).
PAPER_POINTS_MM = [(59.432, -45.517, -30.458), (57.307, -43.392, -30.461), (55.182, -45.517, -30.318)]


@pytest.mark.parametrize(("beta", "printed"), CASES)
def test_the_paper_printed_reading_reproduces_the_printed_matrices(beta, printed) -> None:
    R = rotation_for_reading(beta, "paper_printed")
    assert np.abs(R - printed).max() <= HALF_UNIT  # all 9 entries to the printed digits
    np.testing.assert_array_equal(np.round(R, 4) + 0.0, printed)
    # It is eq (12) at the negated angles, i.e. the transpose of Rx Ry Rz at the published ones.
    np.testing.assert_allclose(R, rotation_from_angles(*(-b for b in beta)), atol=1e-15)
    bx, by, bz = (math.radians(b) for b in beta)
    rx = np.array([[1, 0, 0], [0, math.cos(bx), -math.sin(bx)], [0, math.sin(bx), math.cos(bx)]])
    ry = np.array([[math.cos(by), 0, math.sin(by)], [0, 1, 0], [-math.sin(by), 0, math.cos(by)]])
    rz = np.array([[math.cos(bz), -math.sin(bz), 0], [math.sin(bz), math.cos(bz), 0], [0, 0, 1]])
    np.testing.assert_allclose(R, (rx @ ry @ rz).T, atol=1e-15)


@pytest.mark.parametrize(("beta", "printed"), CASES)
def test_eq12_as_printed_gives_the_transpose_not_the_printed_matrix(beta, printed) -> None:
    R = rotation_for_reading(beta, "eq12")
    np.testing.assert_allclose(R, rotation_from_angles(*beta))
    assert np.abs(R - printed).max() > 0.039  # the off-diagonal signs are flipped: 2 x ~0.02
    assert np.abs(R - printed.T).max() < 4e-4  # the transpose, to first order in the angles
    # ... but not to the printed digits: eq (12)'s plain transpose misses 3 or 4 entries by 3.4-3.6e-4
    # (second-order terms), so the printed digits also fix the angle order (Rx Ry Rz, transposed).
    off = np.abs(R.T - printed)
    assert off.max() > 3e-4
    assert int((off > HALF_UNIT).sum()) >= 3


@pytest.mark.parametrize(("beta", "printed"), CASES)
def test_the_printed_matrices_fitted_back_give_the_published_betas_only_in_the_printed_reading(
        beta, printed) -> None:
    def fit(rotation) -> np.ndarray:
        return least_squares(lambda b: (rotation(b) - printed).ravel(), np.zeros(3)).x

    got = fit(lambda b: rotation_for_reading(b, "paper_printed"))
    assert got == pytest.approx(beta, abs=0.0015)  # within the published digits (0.92 -> 0.9202)
    assert fit(lambda b: rotation_for_reading(b, "eq12")) == pytest.approx([-b for b in beta], abs=0.0015)
    # The plain transpose of eq (12) fits to betas the paper did not publish (beta_y2 0.066, beta_x3 0.179).
    assert np.abs(fit(lambda b: rotation_from_angles(*b).T) - beta).max() > 0.015


def test_the_two_readings_move_the_target_attitudes_by_a_fifth_of_a_degree() -> None:
    n = normal_from_points(*PAPER_POINTS_MM)
    eq12 = view_attitudes_deg(n, *(rotation_for_reading(b, "eq12") for b in (BETA_C2_DEG, BETA_C3_DEG)))
    printed = view_attitudes_deg(n, *(rotation_for_reading(b, "paper_printed") for b in (BETA_C2_DEG, BETA_C3_DEG)))
    assert eq12 == pytest.approx((88.046, 88.141), abs=1e-3)
    assert printed == pytest.approx((88.217, 87.886), abs=1e-3)
    assert np.subtract(printed, eq12) == pytest.approx((0.171, -0.255), abs=1e-3)
    # The printed (rounded, so not quite orthonormal) matrices give the printed reading's targets to 0.003 deg.
    assert view_attitudes_deg(n, PRINTED_C2_R_W1, PRINTED_C3_R_W1) == pytest.approx(printed, abs=0.004)


@pytest.mark.parametrize("reading", ROTATION_READINGS)
@pytest.mark.parametrize("beta", [BETA_C2_DEG, BETA_C3_DEG, (-2.0, 1.5, 3.0), (0.0, 0.0, 0.0), (30.0, -40.0, 60.0)])
def test_each_reading_round_trips(reading, beta) -> None:
    R = rotation_for_reading(beta, reading)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0)
    assert angles_for_reading_deg(R, reading) == pytest.approx(beta, abs=1e-10)


def test_an_unknown_reading_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown rotation reading 'transposed'"):
        rotation_for_reading(BETA_C2_DEG, "transposed")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown rotation reading"):
        angles_for_reading_deg(np.eye(3), "ZYX")  # type: ignore[arg-type]


def test_a_scene_fixes_the_matrix_not_the_reading() -> None:
    """Fitting eq (11) to a scene imaged by the printed C2_R_W1: the fit finds that matrix (to the points'
    precision) and its betas in either reading rebuild it with the same residual, so no residual can choose
    a reading; the cell uses the matrix, which both labels give."""
    rng = np.random.default_rng(3)
    world = rng.uniform(-0.7, 0.7, (27, 3))
    R_true = rotation_for_reading(BETA_C2_DEG, "paper_printed")
    k = 400.0
    image = k * (world @ R_true[:2].T + np.array([0.2, -0.1]))
    fit = calibrate_telecentric(world, image, k)
    assert fit.rms_px < 1e-9
    np.testing.assert_allclose(fit.R, R_true, atol=1e-12)
    residuals = []
    for reading in ROTATION_READINGS:
        beta = angles_for_reading_deg(fit.R, reading)
        R = rotation_for_reading(beta, reading)
        residuals.append(float(np.sqrt(np.mean((k * (world @ R[:2].T + fit.p_mm) - image) ** 2))))
    assert residuals == pytest.approx([residuals[0]] * len(residuals), abs=1e-10)
    # The labels differ: eq12 gives ~ minus the published betas, paper_printed the published ones.
    assert angles_for_reading_deg(fit.R, "paper_printed") == pytest.approx(BETA_C2_DEG, abs=1e-9)
    assert angles_from_rotation_deg(fit.R) == pytest.approx([-b for b in BETA_C2_DEG], abs=1e-9)


def _record(**changes) -> CellCalibration:
    base = {"ltmi_offset_mm": (-12.0, 3.0), "beta_c2_deg": BETA_C2_DEG, "beta_c3_deg": BETA_C3_DEG,
            "J1": ((1.0, 0.0), (0.0, 1.0)), "J2": ((1.0, 0.0), (0.0, 1.0)), "c1_um_per_px": 3.5,
            "c2_um_per_px": 2.5, "c3_um_per_px": 2.5, "source": "test"}
    return CellCalibration(**{**base, **changes})


def test_a_record_in_the_paper_printed_reading_holds_the_printed_matrices() -> None:
    cal = _record(rotation_reading="paper_printed")
    assert np.abs(cal.R_c2_w1 - PRINTED_C2_R_W1).max() <= HALF_UNIT
    assert np.abs(cal.R_c3_w1 - PRINTED_C3_R_W1).max() <= HALF_UNIT
    again = CellCalibration.from_json(cal.to_json())
    assert again == cal
    assert again.rotation_reading == "paper_printed"


def test_a_record_without_a_reading_is_read_in_eq12() -> None:
    data = json.loads(_record().to_json())
    assert data["rotation_reading"] == "eq12"
    del data["rotation_reading"]
    cal = CellCalibration.from_dict(data)
    assert cal.rotation_reading == "eq12"
    np.testing.assert_allclose(cal.R_c2_w1, rotation_from_angles(*BETA_C2_DEG))


def test_the_shipped_record_still_loads_as_eq12() -> None:
    text = resources.files("cell").joinpath("data", "calibration_default.json").read_text(encoding="utf-8")
    data = json.loads(text)
    cal = CellCalibration.from_json(text)
    assert cal.rotation_reading == data.get("rotation_reading", "eq12") == "eq12"
    np.testing.assert_allclose(cal.R_c2_w1, rotation_from_angles(*data["beta_c2_deg"]))
    np.testing.assert_allclose(cal.R_c3_w1, rotation_from_angles(*data["beta_c3_deg"]))


@pytest.mark.parametrize("bad", ["transposed", "", 12, None])
def test_a_record_with_an_unknown_reading_is_refused(bad) -> None:
    with pytest.raises(CalibrationError, match="rotation_reading"):
        _record(rotation_reading=bad)
    data = {**json.loads(_record().to_json()), "rotation_reading": bad}
    with pytest.raises(CalibrationError, match="rotation_reading"):
        CellCalibration.from_dict(data)


def test_a_record_missing_a_required_field_still_names_it() -> None:
    data = json.loads(_record().to_json())
    del data["beta_c3_deg"], data["rotation_reading"]
    with pytest.raises(CalibrationError, match="beta_c3_deg") as caught:
        CellCalibration.from_dict(data)
    assert "rotation_reading" not in str(caught.value)
