"""Scripted fake devices for unit-testing leaves without the simulator.

Every fake records each call in `.calls` as (method, kwargs), e.g. ("move_to", {"x": 1.0}), and answers
what the test scripted. Scripts may contain exceptions: they are raised at their turn (a DeviceError
scripted as a frame is a lost frame). An exhausted script raises RuntimeError (a test bug, deliberately
not a DeviceError, so a leaf cannot mistake it for a device fault).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import fields
from typing import Any

import numpy as np

from devices.clock import NS_PER_S, Clock
from devices.protocols import CellDevices, DeviceError, Frame, InterlockError, LtmiReading, UvLamp

Call = tuple[str, dict[str, Any]]


class _Recorder:
    """Keeps the call log and errors scripted for the next call of a method."""

    def __init__(self) -> None:
        self.calls: list[Call] = []
        self._next_errors: dict[str, list[BaseException]] = {}

    def fail_next(self, method: str, error: BaseException) -> None:
        """Make the next call of `method` raise `error` (once)."""
        self._next_errors.setdefault(method, []).append(error)

    def called(self, method: str) -> list[dict[str, Any]]:
        """The kwargs of every call of `method`, in order."""
        return [kwargs for name, kwargs in self.calls if name == method]

    def _record(self, method: str, **kwargs: Any) -> None:
        self.calls.append((method, kwargs))
        pending = self._next_errors.get(method)
        if pending:
            raise pending.pop(0)


class FakeStage(_Recorder):
    """A stage whose moves finish after `move_ticks` polls of `is_moving()` (0: at once).

    Positions jump to the targets when a move finishes. Optional soft `limits` per axis (min, max) refuse
    a move with InterlockError "soft_limit", as the simulator does.
    """

    def __init__(self, name: str, axes: Sequence[str], start: Mapping[str, float], *, move_ticks: int = 0,
                 limits: Mapping[str, tuple[float, float]] | None = None) -> None:
        super().__init__()
        if set(start) != set(axes):
            raise ValueError(f"Expected a start position for exactly the axes {list(axes)}, "
                             f"got {sorted(start)}")
        self.name = name
        self.axes = tuple(axes)
        self.move_ticks = move_ticks
        self._limits = dict(limits or {})
        self._position = {a: float(start[a]) for a in self.axes}
        self._target = dict(self._position)
        self._ticks_left = 0

    def position(self) -> dict[str, float]:
        self._record("position")
        return dict(self._position)

    def target(self) -> dict[str, float]:
        self._record("target")
        return dict(self._target)

    def move_to(self, targets: Mapping[str, float]) -> None:
        self._record("move_to", **dict(targets))
        for axis, value in targets.items():
            if axis not in self.axes:
                raise ValueError(f"{self.name}: unknown axis {axis!r}; axes are {list(self.axes)}")
            if not math.isfinite(value):
                raise ValueError(f"{self.name}: expected a finite target for {axis}, got {value!r}")
            if axis in self._limits:
                lo, hi = self._limits[axis]
                if not lo <= value <= hi:
                    raise InterlockError(self.name, "soft_limit",
                                         f"{axis} target {value:.6g} outside soft limit [{lo:g}, {hi:g}]")
        self._target.update({a: float(v) for a, v in targets.items()})
        self._ticks_left = self.move_ticks
        if self._ticks_left == 0:
            self._position = dict(self._target)

    def is_moving(self) -> bool:
        self._record("is_moving")
        if self._ticks_left > 0:
            self._ticks_left -= 1
            if self._ticks_left == 0:
                self._position = dict(self._target)
            return True
        return False

    def stop(self) -> None:
        self._record("stop")
        self._ticks_left = 0
        self._target = dict(self._position)


class _ScriptedSensor(_Recorder):
    """Trigger, then an answer ready `delay_s` of clock time later, served from a script in order (a list,
    or a function of the answer's number from 0). A scripted exception is raised at its turn."""

    def __init__(self, name: str, script: Any, clock: Clock | None, delay_s: float, what: str) -> None:
        super().__init__()
        self.name = name
        self._script = script if callable(script) else list(script)
        self._clock = clock
        self._delay_ns = round(delay_s * NS_PER_S)
        self._what = what
        self._triggered_ns: int | None = None
        self._served = 0

    def _now(self) -> int:
        return self._clock.now_ns() if self._clock is not None else 0

    def trigger(self) -> None:
        self._record("trigger")
        self._triggered_ns = self._now()

    def _ready(self, method: str) -> bool:
        self._record(method)
        return self._triggered_ns is not None and self._now() >= self._triggered_ns + self._delay_ns

    def _take(self, method: str) -> Any:
        """The next scripted answer (after the checks a real device makes)."""
        self._record(method)
        if self._triggered_ns is None:
            raise DeviceError(self.name, "not_triggered", f"{method}() without trigger()")
        if self._now() < self._triggered_ns + self._delay_ns:
            raise DeviceError(self.name, "not_ready", f"{self._what} not ready")
        self._triggered_ns = None
        k = self._served
        self._served += 1
        if callable(self._script):
            item = self._script(k)
        elif k < len(self._script):
            item = self._script[k]
        else:
            raise RuntimeError(f"{type(self).__name__} {self.name}: the script has only {len(self._script)} "
                               f"{self._what}s")
        if isinstance(item, BaseException):
            raise item
        return item


FrameScript = Sequence[np.ndarray | BaseException] | Callable[[int], np.ndarray]


class FakeCamera(_ScriptedSensor):
    """A camera serving scripted frames: a list (in order) or a function of the frame number (from 0).

    With a `clock`, a frame is ready `frame_time_s` after the trigger; without, at once.
    """

    def __init__(self, name: str, frames: FrameScript, shape: tuple[int, int], *, clock: Clock | None = None,
                 frame_time_s: float = 0.0, um_per_px: float = 3.5) -> None:
        super().__init__(name, frames, clock, frame_time_s, "frame")
        self.shape = shape
        self._um_per_px = um_per_px

    def frame_ready(self) -> bool:
        return self._ready("frame_ready")

    def read_frame(self) -> Frame:
        seq = self._served
        image = self._take("read_frame")
        return Frame(camera=self.name, image=image, t_ns=self._now(), seq=seq, um_per_px=self._um_per_px)


ReadingScript = Sequence[float | None | LtmiReading | BaseException] | Callable[[int], float | None]


class FakeLtmi(_ScriptedSensor):
    """An LTMI serving scripted heights (mm; None = no reading, reason "no_surface"), LtmiReadings or
    exceptions, in order, or from a function of the reading number. With a `clock`, a reading is ready
    `reading_time_s` after the trigger.
    """

    def __init__(self, readings: ReadingScript, *, clock: Clock | None = None, reading_time_s: float = 0.0,
                 name: str = "ltmi") -> None:
        super().__init__(name, readings, clock, reading_time_s, "reading")

    def reading_ready(self) -> bool:
        return self._ready("reading_ready")

    def read(self) -> LtmiReading:
        item = self._take("read")
        if isinstance(item, LtmiReading):
            return item
        if item is None:
            return LtmiReading(None, self._now(), "no_surface")
        return LtmiReading(float(item), self._now(), "")


class FakeVacuum(_Recorder):
    """A vacuum switch. With `release_allowed`, vacuum_off() is refused (InterlockError
    "release_before_cure") while it returns False, like the real device's interlock.
    """

    def __init__(self, *, release_allowed: Callable[[], bool] | None = None, name: str = "vacuum") -> None:
        super().__init__()
        self.name = name
        self._release_allowed = release_allowed
        self._on = True

    def vacuum_on(self) -> None:
        self._record("vacuum_on")
        self._on = True

    def vacuum_off(self) -> None:
        self._record("vacuum_off")
        if self._on and self._release_allowed is not None and not self._release_allowed():
            raise InterlockError(self.name, "release_before_cure",
                                 "vacuum_off refused: the glue is not cured")
        self._on = False

    def is_on(self) -> bool:
        self._record("is_on")
        return self._on


class FakeUvLamp(_Recorder):
    """A UV lamp. With a `clock` its dose is the time it has been on (s); without, `dose_s()` answers the
    scripted attribute `dose`. `broken=True` makes uv_on() do nothing (a failed lamp).
    """

    def __init__(self, *, clock: Clock | None = None, broken: bool = False, name: str = "uv") -> None:
        super().__init__()
        self.name = name
        self.broken = broken
        self.dose = 0.0
        self._clock = clock
        self._on_since_ns: int | None = None
        self._on = False

    def uv_on(self) -> None:
        self._record("uv_on")
        if self.broken or self._on:
            return
        self._on = True
        if self._clock is not None:
            self._on_since_ns = self._clock.now_ns()

    def uv_off(self) -> None:
        self._record("uv_off")
        if self._on and self._clock is not None and self._on_since_ns is not None:
            self.dose += (self._clock.now_ns() - self._on_since_ns) / NS_PER_S
        self._on = False
        self._on_since_ns = None

    def is_on(self) -> bool:
        self._record("is_on")
        return self._on

    def dose_s(self) -> float:
        self._record("dose_s")
        return self.current_dose_s()

    def current_dose_s(self) -> float:
        """The dose now, without recording a call (for interlocks wired to this lamp)."""
        if self._on and self._clock is not None and self._on_since_ns is not None:
            return self.dose + (self._clock.now_ns() - self._on_since_ns) / NS_PER_S
        return self.dose


def _blank(shape: tuple[int, int]) -> Callable[[int], np.ndarray]:
    image = np.zeros(shape, dtype=np.uint8)
    image.setflags(write=False)
    return lambda _seq: image


def fake_cell(clock: Clock, *, cure_dose_s: float = 10.0, **overrides: object) -> CellDevices:
    """A CellDevices of fakes at the simulator's start positions, blank frames, 0.0 mm LTMI heights and a
    vacuum that refuses release until the UV dose reaches `cure_dose_s`. Pass any device by its field name
    (w1, w4, w5, c1, c2, c3, ltmi, vacuum, uv, extras) to replace it.
    """
    names = {f.name for f in fields(CellDevices)}
    unknown = set(overrides) - names
    if unknown:
        raise TypeError(f"fake_cell: unknown devices {sorted(unknown)}; expected some of {sorted(names)}")
    shape = (1024, 1280)
    given_uv = overrides.get("uv")
    uv: UvLamp = given_uv if isinstance(given_uv, UvLamp) else FakeUvLamp(clock=clock)
    dose = uv.current_dose_s if isinstance(uv, FakeUvLamp) else uv.dose_s  # keep the lamp's log clean
    defaults: dict[str, object] = {
        "w1": FakeStage("w1", ("x", "y", "z"), {"x": 3.0, "y": 2.0, "z": 1.53}),
        "w4": FakeStage("w4", ("x", "y", "z"), {"x": 10.0, "y": 10.0, "z": 5.0}),
        "w5": FakeStage("w5", ("theta_x", "theta_y", "theta_z", "z"),
                        {"theta_x": 0.0, "theta_y": 0.0, "theta_z": 0.0, "z": 0.0}),
        "c1": FakeCamera("c1", _blank(shape), shape, clock=clock, frame_time_s=0.05, um_per_px=3.5),
        "c2": FakeCamera("c2", _blank(shape), shape, clock=clock, frame_time_s=0.05, um_per_px=2.5),
        "c3": FakeCamera("c3", _blank(shape), shape, clock=clock, frame_time_s=0.05, um_per_px=2.5),
        "ltmi": FakeLtmi(lambda _k: 0.0, clock=clock, reading_time_s=0.2),
        "uv": uv,
        "vacuum": FakeVacuum(release_allowed=lambda: dose() >= cure_dose_s),
    }
    defaults.update(overrides)
    return CellDevices(**defaults)  # type: ignore[arg-type]
