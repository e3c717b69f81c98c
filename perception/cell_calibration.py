"""The cell's calibration record: what preparation measured, loaded by the tree (section 1, step 0)."""

from __future__ import annotations

import json
import math
from dataclasses import MISSING, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from perception.errors import CalibrationError
from perception.rotation import ROTATION_READINGS, RotationReading, rotation_for_reading

_FORMAT = "microcell.cell_calibration"
_VERSION = 1

Matrix2 = tuple[tuple[float, float], tuple[float, float]]


def _number(field: str, value: Any) -> float:
    # bool is an int subclass; a JSON true in a number slot is a mistake, not 1.0.
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CalibrationError(field, f"expected a number, got {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise CalibrationError(field, f"must be finite, got {value!r}")
    return out


def _vector(field: str, value: Any, n: int) -> tuple[float, ...]:
    if isinstance(value, str) or not isinstance(value, list | tuple | np.ndarray) or len(value) != n:
        raise CalibrationError(field, f"expected {n} numbers, got {value!r}")
    return tuple(_number(f"{field}[{i}]", v) for i, v in enumerate(value))


def _matrix2(field: str, value: Any) -> Matrix2:
    if isinstance(value, str) or not isinstance(value, list | tuple | np.ndarray) or len(value) != 2:
        raise CalibrationError(field, f"expected a 2x2 matrix [[a, b], [c, d]], got {value!r}")
    r0 = _vector(f"{field}[0]", value[0], 2)
    r1 = _vector(f"{field}[1]", value[1], 2)
    if abs(r0[0] * r1[1] - r0[1] * r1[0]) < 1e-9:
        raise CalibrationError(field, "matrix is singular: the controller could not invert it")
    return ((r0[0], r0[1]), (r1[0], r1[1]))


@dataclass(frozen=True)
class CellCalibration:
    """Calibrated constants of the cell.

    ltmi_offset_mm: laser spot minus C1 optic axis, (dx, dy) in world x, y, mm (eqs 1-2).
    beta_c2_deg, beta_c3_deg: (beta_x, beta_y, beta_z) of C2 and C3 against W1, degrees, read as
    `rotation_reading` says.
    J1: attitude Jacobian (eq 20), J2: centre Jacobian (eq 21), 2x2 each, dimensionless.
    c1_um_per_px, c2_um_per_px, c3_um_per_px: pixel equivalents (delta) of the three cameras, um/px, as
    measured (C1 by W1 moves against B's hole, C2 and C3 on the calibration-ball scene), not their design
    values.
    source: where the numbers came from (e.g. "calibrate 2026-01-02 seed 7", "nominal").
    rotation_reading: how the betas make C2_R_W1 and C3_R_W1 (perception.rotation, docs/rotation_convention.md):
    "eq12" (R = Rz Ry Rx, the camera model's, what `cell calibrate` writes) or "paper_printed" (eq 12 at the
    negated angles, the reading in which the paper's published betas give its printed matrices). Optional in
    the JSON: a record without it (every record before it existed) was written in "eq12" and is read so.

    Lists are accepted and stored as tuples; every field is validated on construction.
    """

    ltmi_offset_mm: tuple[float, float]
    beta_c2_deg: tuple[float, float, float]
    beta_c3_deg: tuple[float, float, float]
    J1: Matrix2
    J2: Matrix2
    c1_um_per_px: float
    c2_um_per_px: float
    c3_um_per_px: float
    source: str
    rotation_reading: RotationReading = "eq12"

    def __post_init__(self) -> None:
        # Normalise through object.__setattr__ (frozen): JSON gives lists, the record keeps tuples.
        set_ = object.__setattr__
        set_(self, "ltmi_offset_mm", _vector("ltmi_offset_mm", self.ltmi_offset_mm, 2))
        for name in ("beta_c2_deg", "beta_c3_deg"):
            beta = _vector(name, getattr(self, name), 3)
            if any(abs(b) >= 90.0 for b in beta):
                raise CalibrationError(name, f"angles must be within +-90 deg, got {beta}")
            set_(self, name, beta)
        set_(self, "J1", _matrix2("J1", self.J1))
        set_(self, "J2", _matrix2("J2", self.J2))
        for name in ("c1_um_per_px", "c2_um_per_px", "c3_um_per_px"):
            value = _number(name, getattr(self, name))
            if value <= 0.0:
                raise CalibrationError(name, f"pixel equivalent must be positive, got {value}")
            set_(self, name, value)
        if not isinstance(self.source, str):
            raise CalibrationError("source", f"expected a string, got {self.source!r}")
        if not isinstance(self.rotation_reading, str) or self.rotation_reading not in ROTATION_READINGS:
            raise CalibrationError("rotation_reading", f"expected one of {', '.join(ROTATION_READINGS)}, "
                                                       f"got {self.rotation_reading!r}")

    @property
    def R_c2_w1(self) -> np.ndarray:  # noqa: N802 (the paper's name, part of the API)
        """Rotation C2_R_W1 (3x3) from beta_c2_deg under `rotation_reading`: world to C2 components (eq 4)."""
        return rotation_for_reading(self.beta_c2_deg, self.rotation_reading)

    @property
    def R_c3_w1(self) -> np.ndarray:  # noqa: N802 (the paper's name, part of the API)
        """Rotation C3_R_W1 (3x3) from beta_c3_deg under `rotation_reading`: world to C3 components (eq 5)."""
        return rotation_for_reading(self.beta_c3_deg, self.rotation_reading)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict with a format tag and version."""
        out: dict[str, Any] = {"format": _FORMAT, "version": _VERSION}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = (
                [list(r) for r in value]
                if f.name in ("J1", "J2")
                else (list(value) if isinstance(value, tuple) else value)
            )
        return out

    def to_json(self) -> str:
        """The record as indented JSON text."""
        return json.dumps(self.to_dict(), indent=2)

    @classmethod
    def from_dict(cls, data: Any) -> CellCalibration:
        """Build from a dict as written by `to_dict`; a missing, unknown or malformed field is named.

        Fields with a default (rotation_reading) may be absent: records written before them still load.
        """
        if not isinstance(data, dict):
            raise CalibrationError("", f"expected a JSON object, got {type(data).__name__}")
        data = dict(data)
        fmt = data.pop("format", _FORMAT)
        version = data.pop("version", _VERSION)
        if fmt != _FORMAT:
            raise CalibrationError("format", f"expected {_FORMAT!r}, got {fmt!r}")
        if version != _VERSION:
            raise CalibrationError("version", f"unsupported version {version!r} (this code reads {_VERSION})")
        names = [f.name for f in fields(cls)]
        missing = [f.name for f in fields(cls) if f.name not in data and f.default is MISSING]
        if missing:
            raise CalibrationError(missing[0], f"missing (all missing: {', '.join(missing)})")
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise CalibrationError(unknown[0], f"unknown field (all unknown: {', '.join(unknown)})")
        return cls(**data)

    @classmethod
    def from_json(cls, text: str) -> CellCalibration:
        """Parse JSON text written by `to_json`."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise CalibrationError("", f"not valid JSON: {exc}") from exc
        return cls.from_dict(data)

    def save(self, path: str | Path) -> None:
        """Write the record as JSON to ``path``."""
        Path(path).write_text(self.to_json() + "\n", encoding="utf-8")

    @classmethod
    def load(cls, path: str | Path) -> CellCalibration:
        """Read a record written by `save`; the error names the file as well as the field."""
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except OSError as exc:
            raise CalibrationError("", f"cannot read calibration file {p}: {exc}") from exc
        try:
            return cls.from_json(text)
        except CalibrationError as exc:
            raise CalibrationError(exc.field, f"{exc.detail} (in {p})") from exc
