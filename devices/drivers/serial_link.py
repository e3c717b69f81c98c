"""A line link over a file descriptor: a serial port, a USB-serial adapter or a pseudo-terminal.

Plain `os.read`/`os.write` on a non-blocking fd with `select` for the timeouts (no pyserial needed; a
pyserial `Serial` works too, through `FdLink(port.fileno(), owns_fd=False)`). `open_port` puts the
terminal in raw mode (no echo, no line editing, no CR/LF translation) at the given baud rate.

Wire deadlines are wall time by nature: the controller at the other end keeps real time whatever clock
the run uses (a simulated run clock does not move while a call waits), so the link measures its timeouts
with an injected wall-time function (`time.monotonic` by default), never the run clock.
"""

from __future__ import annotations

import errno
import os
import select
import termios
import time
import tty
from collections.abc import Callable
from typing import Protocol

from devices.drivers.stage_wire import MAX_LINE

WallTime = Callable[[], float]
"""Seconds of wall time from an arbitrary origin (time.monotonic)."""


class LinkError(OSError):
    """The link failed; the subclasses say how."""


class LinkTimeoutError(LinkError):
    """No complete line arrived (or could not be sent) within the timeout."""


class LinkClosedError(LinkError):
    """The other end is gone (EOF, EIO on a pty whose controller closed, a closed fd)."""


class LinkGarbageError(LinkError):
    """Bytes that are not a line of the protocol (not ASCII, or too long)."""


class LineLink(Protocol):
    """What a line-protocol driver needs of its transport."""

    def write_line(self, text: str, timeout_s: float) -> None: ...

    def read_line(self, timeout_s: float) -> str: ...

    def discard_input(self) -> int: ...

    def close(self) -> None: ...


BAUD_RATES = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600)


def configure_raw(fd: int, baud: int) -> None:
    """Raw mode (cfmakeraw) at `baud`, 8N1, receiver on, modem lines ignored."""
    speed = getattr(termios, f"B{baud}", None)
    if baud not in BAUD_RATES or speed is None:
        raise ValueError(f"Expected a baud rate in {list(BAUD_RATES)}, got {baud!r}")
    tty.setraw(fd, termios.TCSANOW)
    attrs = termios.tcgetattr(fd)
    attrs[2] |= termios.CLOCAL | termios.CREAD  # cflag
    attrs[4] = speed  # ispeed
    attrs[5] = speed  # ospeed
    termios.tcsetattr(fd, termios.TCSANOW, attrs)


class FdLink:
    """Lines over a non-blocking file descriptor.

    Args:
        fd: an open, readable and writable descriptor (made non-blocking here).
        owns_fd: close `fd` on `close()`.
        wall_s: the wall-time function the timeouts are measured with.
    """

    def __init__(self, fd: int, *, owns_fd: bool = True, wall_s: WallTime = time.monotonic) -> None:
        self.fd = fd
        self._owns = owns_fd
        self._wall_s = wall_s
        self._buffer = bytearray()
        self._closed = False
        os.set_blocking(fd, False)

    @classmethod
    def open_port(cls, path: str, *, baud: int = 115200, wall_s: WallTime = time.monotonic) -> FdLink:
        """Open a serial device (or a pty's slave path) read-write, raw, at `baud`."""
        fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            if os.isatty(fd):
                configure_raw(fd, baud)
                termios.tcflush(fd, termios.TCIOFLUSH)
        except BaseException:
            os.close(fd)
            raise
        return cls(fd, owns_fd=True, wall_s=wall_s)

    # --- LineLink ---
    def write_line(self, text: str, timeout_s: float) -> None:
        """Send `text` and LF, waiting at most `timeout_s` for the port to take it."""
        data = text.encode("ascii") + b"\n"
        if len(data) > MAX_LINE:
            raise LinkGarbageError(f"request of {len(data)} bytes is longer than {MAX_LINE}")
        deadline = self._wall_s() + timeout_s
        view = memoryview(data)
        while view:
            self._check_open()
            remaining = deadline - self._wall_s()
            if remaining <= 0.0:
                raise LinkTimeoutError(f"could not send {text!r} within {timeout_s:g} s")
            _, writable, _ = select.select([], [self.fd], [], remaining)
            if not writable:
                continue
            try:
                sent = os.write(self.fd, view)
            except BlockingIOError:
                continue
            except OSError as error:
                raise self._os_error(error) from error
            view = view[sent:]

    def read_line(self, timeout_s: float) -> str:
        """The next line (without CR/LF), waiting at most `timeout_s` for it to be complete."""
        deadline = self._wall_s() + timeout_s
        while True:
            newline = self._buffer.find(b"\n")
            if newline >= 0:
                raw = bytes(self._buffer[:newline])
                del self._buffer[: newline + 1]
                return self._decode(raw)
            if len(self._buffer) >= MAX_LINE:
                head = bytes(self._buffer[:32])
                self._buffer.clear()
                raise LinkGarbageError(f"no line end within {MAX_LINE} bytes (starts {head!r})")
            self._check_open()
            remaining = deadline - self._wall_s()
            if remaining <= 0.0:
                partial = f" (got {bytes(self._buffer)!r} so far)" if self._buffer else ""
                raise LinkTimeoutError(f"no complete line within {timeout_s:g} s{partial}")
            readable, _, _ = select.select([self.fd], [], [], remaining)
            if readable:
                self._fill()

    def discard_input(self) -> int:
        """Drop whatever has arrived unasked (a late reply to a timed-out request); the bytes dropped."""
        dropped = len(self._buffer)
        self._buffer.clear()
        for _ in range(64):  # bounded: a peer that never stops talking cannot hold us here
            self._check_open()
            readable, _, _ = select.select([self.fd], [], [], 0.0)
            if not readable:
                break
            dropped += self._fill()
            self._buffer.clear()
        return dropped

    def close(self) -> None:
        """Close the descriptor if this link owns it (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self._owns:
            os.close(self.fd)

    @property
    def closed(self) -> bool:
        return self._closed

    # --- internals ---
    def _check_open(self) -> None:
        if self._closed:
            raise LinkClosedError("the link is closed")

    def _fill(self) -> int:
        try:
            data = os.read(self.fd, 4096)
        except BlockingIOError:
            return 0
        except OSError as error:
            raise self._os_error(error) from error
        if not data:
            raise LinkClosedError("end of file: the other end closed the line")
        self._buffer.extend(data)
        return len(data)

    @staticmethod
    def _os_error(error: OSError) -> LinkError:
        if error.errno in (errno.EIO, errno.EBADF, errno.ENXIO, errno.EPIPE, errno.ENODEV):
            return LinkClosedError(f"the line is gone: {error}")
        return LinkError(error.errno, f"{error.strerror}")

    @staticmethod
    def _decode(raw: bytes) -> str:
        if raw.endswith(b"\r"):
            raw = raw[:-1]
        try:
            text = raw.decode("ascii")
        except UnicodeDecodeError:
            raise LinkGarbageError(f"not ASCII: {raw[:32]!r}") from None
        if any(not (" " <= ch <= "~") for ch in text):
            raise LinkGarbageError(f"control characters in {raw[:32]!r}")
        return text
