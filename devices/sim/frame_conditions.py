"""Per-frame disturbances handed to a view's renderer."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class FrameConditions:
    """Per-frame disturbances: light level (multiplicative, 1 = nominal) and image offset (px)."""

    light: float = 1.0
    offset_px: tuple[float, float] = (0.0, 0.0)
