"""`SerialStage`: a `devices.protocols.Stage` that drives a stage controller over a serial line with the
plain-text protocol of `devices.drivers.stage_wire` (MOV / POS? / TGT? / MOVING? / STOP, replies OK,
values with units, or ERR <CODE> <text>).

Every Stage call is one short request and its reply (well under a millisecond on a pty, a few ms at
115200 baud), so it suits a py_trees tick: `move_to` starts the move and returns, `is_moving` polls.
Errors:
- no complete reply within `timeout_s` (wall time): DeviceError "timeout";
- a reply that does not follow the grammar (garbage, wrong shape, a value without its unit, an unknown
  axis): DeviceError "protocol";
- the line gone (the controller's end closed, a USB adapter unplugged): DeviceError "link_closed";
- `ERR` replies as `stage_wire.ERROR_CODES` says: `ERR LIMIT` -> InterlockError "soft_limit",
  `ERR INTERLOCK <code>` -> InterlockError <code>, `ERR STALL` -> DeviceError "stage_stalled", ...
Like the simulator's stages, an unknown axis or a non-finite target is a ValueError raised before
anything is sent. Every request is tagged (`#<n>`); a reply with another tag (a late one, after its request
timed out) is skipped and counted in `stale_replies`; an untagged reply is a protocol error.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any

from devices.clock import Clock
from devices.drivers import stage_wire as wire
from devices.drivers.registry import DriverError, check_options, option
from devices.drivers.serial_link import (
    BAUD_RATES,
    FdLink,
    LineLink,
    LinkClosedError,
    LinkGarbageError,
    LinkTimeoutError,
    WallTime,
)
from devices.protocols import DeviceError, InterlockError

DEFAULT_TIMEOUT_S = 0.5
MAX_STALE_REPLIES = 8


class SerialStage:
    """A stage behind a plain-text line protocol.

    Args:
        name: the device name ("w4"); every DeviceError carries it.
        link: the line transport (`serial_link.FdLink` on a port or pty).
        axes: the axes this stage drives, a subset of the controller's, in this order (default: all of the
            controller's, in its order). Each must be in the unit the Stage Protocol gives its name.
        timeout_s: wall time allowed for each reply.
        wall_s: the wall-time function the timeout is measured with (time.monotonic).

    On construction it asks `ID?` (kept in `identity`) and `AXES?` (the controller's axes and units), so a
    wrong port or a silent controller fails at set-up, not in the middle of a run.
    """

    def __init__(self, name: str, link: LineLink, *, axes: Sequence[str] | None = None,
                 timeout_s: float = DEFAULT_TIMEOUT_S, wall_s: WallTime = time.monotonic) -> None:
        if not timeout_s > 0.0:
            raise ValueError(f"Expected a positive timeout_s, got {timeout_s!r}")
        self.name = name
        self.timeout_s = float(timeout_s)
        self.stale_replies = 0
        self._link = link
        self._wall_s = wall_s
        self._seq = 0
        self._lock = threading.Lock()
        self._units: dict[str, str] = {}
        self.identity = self._ask("ID?")
        if not self.identity:
            raise DeviceError(name, "protocol", "empty identity reply to 'ID?'")
        controller_units = self._decode(self._ask("AXES?"), wire.parse_axes, "AXES?")
        for axis, unit in controller_units.items():
            if unit != wire.default_unit(axis):
                raise DeviceError(name, "protocol", f"the controller reports {axis} in {unit}; the Stage "
                                                    f"Protocol has it in {wire.default_unit(axis)}")
        chosen = list(axes) if axes is not None else list(controller_units)
        missing = [axis for axis in chosen if axis not in controller_units]
        if missing or not chosen or len(set(chosen)) != len(chosen):
            raise DriverError(f"{name}: axes {chosen} do not fit the controller's axes "
                              f"{list(controller_units)} (missing {missing})")
        self.axes: tuple[str, ...] = tuple(chosen)
        self._units = {axis: controller_units[axis] for axis in self.axes}
        self.controller_axes: tuple[str, ...] = tuple(controller_units)

    # --- Stage protocol ---
    def position(self) -> dict[str, float]:
        """Measured position of every axis (mm or deg): one `POS?` request."""
        return self._values("POS?")

    def target(self) -> dict[str, float]:
        """Last commanded position of every axis: one `TGT?` request."""
        return self._values("TGT?")

    def move_to(self, targets: Mapping[str, float]) -> None:
        """Start an absolute move of the named axes: one `MOV` request for all of them (the controller
        takes it whole or refuses it whole)."""
        for axis, value in targets.items():
            if axis not in self._units:
                raise ValueError(f"{self.name}: unknown axis {axis!r}; axes are {list(self.axes)}")
            if not math.isfinite(value):
                raise ValueError(f"{self.name}: expected a finite target for {axis}, got {value!r}")
        if not targets:
            return
        request = "MOV " + wire.encode_triples({a: float(v) for a, v in targets.items()}, self._units)
        self._expect_ok(request)

    def is_moving(self) -> bool:
        """True while any axis travels: one `MOVING?` request."""
        reply = self._ask("MOVING?")
        if reply not in ("0", "1"):
            raise DeviceError(self.name, "protocol", f"expected 0 or 1 to 'MOVING?', got {reply!r}")
        return reply == "1"

    def stop(self) -> None:
        """Stop every axis where it is (idempotent): one `STOP` request."""
        self._expect_ok("STOP")

    # --- resources ---
    def close(self) -> None:
        """Close the link (idempotent)."""
        self._link.close()

    def __enter__(self) -> SerialStage:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"SerialStage({self.name!r}, axes={self.axes}, identity={getattr(self, 'identity', '?')!r})"

    # --- the wire ---
    def _values(self, query: str) -> dict[str, float]:
        reply = self._ask(f"{query} {' '.join(self.axes)}")
        values = self._decode(reply, lambda text: wire.parse_triples(text, self._units), query)
        if set(values) != set(self.axes):
            raise DeviceError(self.name, "protocol",
                              f"{query} answered axes {sorted(values)}, expected {list(self.axes)}")
        return {axis: values[axis] for axis in self.axes}

    def _expect_ok(self, request: str) -> None:
        reply = self._ask(request)
        if reply != "OK":
            raise DeviceError(self.name, "protocol", f"expected OK to {request!r}, got {reply!r}")

    def _decode(self, reply: str, parse: Any, request: str) -> Any:
        try:
            return parse(reply)
        except wire.WireFormatError as error:
            raise DeviceError(self.name, "protocol", f"bad reply to {request!r}: {error}") from None

    def _ask(self, request: str) -> str:
        """Send one request, return its reply line; ERR replies are raised as the errors they mean."""
        with self._lock:
            self._seq = (self._seq + 1) % wire.TAG_MODULUS
            tag = f"#{self._seq}"
            try:
                self._link.discard_input()  # whatever came unasked (a late reply to a timed-out request)
                self._link.write_line(f"{tag} {request}", self.timeout_s)
                reply = self._read_reply(tag, request)
            except LinkTimeoutError as error:
                raise DeviceError(self.name, "timeout", f"no reply to {request!r}: {error}") from None
            except LinkGarbageError as error:
                raise DeviceError(self.name, "protocol", f"garbage in reply to {request!r}: {error}") from None
            except LinkClosedError as error:
                raise DeviceError(self.name, "link_closed", f"{request!r}: {error}") from None
            except OSError as error:
                raise DeviceError(self.name, "io", f"{request!r}: {error}") from None
        try:
            err = wire.parse_error(reply)
        except wire.WireFormatError as error:
            raise DeviceError(self.name, "protocol", f"bad reply to {request!r}: {error}") from None
        if err is not None:
            raise self._error(request, *err)
        return reply

    def _read_reply(self, tag: str, request: str) -> str:
        """The reply carrying `tag`, skipping stale replies (other tags) within one timeout."""
        deadline = self._wall_s() + self.timeout_s
        for _ in range(MAX_STALE_REPLIES + 1):
            line = self._link.read_line(max(deadline - self._wall_s(), 0.0))
            got, body = wire.split_tag(line)
            if got == tag:
                return body
            if got is None:
                raise DeviceError(self.name, "protocol", f"untagged reply {line[:40]!r} to {request!r}")
            self.stale_replies += 1
        raise DeviceError(self.name, "protocol", f"out of step: more than {MAX_STALE_REPLIES} stale replies "
                                                 f"before the reply to {request!r}")

    def _error(self, request: str, code: str, text: str) -> DeviceError:
        message = f"{request!r} refused: {code} {text}".rstrip()
        if code == "LIMIT":
            return InterlockError(self.name, "soft_limit", message)
        if code == "INTERLOCK":
            reason, _, _ = text.partition(" ")
            return InterlockError(self.name, reason.lower() or "interlock", message)
        kind = wire.ERROR_CODES.get(code)
        return DeviceError(self.name, kind[1] if kind else "controller_error", message)


def make_stage(options: dict[str, Any], clock: Clock) -> SerialStage:
    """Driver factory "serial-stage": a SerialStage on a serial port.

    Options: `port` (required: "/dev/ttyUSB0", or a pty's slave path), `name` (default "stage"; the
    composer passes the device's key, e.g. "w4"), `baud` (default 115200), `timeout_s` (default 0.5),
    `axes` (default: all of the controller's). The run clock is not needed: the controller measures
    its own positions.
    """
    del clock  # positions and motion come from the controller
    driver = "serial-stage"
    check_options(driver, options, ("port", "name", "baud", "timeout_s", "axes"), required=("port",))
    port = option(driver, options, "port", str)
    name = option(driver, options, "name", str, "stage")
    baud = option(driver, options, "baud", int, 115200)
    timeout_s = option(driver, options, "timeout_s", float, DEFAULT_TIMEOUT_S)
    axes = option(driver, options, "axes", (list, tuple), None)
    if baud not in BAUD_RATES:
        raise DriverError(f"driver {driver!r}: option 'baud' must be one of {list(BAUD_RATES)}, got {baud!r}")
    if not timeout_s > 0.0:
        raise DriverError(f"driver {driver!r}: option 'timeout_s' must be positive, got {timeout_s!r}")
    if axes is not None and not all(isinstance(a, str) and wire.is_axis_name(a) for a in axes):
        raise DriverError(f"driver {driver!r}: option 'axes' must be a list of axis names, got {axes!r}")
    try:
        link = FdLink.open_port(port, baud=baud, wall_s=time.monotonic)
    except OSError as error:
        raise DeviceError(name, "open_failed", f"cannot open {port}: {error}") from None
    try:
        return SerialStage(name, link, axes=axes, timeout_s=timeout_s)
    except BaseException:
        link.close()
        raise
