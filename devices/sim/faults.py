"""Fault injection: specs `name[@time_s][:device]` parsed into FaultSpec, e.g. "stain", "ltmi-dropout@40",
"stage-stall@30:w4", "camera-drop@60:c1", "estop@100".
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass

from devices.clock import NS_PER_S

_CAMERAS = ("c1", "c2", "c3")
_STAGES = ("w1", "w4", "w5")


@dataclass(frozen=True)
class FaultKind:
    """What a fault name means, which devices it may name, and which it hits when none is named."""

    doc: str
    devices: tuple[str, ...] = ()
    default_device: str | None = None


KNOWN_FAULTS: dict[str, FaultKind] = {
    "stain": FaultKind("3-6 large stains straddling A's inner rim (fools plain template matching)"),
    "light-change": FaultKind("the light level of a camera drops by 15 % (default c1)", _CAMERAS, "c1"),
    "vibration": FaultKind("1-2 px offsets on some frames for a while (default: every camera)", _CAMERAS),
    "ltmi-dropout": FaultKind("one LTMI reading comes back empty (reason 'dropout')", ("ltmi",), "ltmi"),
    "ltmi-dead": FaultKind("every LTMI read raises DeviceError 'ltmi_dead'", ("ltmi",), "ltmi"),
    "camera-drop": FaultKind("one frame read raises DeviceError 'frame_lost' (default c1)", _CAMERAS, "c1"),
    "camera-dead": FaultKind("every frame read raises DeviceError 'camera_dead'", _CAMERAS, "c1"),
    "stage-timeout": FaultKind("one move reports moving ~5 s too long, then completes (default w4)",
                               _STAGES, "w4"),
    "stage-stall": FaultKind("the stage stops; later moves raise DeviceError 'stage_stalled' (default w4)",
                             _STAGES, "w4"),
    "vacuum-loss": FaultKind("the vacuum drops: an uncured A shifts 5-20 um", ("vacuum",), "vacuum"),
    "uv-failure": FaultKind("the UV lamp dies: uv_on does nothing, is_on() is False", ("uv",), "uv"),
    "estop": FaultKind("the emergency stop is pressed (SimCell.estop_requested turns True)"),
}

MAX_FAULT_TIME_S = 7200.0
"""The latest fault time, s of run time: a run's longest time limit (an assembly takes about 300 s)."""

_SPEC = re.compile(r"^(?P<name>[a-z][a-z-]*)(?:@(?P<time>[^:@]+))?(?::(?P<device>[a-z0-9]+))?$")


@dataclass(frozen=True)
class FaultSpec:
    """One fault: `name` (a key of KNOWN_FAULTS), its time `at_s` (s of run time) and target `device`
    (None: the fault's default; for `vibration` every camera).
    """

    name: str
    at_s: float = 0.0
    device: str | None = None

    def __post_init__(self) -> None:
        if self.name not in KNOWN_FAULTS:
            known = ", ".join(known_fault_names())
            raise ValueError(f"Unknown fault name {self.name!r}; known names: {known}")
        if not (isinstance(self.at_s, (int, float)) and math.isfinite(self.at_s)
                and 0.0 <= self.at_s <= MAX_FAULT_TIME_S):
            raise ValueError(f"Expected a fault time in [0, {MAX_FAULT_TIME_S:g}] s for {self.name!r}, "
                             f"got {self.at_s!r}")

    @property
    def at_ns(self) -> int:
        return round(self.at_s * NS_PER_S)

    def target(self) -> str | None:
        """The device hit: the named one, else the fault's default."""
        return self.device if self.device is not None else KNOWN_FAULTS[self.name].default_device

    def __str__(self) -> str:
        text = self.name + (f"@{self.at_s:g}" if self.at_s else "")
        return text + (f":{self.device}" if self.device else "")


def known_fault_names() -> list[str]:
    return sorted(KNOWN_FAULTS)


def parse_fault(spec: str) -> FaultSpec:
    """Parse `name[@time_s][:device]`. ValueError names the bad spec and lists what is allowed."""
    if not isinstance(spec, str):
        raise ValueError(f"Expected a fault spec string like 'ltmi-dropout@40', got {spec!r}")
    match = _SPEC.match(spec.strip())
    if match is None:
        raise ValueError(
            f"Bad fault spec {spec!r}: expected name[@time_s][:device], e.g. 'stage-stall@30:w4'; "
            f"known names: {', '.join(known_fault_names())}"
        )
    name, time_text, device = match["name"], match["time"], match["device"]
    kind = KNOWN_FAULTS.get(name)
    if kind is None:
        raise ValueError(
            f"Bad fault spec {spec!r}: unknown fault name {name!r}; "
            f"known names: {', '.join(known_fault_names())}"
        )
    at_s = 0.0
    if time_text is not None:
        try:
            at_s = float(time_text)
        except ValueError:
            raise ValueError(
                f"Bad fault spec {spec!r}: expected a time in seconds after '@', got {time_text!r}"
            ) from None
        if not (math.isfinite(at_s) and 0.0 <= at_s <= MAX_FAULT_TIME_S):
            raise ValueError(f"Bad fault spec {spec!r}: expected a non-negative time in s of at most "
                             f"{MAX_FAULT_TIME_S:g} (a run's longest), got {at_s!r}")
    if device is not None and device not in kind.devices:
        allowed = ", ".join(kind.devices) if kind.devices else "none (it takes no device)"
        raise ValueError(
            f"Bad fault spec {spec!r}: fault {name!r} cannot target {device!r}; allowed: {allowed}"
        )
    return FaultSpec(name=name, at_s=at_s, device=device)


def parse_faults(specs: Iterable[str | FaultSpec]) -> tuple[FaultSpec, ...]:
    """Parse a sequence of specs (strings or FaultSpec)."""
    if isinstance(specs, str):
        raise ValueError(f"Expected a sequence of fault specs, got the single string {specs!r}")
    return tuple(spec if isinstance(spec, FaultSpec) else parse_fault(spec) for spec in specs)
