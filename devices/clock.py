"""The one clock of a run. Devices read it; only the runner advances it."""

from __future__ import annotations

import time
from typing import Protocol

NS_PER_S = 1_000_000_000


class Clock(Protocol):
    """Time source injected into every device and leaf; nothing in a tick path reads the OS clock."""

    def now_ns(self) -> int:
        """Current time of the run, integer nanoseconds since the run started."""
        ...

    def advance(self, dt_s: float) -> None:
        """Let `dt_s` seconds of run time pass (sleeps for a wall clock, jumps for a simulated one)."""
        ...


class SimClock:
    """Simulated time: starts at 0 and moves only when the runner advances it."""

    def __init__(self) -> None:
        self._now_ns = 0

    def now_ns(self) -> int:
        return self._now_ns

    def now_s(self) -> float:
        return self._now_ns / NS_PER_S

    def advance(self, dt_s: float) -> None:
        if not dt_s >= 0.0:
            raise ValueError(f"Expected a non-negative time step in seconds, got {dt_s!r}")
        self._now_ns += round(dt_s * NS_PER_S)


class WallClock:
    """Wall time for real hardware (or `--realtime` pacing): `advance` sleeps until the step has passed."""

    def __init__(self) -> None:
        self._start_ns = time.monotonic_ns()
        self._target_ns = 0

    def now_ns(self) -> int:
        return time.monotonic_ns() - self._start_ns

    def now_s(self) -> float:
        return self.now_ns() / NS_PER_S

    def advance(self, dt_s: float) -> None:
        if not dt_s >= 0.0:
            raise ValueError(f"Expected a non-negative time step in seconds, got {dt_s!r}")
        self._target_ns += round(dt_s * NS_PER_S)
        wait_ns = self._target_ns - self.now_ns()
        if wait_ns > 0:
            time.sleep(wait_ns / NS_PER_S)
