"""A simulated stage controller: serves the plain-text protocol of `devices.drivers.stage_wire` on the
master side of a pseudo-terminal, so a driver talks to it through a real tty path (`port`), exactly as it
would to a USB-serial controller.

The motion behind it is any `devices.protocols.Stage`, usually a `devices.sim.stages.SimStage` on the
run's clock (`sim_stage` builds one): it travels in run time, quantises targets, and refuses moves outside
its soft limits; the controller turns its exceptions into `ERR` replies (InterlockError "soft_limit" ->
`ERR LIMIT`, another InterlockError -> `ERR INTERLOCK <code>`, "stage_stalled" -> `ERR STALL`, any other
DeviceError -> `ERR FAULT`, ValueError -> `ERR VALUE`).

Fault modes for tests (`inject`), each for the next `times` requests (all, with times=None), optionally
only requests of one `command`:
- "drop": the request is lost: not executed, not answered (the driver times out);
- "mute": executed, but the reply is lost (timeout, and the move happened);
- "garble": executed, the reply replaced by line noise (non-ASCII bytes);
- "truncate": executed, the reply sent without its line end (timeout, partial line);
- "late:<s>": executed, the reply sent after <s> seconds of wall time (the controller is busy meanwhile);
- "err:<CODE> <text>": not executed, answered `ERR <CODE> <text>`.

A serving thread reads lines and answers them, one at a time (a tagged request gets a tagged reply);
`close()` stops it (bounded join) and closes both ends of the pty.
`python -m devices.drivers.stage_controller_sim` serves a wall-clock SimStage until interrupted (it
prints the port path first), to try a driver by hand.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import os
import select
import signal
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from devices.clock import Clock, WallClock
from devices.drivers import stage_wire as wire
from devices.drivers.serial_link import configure_raw
from devices.protocols import DeviceError, InterlockError, Stage
from devices.sim.config import AxisConfig
from devices.sim.stages import SimStage

IDENTITY = "MICROCELL-SIM-STAGE-CONTROLLER 1.0"
FAULT_MODES = ("drop", "mute", "garble", "truncate", "late", "err")
GARBAGE = b"\xfe\x15#\x00?\xa7~\n"


@dataclass
class _Fault:
    mode: str
    arg: str
    command: str | None
    times: int | None  # None: every matching request

    def matches(self, command: str) -> bool:
        return self.command is None or self.command == command


def sim_stage(name: str, clock: Clock, *, axes: Mapping[str, AxisConfig] | Sequence[str] = ("x", "y", "z"),
              start: Mapping[str, float] | None = None, seed: int = 0) -> SimStage:
    """A SimStage for the controller: default AxisConfig (1 unit/s, soft limits +-20) per named axis
    unless configs are given, starting at 0 unless `start` says otherwise."""
    configs = dict(axes) if isinstance(axes, Mapping) else {axis: AxisConfig() for axis in axes}
    begin = dict.fromkeys(configs, 0.0) | dict(start or {})
    return SimStage(name, configs, begin, clock, np.random.default_rng(seed))


class StageControllerSim:
    """Serves `stage` over the line protocol on a fresh pty; `port` is the path a driver opens.

    Args:
        stage: the motion behind the controller.
        identity: the `ID?` reply.
        units: unit per axis on the wire (default: the Stage Protocol's, mm or deg by the axis name);
            a wrong unit here is how a test makes a mismatched controller.
        poll_s: how often the serving thread looks at its stop flag while idle (wall s).
    """

    def __init__(self, stage: Stage, *, identity: str = IDENTITY, units: Mapping[str, str] | None = None,
                 poll_s: float = 0.01) -> None:
        self.stage = stage
        self.identity = identity
        self.units = {axis: (units or {}).get(axis, wire.default_unit(axis)) for axis in stage.axes}
        self.poll_s = poll_s
        master, slave = os.openpty()
        try:
            configure_raw(slave, 115200)
            self.port = os.ttyname(slave)
        except BaseException:
            os.close(master)
            os.close(slave)
            raise
        os.set_blocking(master, False)
        # The slave end stays open here too, so the master never reads EIO while no driver is connected.
        self._master, self._slave_hold = master, slave
        self._stop = threading.Event()
        self._lock = threading.Condition()
        self._faults: list[_Fault] = []
        self._received: list[str] = []
        self._replies = 0
        self._closed = False
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._serve, name=f"stage-controller-sim:{stage.name}",
                                        daemon=True)

    # --- life cycle ---
    def start(self) -> StageControllerSim:
        self._thread.start()
        return self

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop serving (join the thread within `timeout_s`) and close both ends of the pty (idempotent).
        RuntimeError if the thread did not stop in time (it is a daemon: it cannot hold the process)."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        alive = self._thread.is_alive()
        for fd in (self._master, self._slave_hold):
            with contextlib.suppress(OSError):
                os.close(fd)
        if alive:
            raise RuntimeError(f"{self._thread.name} did not stop within {timeout_s} s")

    def __enter__(self) -> StageControllerSim:
        if not self._thread.is_alive():
            self.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # --- test hooks ---
    def inject(self, mode: str, *, command: str | None = None, times: int | None = 1) -> None:
        """Apply fault `mode` ("drop", "mute", "garble", "truncate", "late:<s>", "err:<CODE> <text>") to the
        next `times` requests (every one with None), only to `command` requests if given."""
        name, _, arg = mode.partition(":")
        if name not in FAULT_MODES:
            raise ValueError(f"Expected a fault mode in {list(FAULT_MODES)}, got {mode!r}")
        if name == "late" and not float(arg) >= 0.0:
            raise ValueError(f"Expected late:<seconds>, got {mode!r}")
        if name == "err":
            wire.encode_error(arg.partition(" ")[0], arg.partition(" ")[2])  # validates the code
        if command is not None and command not in wire.COMMANDS:
            raise ValueError(f"Expected a command in {list(wire.COMMANDS)}, got {command!r}")
        if times is not None and times < 1:
            raise ValueError(f"Expected times >= 1 or None, got {times!r}")
        with self._lock:
            self._faults.append(_Fault(name, arg, command, times))

    def clear_faults(self) -> None:
        with self._lock:
            self._faults.clear()

    @property
    def received(self) -> list[str]:
        """Every request line received so far (without its tag), in order."""
        with self._lock:
            return list(self._received)

    @property
    def replies_sent(self) -> int:
        """How many requests have been dealt with (answered, or deliberately not)."""
        with self._lock:
            return self._replies

    def wait_requests(self, count: int, timeout_s: float = 2.0) -> bool:
        """Wait (bounded) until `count` requests have been dealt with; False on timeout."""
        with self._lock:
            return self._lock.wait_for(lambda: self._replies >= count, timeout_s)

    # --- the protocol, without the wire ---
    def handle(self, line: str) -> str:
        """The reply (without LF) to one request line."""
        command, args = wire.split_words(line)
        try:
            if command == "ID?" and not args:
                return wire.sanitise(self.identity) or "?"
            if command == "AXES?" and not args:
                return wire.encode_axes(self.units)
            if command in ("POS?", "TGT?"):
                axes = wire.check_axes_named(args, self.units)
                values = self.stage.position() if command == "POS?" else self.stage.target()
                return wire.encode_triples({axis: values[axis] for axis in axes}, self.units)
            if command == "MOVING?" and not args:
                return "1" if self.stage.is_moving() else "0"
            if command == "STOP" and not args:
                self.stage.stop()
                return "OK"
            if command == "MOV":
                self.stage.move_to(wire.parse_triples(" ".join(args), self.units))
                return "OK"
        except wire.WireFormatError as error:
            return wire.encode_error(error.code, str(error))
        except InterlockError as error:
            if error.code == "soft_limit":
                return wire.encode_error("LIMIT", _message(error))
            return wire.encode_error("INTERLOCK", f"{error.code} {_message(error)}")
        except DeviceError as error:
            if error.code == "stage_stalled":
                return wire.encode_error("STALL", _message(error))
            return wire.encode_error("FAULT", f"{error.code} {_message(error)}")
        except ValueError as error:
            return wire.encode_error("VALUE", str(error))
        return wire.encode_error("SYNTAX", f"unknown request {line[:40]!r}")

    # --- the serving thread ---
    def _serve(self) -> None:
        buffer = bytearray()
        try:
            while not self._stop.is_set():
                readable, _, _ = select.select([self._master], [], [], self.poll_s)
                if not readable:
                    continue
                try:
                    data = os.read(self._master, 4096)
                except BlockingIOError:
                    continue
                if not data:
                    return
                buffer.extend(data)
                while (newline := buffer.find(b"\n")) >= 0 and not self._stop.is_set():
                    raw = bytes(buffer[:newline])
                    del buffer[: newline + 1]
                    self._serve_line(raw)
                if len(buffer) >= wire.MAX_LINE:
                    buffer.clear()
                    self._write(wire.encode_error("SYNTAX", "line too long").encode() + b"\n")
        except OSError as error:
            if not self._stop.is_set() and error.errno not in (errno.EBADF, errno.EIO):
                self.error = error
        except BaseException as error:  # kept for the test to see; the thread ends
            self.error = error

    def _serve_line(self, raw: bytes) -> None:
        tag, text = wire.split_tag(raw.rstrip(b"\r").decode("ascii", errors="replace"))
        command, _ = wire.split_words(text)
        with self._lock:
            self._received.append(text)
            fault = self._take_fault(command)
        try:
            if fault is not None and fault.mode == "drop":
                return
            if fault is not None and fault.mode == "err":
                code, _, message = fault.arg.partition(" ")
                self._write(wire.with_tag(tag, wire.encode_error(code, message)).encode() + b"\n")
                return
            try:
                text.encode("ascii")
                reply = self.handle(text)
            except UnicodeEncodeError:
                reply = wire.encode_error("SYNTAX", "request is not ASCII")
            data = wire.with_tag(tag, reply).encode("ascii") + b"\n"
            if fault is None:
                self._write(data)
            elif fault.mode == "garble":
                self._write(GARBAGE)
            elif fault.mode == "truncate":
                self._write(data[:-1])
            elif fault.mode == "late" and not self._stop.wait(float(fault.arg)):
                self._write(data)
            # "mute": executed, nothing sent
        finally:
            with self._lock:
                self._replies += 1
                self._lock.notify_all()

    def _take_fault(self, command: str) -> _Fault | None:
        for i, fault in enumerate(self._faults):
            if fault.matches(command):
                if fault.times is not None:
                    fault.times -= 1
                    if fault.times <= 0:
                        del self._faults[i]
                return fault
        return None

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        for _ in range(200):  # bounded: a driver that never reads cannot hold the thread
            if not view or self._stop.is_set():
                return
            _, writable, _ = select.select([], [self._master], [], self.poll_s)
            if writable:
                try:
                    view = view[os.write(self._master, view):]
                except BlockingIOError:
                    continue


def _message(error: DeviceError) -> str:
    # DeviceError's text is "<device>: <code>: <message>"; the wire wants the message only.
    return str(error).split(": ", 2)[-1]


def main(argv: Sequence[str] | None = None) -> int:
    """Serve a wall-clock SimStage on a pty until SIGINT/SIGTERM or `--seconds` have passed."""
    parser = argparse.ArgumentParser(prog="python -m devices.drivers.stage_controller_sim",
                                     description="A simulated stage controller on a pseudo-terminal.")
    parser.add_argument("--name", default="stage")
    parser.add_argument("--axes", default="x,y,z", help="comma-separated axis names (default x,y,z)")
    parser.add_argument("--seconds", type=float, default=0.0, help="stop after this long (0: until signalled)")
    args = parser.parse_args(argv)
    axes = [a for a in args.axes.split(",") if a]
    if not axes or not all(wire.is_axis_name(a) for a in axes):
        parser.error(f"bad --axes {args.axes!r}")
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    with StageControllerSim(sim_stage(args.name, WallClock(), axes=axes)) as controller:
        print(controller.port, flush=True)
        deadline = time.monotonic() + args.seconds if args.seconds > 0 else None
        while not done.is_set():
            remaining = None if deadline is None else deadline - time.monotonic()
            if remaining is not None and remaining <= 0:
                break
            done.wait(0.1 if remaining is None else min(0.1, remaining))
        if controller.error is not None:
            print(f"controller error: {controller.error}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
