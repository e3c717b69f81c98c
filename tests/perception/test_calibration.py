"""Telecentric calibration (eqs 12-19) and the cell calibration record."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perception.calibration import (
    CalibrationError,
    CellCalibration,
    angles_from_rotation_deg,
    calibrate_telecentric,
    project_telecentric,
    rotation_from_angles,
)

PAPER_BETAS = [(0.92, 0.048, -1.13), (0.16, 1.15, 0.95)]
K_PX_PER_MM = 400.0  # 2.5 um/px, the front and side views


def _elementary(axis: int, deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    i, j = [(1, 2), (0, 2), (0, 1)][axis]
    R = np.eye(3)
    R[i, i], R[j, j] = c, c
    # Right-handed: about y the sine signs are swapped.
    R[i, j], R[j, i] = (-s, s) if axis != 1 else (s, -s)
    return R


@given(st.floats(-80, 80), st.floats(-80, 80), st.floats(-80, 80))
def test_rotation_is_rz_ry_rx_and_round_trips(bx: float, by: float, bz: float) -> None:
    R = rotation_from_angles(bx, by, bz)
    expected = _elementary(2, bz) @ _elementary(1, by) @ _elementary(0, bx)
    np.testing.assert_allclose(R, expected, atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(angles_from_rotation_deg(R), (bx, by, bz), atol=1e-9)


def _target_points(n: int, seed: int) -> np.ndarray:
    # A calibration target moved by the stages through a +-1 mm cube around a cell-like position.
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, (n, 3)) + np.array([57.3, -44.5, -30.4])


@pytest.mark.parametrize("beta", PAPER_BETAS)
def test_recovers_paper_betas_noise_free(beta: tuple[float, float, float]) -> None:
    world = _target_points(8, 1)
    image = project_telecentric(world, beta, (-57.0, 30.0), K_PX_PER_MM)
    cal = calibrate_telecentric(world, image, K_PX_PER_MM)
    np.testing.assert_allclose(cal.beta_deg, beta, atol=1e-4)
    np.testing.assert_allclose(cal.p_mm, (-57.0, 30.0), atol=1e-6)
    assert cal.rms_px < 1e-6
    assert cal.iterations >= 1


@pytest.mark.parametrize("beta", PAPER_BETAS)
def test_recovers_paper_betas_with_0_1_px_noise(beta: tuple[float, float, float]) -> None:
    rng = np.random.default_rng(7)
    world = _target_points(27, 2)
    image = project_telecentric(world, beta, (-57.0, 30.0), K_PX_PER_MM) + rng.normal(0, 0.1, (27, 2))
    cal = calibrate_telecentric(world, image, K_PX_PER_MM)
    np.testing.assert_allclose(cal.beta_deg, beta, atol=0.03)
    assert 0.05 < cal.rms_px < 0.15


def test_converges_from_far_and_with_coplanar_points() -> None:
    world = _target_points(9, 3)
    beta = (25.0, -15.0, 40.0)
    image = project_telecentric(world, beta, (1.0, 2.0), K_PX_PER_MM)
    np.testing.assert_allclose(calibrate_telecentric(world, image, K_PX_PER_MM).beta_deg, beta, atol=1e-6)
    # A flat target (all z equal): only the linear start is lost, the damped iteration still converges.
    flat = world.copy()
    flat[:, 2] = -30.4
    image = project_telecentric(flat, PAPER_BETAS[0], (1.0, 2.0), K_PX_PER_MM)
    cal = calibrate_telecentric(flat, image, K_PX_PER_MM)
    assert cal.rms_px < 1e-6


def test_rejects_bad_input() -> None:
    world = _target_points(5, 4)
    image = project_telecentric(world, (0, 0, 0), (0, 0), K_PX_PER_MM)
    with pytest.raises(ValueError, match="at least 3"):
        calibrate_telecentric(world[:2], image[:2], K_PX_PER_MM)
    with pytest.raises(ValueError, match=r"world_mm must have shape \(m, 3\)"):
        calibrate_telecentric(world[:, :2], image, K_PX_PER_MM)
    with pytest.raises(ValueError, match=r"image_px must have shape \(m, 2\)"):
        calibrate_telecentric(world, world, K_PX_PER_MM)
    with pytest.raises(ValueError, match="5 points but image_px has 4"):
        calibrate_telecentric(world, image[:4], K_PX_PER_MM)
    with pytest.raises(ValueError, match="k_px_per_mm"):
        calibrate_telecentric(world, image, 0.0)


def _calibration() -> CellCalibration:
    return CellCalibration(
        ltmi_offset_mm=(-12.0, 3.0),
        beta_c2_deg=PAPER_BETAS[0],
        beta_c3_deg=PAPER_BETAS[1],
        J1=((1.0, 0.01), (-0.02, 0.99)),
        J2=((1.0, 0.0), (0.0, 1.0)),
        c1_um_per_px=3.5,
        c2_um_per_px=2.5,
        c3_um_per_px=2.5,
        source="test",
    )


def test_cell_calibration_round_trips(tmp_path: Path) -> None:
    cal = _calibration()
    assert CellCalibration.from_json(cal.to_json()) == cal
    path = tmp_path / "cal.json"
    cal.save(path)
    assert CellCalibration.load(path) == cal
    np.testing.assert_allclose(cal.R_c2_w1, rotation_from_angles(*PAPER_BETAS[0]))
    np.testing.assert_allclose(cal.R_c3_w1, rotation_from_angles(*PAPER_BETAS[1]))


def test_cell_calibration_accepts_lists_and_stores_tuples() -> None:
    data = json.loads(_calibration().to_json())
    cal = CellCalibration.from_dict(data)
    assert isinstance(cal.J1, tuple)
    assert isinstance(cal.J1[0], tuple)
    assert isinstance(cal.ltmi_offset_mm, tuple)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("c2_um_per_px", -2.5, "c2_um_per_px"),
        ("c1_um_per_px", "3.5", "c1_um_per_px"),
        ("ltmi_offset_mm", [1.0], "ltmi_offset_mm"),
        ("beta_c3_deg", [0.0, float("nan"), 0.0], r"beta_c3_deg\[1\]"),
        ("J2", [[1.0, 2.0], [2.0, 4.0]], "J2.*singular"),
        ("J1", [[1.0, 0.0]], "J1"),
        ("source", 5, "source"),
        ("c3_um_per_px", True, "c3_um_per_px"),
    ],
)
def test_cell_calibration_errors_name_the_field(field: str, value: object, message: str) -> None:
    data = json.loads(_calibration().to_json())
    data[field] = value
    with pytest.raises(CalibrationError, match=message) as info:
        CellCalibration.from_dict(data)
    assert info.value.field.startswith(field)


def test_cell_calibration_missing_unknown_and_garbage(tmp_path: Path) -> None:
    data = json.loads(_calibration().to_json())
    del data["J2"]
    with pytest.raises(CalibrationError, match="'J2'.*missing"):
        CellCalibration.from_dict(data)
    data = json.loads(_calibration().to_json())
    data["J3"] = [[1, 0], [0, 1]]
    with pytest.raises(CalibrationError, match="'J3'.*unknown"):
        CellCalibration.from_dict(data)
    with pytest.raises(CalibrationError, match="not valid JSON"):
        CellCalibration.from_json("{")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**json.loads(_calibration().to_json()), "version": 9}))
    with pytest.raises(CalibrationError, match=r"version.*bad\.json"):
        CellCalibration.load(bad)
    with pytest.raises(CalibrationError, match="cannot read"):
        CellCalibration.load(tmp_path / "absent.json")


@settings(max_examples=25)
@given(st.lists(st.floats(-5, 5), min_size=3, max_size=3))
def test_calibration_json_round_trip_property(beta: list[float]) -> None:
    cal = CellCalibration(**{**_calibration().__dict__, "beta_c2_deg": tuple(beta)})
    assert CellCalibration.from_json(cal.to_json()) == cal
