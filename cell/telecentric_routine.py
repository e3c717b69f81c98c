"""The telecentric calibration of the front and side views (paper section III.B, eqs 8-19).

Needs a calibration-ball scene moved through known W1 positions. Until the simulated cell renders one,
the views keep the design angles (0, 0, 0) and the routine says so.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from devices.clock import SimClock
from devices.sim import SimCell

log = logging.getLogger(__name__)
Beta = tuple[float, float, float]


def calibrate_views(sim: SimCell, clock: SimClock,
                    progress: Callable[[str], object] | None = None) -> tuple[Beta, Beta]:
    """(beta_c2_deg, beta_c3_deg) measured on the ball scene."""
    message = "front/side view rotations: no calibration-ball scene, keeping design angles (0, 0, 0)"
    if progress:
        progress(message)
    log.warning(message)
    return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
