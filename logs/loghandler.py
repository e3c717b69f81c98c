"""A `logging.Handler` that copies Python log records into the run's `/log` topic (foxglove.Log).

So the log of a run also holds what the program said while it ran, stamped with the run's own
clock (sim time in simulation), next to the ticks it belongs to.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from logs.recorder import Recorder

_LEVELS = ((logging.CRITICAL, 5), (logging.ERROR, 4), (logging.WARNING, 3), (logging.INFO, 2))


def foxglove_level(levelno: int) -> int:
    """The foxglove.Log level (1 DEBUG .. 5 FATAL) of a Python logging level number."""
    return next((value for threshold, value in _LEVELS if levelno >= threshold), 1)


class RecorderHandler(logging.Handler):
    """Writes each record to `recorder` on `/log`, at `clock_ns()` (the run's clock, integer ns).

    Records emitted while the recorder itself is logging are dropped, so a warning from inside
    the recorder cannot recurse; records after the recorder is closed are dropped too.
    """

    def __init__(self, recorder: Recorder, clock_ns: Callable[[], int], level: int = logging.INFO) -> None:
        super().__init__(level)
        self._recorder = recorder
        self._clock_ns = clock_ns
        self._inside = threading.local()

    def emit(self, record: logging.LogRecord) -> None:
        """Write one record (never raises: logging errors go to `handleError`)."""
        if getattr(self._inside, "active", False) or self._recorder.closed:
            return
        self._inside.active = True
        try:
            self._recorder.log(
                foxglove_level(record.levelno),
                self.format(record),
                self._clock_ns(),
                name=record.name,
                file=record.pathname,
                line=record.lineno or 0,
            )
        except Exception:
            self.handleError(record)
        finally:
            self._inside.active = False
