"""One run's log file: written under a name that says it is partial, renamed into place when complete.

- While the run lives, the log is `<stem>.partial<suffix>` (e.g. `run.partial.mcap`), locked (flock) so a
  second run asking for the same `--out` is refused; a complete older log at `--out` stays untouched until
  the new one is finished and renamed over it. A killed run leaves the partial file (`cell logs recover`
  salvages it) and the older log as they were.
- No write may end the run with a traceback: the first failure (disk full, a file-size limit, an I/O
  error) is kept, later writes are dropped, and the runner answers it with the safe stop (the assembly
  must not continue unlogged). Then `finish()` writes a small fallback log beside the requested path (or,
  failing that, in the temporary folder): metadata, attachments and the last messages, kept in memory.
"""

from __future__ import annotations

import collections
import contextlib
import errno
import fcntl
import logging
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np

from cell.errors import ConfigError
from logs.recorder import FrameEncodingError, Recorder

log = logging.getLogger(__name__)

# Messages kept in memory for a fallback log: the last ones of every topic but the frames (~1 MB).
FALLBACK_MESSAGES = 4000


class LogInUseError(ConfigError):
    """The requested log is being written by another live run (exit 2 before anything moves)."""


def partial_path(out: Path) -> Path:
    """Where the log of a run still going (or killed) lies: `run.mcap` -> `run.partial.mcap`."""
    return out.with_name(f"{out.stem}.partial{out.suffix}")


def fallback_path(out: Path) -> Path:
    """Where the fallback log goes when the log could not be written: `run.mcap` -> `run.fallback.mcap`."""
    return out.with_name(f"{out.stem}.fallback{out.suffix}")


def _why(error: BaseException) -> str:
    if isinstance(error, OSError) and error.errno is not None:
        name = errno.errorcode.get(error.errno, str(error.errno))
        return f"{name}: {error.strerror or error}"
    return f"{type(error).__name__}: {error}"


class RunLog:
    """The guarded recorder of one run. `error` is None while the log is whole."""

    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        self.partial = partial_path(self.out)
        self.error: str | None = None
        self.written: Path | None = None  # the file that holds the log once finished
        self._metadata: list[tuple[str, dict[str, str]]] = []
        self._attachments: list[tuple[str, str, bytes]] = []
        self._recent: collections.deque[tuple[str, dict[str, Any], int]] = collections.deque(maxlen=FALLBACK_MESSAGES)
        self._file: IO[bytes] | None = None
        self._rec: Recorder | None = None

    # --- open ----------------------------------------------------------------------------

    def open(self) -> None:
        """Create (without truncating first) and lock the partial file; LogInUseError if another run holds it."""
        self.out.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.partial, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise LogInUseError(f"{self.out}: another run is writing this log (its partial file "
                                f"{self.partial.name} is locked); choose another --out or wait for it") from None
        os.ftruncate(fd, 0)
        self._file = os.fdopen(fd, "wb")
        try:
            self._rec = Recorder(self._file)
        except Exception as error:  # noqa: BLE001 - e.g. disk full at the header: the run still runs safely
            self._fail(error)

    # --- writing (never raises) ------------------------------------------------------------

    @property
    def failed(self) -> bool:
        return self.error is not None

    def _fail(self, error: BaseException) -> None:
        if self.error is None:
            self.error = _why(error)
            log.error("the log %s failed: %s", self.partial, self.error)

    def _guard(self, fn: Any, *args: Any, **kwargs: Any) -> None:
        if self._rec is None or self.error is not None:
            return
        try:
            fn(*args, **kwargs)
        except FrameEncodingError as error:
            # the frame is replaced in the log by an ERROR message; the log itself is whole
            log.warning("%s", error)
        except Exception as error:  # noqa: BLE001 - a log failure ends the run in the safe stop, not here
            self._fail(error)

    def write(self, topic: str, payload: dict[str, Any], log_time_ns: int) -> None:
        self._recent.append((topic, payload, log_time_ns))
        if self._rec is not None:
            self._guard(self._rec.write, topic, payload, log_time_ns)

    def frame(self, camera: str, image: np.ndarray, log_time_ns: int, **kwargs: Any) -> None:
        if self._rec is not None:
            self._guard(self._rec.frame, camera, image, log_time_ns, **kwargs)

    def log(self, level: str, message: str, log_time_ns: int, *, name: str = "") -> None:
        if self._rec is not None:
            self._guard(self._rec.log, level, message, log_time_ns, name=name)

    def metadata(self, name: str, data: Mapping[str, str]) -> None:
        self._metadata.append((name, dict(data)))
        if self._rec is not None:
            self._guard(self._rec.metadata, name, data)

    def attachment(self, name: str, media_type: str, data: bytes) -> None:
        self._attachments.append((name, media_type, data))
        if self._rec is not None:
            self._guard(self._rec.attachment, name, media_type, data)

    # --- finish ----------------------------------------------------------------------------

    def finish(self, summary: dict[str, Any], log_time_ns: int) -> None:
        """Write the run's summary and close the log; rename it into place if whole, else leave the partial
        file and write the fallback. Sets `written` (None if nothing could be written) and `error`."""
        self.write("/run/summary", summary, log_time_ns)
        if self._rec is not None:
            try:
                self._rec.close()
            except FrameEncodingError as error:
                log.warning("%s", error)
            except Exception as error:  # noqa: BLE001
                self._fail(error)
        if self._file is not None:
            try:
                self._file.flush()
                if self.error is None:
                    os.replace(self.partial, self.out)
                    self.written = self.out
            except OSError as error:
                self._fail(error)
            finally:
                with contextlib.suppress(OSError):
                    self._file.close()  # closing releases the lock
        if self.written is None:
            self.written = self._write_fallback()

    def abandon(self) -> None:
        """Close without finishing (the run never started): the partial file is removed."""
        if self._file is not None:
            with contextlib.suppress(OSError):
                self.partial.unlink()
            with contextlib.suppress(OSError):
                self._file.close()

    def _write_fallback(self) -> Path | None:
        """The essentials kept in memory, as a small valid MCAP beside `out` or in the temporary folder."""
        for target in (fallback_path(self.out), Path(tempfile.gettempdir()) / fallback_path(self.out).name):
            try:
                with open(target, "wb") as file, Recorder(file) as rec:
                    for name, data in self._metadata:
                        rec.metadata(name, data)
                    for name, media_type, content in self._attachments:
                        rec.attachment(name, media_type, content)
                    for topic, payload, log_time_ns in self._recent:
                        rec.write(topic, payload, log_time_ns)
                return target
            except Exception as error:  # noqa: BLE001 - try the next place; say so if none works
                log.error("fallback log %s: %s", target, _why(error))
                with contextlib.suppress(OSError):
                    target.unlink()
        return None
