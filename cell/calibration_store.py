"""Where the tree's calibration comes from: a file written by `cell calibrate`, or the shipped default."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from perception.calibration import CalibrationError, CellCalibration

DEFAULT_NAME = "calibration_default.json"


def default_calibration() -> CellCalibration:
    """The calibration shipped with the package (measured by `cell calibrate` on the default sim)."""
    text = resources.files("cell").joinpath("data", DEFAULT_NAME).read_text(encoding="utf-8")
    return CellCalibration.from_json(text)


def load_calibration(path: str | Path | None) -> CellCalibration:
    """The calibration in `path`, or the default; CalibrationError names the file and the problem."""
    if path is None:
        return default_calibration()
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise CalibrationError("file", f"cannot read calibration file {path}: {error}") from None
    try:
        return CellCalibration.from_json(text)
    except CalibrationError as error:
        raise CalibrationError("file", f"{path}: {error}") from None
