"""Exceptions raised by perception when a measurement cannot be trusted."""

from __future__ import annotations


class PerceptionError(ValueError):
    """A measurement found nothing trustworthy in the image.

    ``reason`` is a short machine-readable token (e.g. ``"no_circle"``, ``"too_few_edge_points"``)
    that leaves copy into their failure reason; the message adds the human-readable detail.
    """

    def __init__(self, reason: str, detail: str = "") -> None:
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}" if detail else reason)


class CalibrationError(ValueError):
    """A calibration record is malformed; ``field`` names the offending field ("" if not one field)."""

    def __init__(self, field: str, detail: str) -> None:
        self.field = field
        self.detail = detail
        super().__init__(f"calibration field {field!r}: {detail}" if field else detail)
