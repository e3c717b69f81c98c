"""Calibration: the camera rotation (eq 12), telecentric calibration (eqs 13-19), the cell's record.

This module is the public face; the concepts live in `rotation`, `telecentric` and `cell_calibration`.
"""

from __future__ import annotations

from perception.cell_calibration import CellCalibration
from perception.errors import CalibrationError
from perception.rotation import angles_from_rotation_deg, rotation_from_angles
from perception.telecentric import TelecentricCalibration, calibrate_telecentric, project_telecentric

__all__ = [
    "CalibrationError",
    "CellCalibration",
    "TelecentricCalibration",
    "angles_from_rotation_deg",
    "calibrate_telecentric",
    "project_telecentric",
    "rotation_from_angles",
]
