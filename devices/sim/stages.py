"""Simulated stages: every axis travels at its speed in run time (the injected clock), simultaneously.

A stage reports what its controller knows (`position()`: the commanded, quantised path, like a stepper's
step count); the physics uses `true_position()`, which also carries the repeatability error of the last
move of each axis. That error is what an open-loop controller cannot see.

Without motion errors (the ideal world, or the source off) an axis moves at constant speed and is on target
the instant it arrives. With them (`motion`: the paper world, devices.sim.motion) it accelerates and
decelerates, rings on landing and reports on target only once the ring is within the window, loses motion
on a reversal, moves a little with the other axes (straightness, crosstalk), and W4 drifts thermally.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from devices.clock import NS_PER_S, Clock
from devices.protocols import DeviceError, InterlockError
from devices.sim.config import AxisConfig
from devices.sim.error_budget import MotionErrors
from devices.sim.motion import MotionSegment, StageMotion

Guard = Callable[["SimStage", Mapping[str, float]], None]
"""A check run on every move command with the full new target; raises InterlockError to refuse it."""


@dataclass(frozen=True)
class _Segment:
    """One axis's straight move: from start to end (axis unit), starting at t0_ns, taking duration_s."""

    start: float
    end: float
    true_start: float
    true_end: float
    t0_ns: int
    duration_s: float

    def fraction(self, t_ns: int) -> float:
        if self.duration_s <= 0.0:
            return 1.0
        return min(max((t_ns - self.t0_ns) / NS_PER_S / self.duration_s, 0.0), 1.0)

    def at(self, t_ns: int) -> tuple[float, float]:
        """(reported, true) position at t_ns."""
        f = self.fraction(t_ns)
        reported = self.start + f * (self.end - self.start)
        return reported, self.true_start + f * (self.true_end - self.true_start)

    def end_ns(self) -> int:
        return self.t0_ns + round(self.duration_s * NS_PER_S)


def _static(value: float, true_value: float, t_ns: int) -> _Segment:
    return _Segment(value, value, true_value, true_value, t_ns, 0.0)


def quantise(value: float, resolution: float) -> float:
    """`value` rounded to the nearest multiple of `resolution` (the command quantum)."""
    return round(round(value / resolution) * resolution, 12)


class SimStage:
    """A simulated multi-axis stage implementing `devices.protocols.Stage`.

    Args:
        name: device name ("w1", "w4", "w5").
        axes: axis configs by name, in order.
        start: start position of every axis (axis unit).
        clock: the run's clock.
        rng: draws the landing errors.
        before_command: called before any command changes the motion (lets the physics catch up first).
        guards: interlocks run on every move with the full new target.
        motion: the motion error table (scaled), or None for a rigid, ideal stage (the ideal world).
        motion_rng: the motion source's own stream (SimCell.error_rng["motion"]); the stage draws its
            per-trial errors from it at construction. Needed with `motion`.
        drifts: the stage drifts thermally against W1 (W4), with `motion`.
    """

    def __init__(
        self,
        name: str,
        axes: Mapping[str, AxisConfig],
        start: Mapping[str, float],
        clock: Clock,
        rng: np.random.Generator,
        *,
        before_command: Callable[[], None] | None = None,
        guards: Sequence[Guard] = (),
        motion: MotionErrors | None = None,
        motion_rng: np.random.Generator | None = None,
        drifts: bool = False,
    ) -> None:
        missing = set(axes) - set(start)
        if missing:
            raise ValueError(f"Expected a start position for every axis of {name}, missing {sorted(missing)}")
        self.name = name
        self.axes = tuple(axes)
        self._cfg = dict(axes)
        self._clock = clock
        self._rng = rng
        self._before_command = before_command
        self._guards = list(guards)
        now = clock.now_ns()
        self._targets = {a: float(start[a]) for a in self.axes}
        self._segments = {a: _static(float(start[a]), float(start[a]), now) for a in self.axes}
        # With motion errors the axes move along MotionSegments instead (and _segments stays unused).
        self._motion: StageMotion | None = None
        self._moves: dict[str, MotionSegment] = {}
        if motion is not None:
            if motion_rng is None:
                raise ValueError(f"{name}: expected motion_rng with the motion errors")
            self._motion = StageMotion(motion, axes, self._targets, now, motion_rng, drifts=drifts)
            self._moves = {a: MotionSegment.static(float(start[a]), float(start[a]), now) for a in self.axes}
        self._hold_until_ns = 0
        self._stall_at_ns: int | None = None
        self._timeout_at_ns: int | None = None
        self._timeout_extra_s = 0.0

    # --- fault hooks (set by the cell from the fault schedule) ---
    def schedule_stall(self, at_ns: int) -> None:
        """From `at_ns` on the stage stops where it is and refuses further moves (DeviceError)."""
        self._stall_at_ns = at_ns

    def schedule_timeout(self, at_ns: int, extra_s: float) -> None:
        """The first move commanded at or after `at_ns` reports moving `extra_s` longer than it takes."""
        self._timeout_at_ns = at_ns
        self._timeout_extra_s = extra_s

    def add_guard(self, guard: Guard) -> None:
        """Add an interlock checked on every move command."""
        self._guards.append(guard)

    # --- Stage protocol ---
    def position(self) -> dict[str, float]:
        """Reported position of every axis now (mm or deg): the commanded path, quantised targets."""
        t = self._effective_ns(self._clock.now_ns())
        if self._motion is not None:
            return {a: self._moves[a].at(t)[0] for a in self.axes}
        return {a: self._segments[a].at(t)[0] for a in self.axes}

    def true_position(self, t_ns: int | None = None) -> dict[str, float]:
        """Physical position of every axis at `t_ns` (default now), including the landing error (and with
        motion errors the ring, backlash, crosstalk and drift)."""
        t_real = self._clock.now_ns() if t_ns is None else t_ns
        t = self._effective_ns(t_real)
        if self._motion is not None:
            # Drift is thermal: it goes on with time, also on a stalled stage.
            return self._motion.true_positions([self._moves[a].at(t) for a in self.axes], t_real)
        return {a: self._segments[a].at(t)[1] for a in self.axes}

    def target(self) -> dict[str, float]:
        """The last commanded (quantised) position of every axis."""
        return dict(self._targets)

    def move_to(self, targets: Mapping[str, float]) -> None:
        """Start an absolute move of the named axes (quantised to the resolution); others keep their targets.

        Raises ValueError for unknown axes or non-finite targets, InterlockError (code "soft_limit" or a
        guard's code) for a refused move, DeviceError "stage_stalled" once the stage has stalled. A refused
        command changes nothing.
        """
        now = self._clock.now_ns()
        for axis, value in targets.items():
            if axis not in self._cfg:
                raise ValueError(f"{self.name}: unknown axis {axis!r}; axes are {list(self.axes)}")
            if not math.isfinite(value):
                raise ValueError(f"{self.name}: expected a finite target for {axis}, got {value!r}")
        if self._stalled(now):
            raise DeviceError(self.name, "stage_stalled", f"stage stalled at t={self._stall_at_ns} ns")
        if self._before_command is not None:
            self._before_command()
        new = {axis: quantise(float(value), self._cfg[axis].resolution) for axis, value in targets.items()}
        for axis, value in new.items():
            cfg = self._cfg[axis]
            if not cfg.min <= value <= cfg.max:
                raise InterlockError(
                    self.name, "soft_limit",
                    f"{axis} target {value:.6g} outside soft limit [{cfg.min:g}, {cfg.max:g}]",
                )
        full = {**self._targets, **new}
        for guard in self._guards:
            guard(self, full)
        longest_s = self._plan_moves(new, now) if self._motion is not None else self._plan_segments(new, now)
        if self._timeout_at_ns is not None and now >= self._timeout_at_ns and new:
            self._hold_until_ns = now + round((longest_s + self._timeout_extra_s) * NS_PER_S)
            self._timeout_at_ns = None

    def is_moving(self) -> bool:
        """True while any axis travels (or a stage-timeout fault holds the move open)."""
        now = self._clock.now_ns()
        if self._stalled(now):
            return False
        if now < self._hold_until_ns:
            return True
        if self._motion is not None:
            return any(s.busy(now) for s in self._moves.values())
        return any(s.fraction(now) < 1.0 for s in self._segments.values())

    def stop(self) -> None:
        """Stop every axis where it is now (idempotent; works on a stalled stage)."""
        if self._before_command is not None:
            self._before_command()
        now = self._clock.now_ns()
        t = self._effective_ns(now)
        for axis in self.axes:
            if self._motion is not None:
                # Where the axis truly is, ring included; the ring stops with it (held by the servo).
                reported, true = self._moves[axis].at(t)
                self._moves[axis] = MotionSegment.static(reported, true, now)
                self._targets[axis] = reported
                continue
            reported, true = self._segments[axis].at(t)
            self._segments[axis] = _static(reported, true, now)
            self._targets[axis] = reported
        self._hold_until_ns = 0

    # --- internals ---
    def _plan_segments(self, new: Mapping[str, float], now: int) -> float:
        """Start the constant-speed moves of the axes in `new` (rigid stage); the longest one's duration, s."""
        longest_s = 0.0
        for axis, value in new.items():
            segment = self._segments[axis]
            reported, true = segment.at(now)
            moving = segment.fraction(now) < 1.0
            if value == self._targets[axis] and not moving:
                continue  # already there: no motion, no new landing error
            cfg = self._cfg[axis]
            landing = value + float(self._rng.normal(0.0, cfg.repeatability_sigma))
            duration_s = abs(value - reported) / cfg.speed_per_s
            if duration_s == 0.0:
                duration_s = abs(landing - true) / cfg.speed_per_s  # only the landing error changes
            self._segments[axis] = _Segment(reported, value, true, landing, now, duration_s)
            self._targets[axis] = value
            longest_s = max(longest_s, duration_s)
        return longest_s

    def _plan_moves(self, new: Mapping[str, float], now: int) -> float:
        """Start the moves of the axes in `new` with the motion errors; the longest one's time to on target, s."""
        assert self._motion is not None
        longest_s = 0.0
        for axis, value in new.items():
            segment = self._moves[axis]
            reported, true = segment.at(now)
            if value == self._targets[axis] and not segment.busy(now):
                continue  # already there: no motion, no new landing error
            cfg = self._cfg[axis]
            # The landing error from the stage's own stream, as in the ideal world.
            landing = value + float(self._rng.normal(0.0, cfg.repeatability_sigma))
            move = self._motion.plan(axis, reported, value, true, landing, now, cfg.speed_per_s)
            self._moves[axis] = move
            self._targets[axis] = value
            longest_s = max(longest_s, move.duration_s())
        return longest_s

    def _stalled(self, now_ns: int) -> bool:
        return self._stall_at_ns is not None and now_ns >= self._stall_at_ns

    def _effective_ns(self, t_ns: int) -> int:
        # A stalled stage froze at the stall time: later positions are the position then.
        if self._stall_at_ns is not None:
            return min(t_ns, self._stall_at_ns)
        return t_ns

    def true_speed(self, t_ns: int) -> dict[str, float]:
        """Each axis's true speed at `t_ns` (axis unit/s): constant along a segment, 0 when at rest."""
        if self._motion is not None:
            return self._motion_speeds(t_ns)
        out = {}
        for axis, segment in self._segments.items():
            moving = segment.duration_s > 0.0 and segment.fraction(t_ns) < 1.0 and not self._stalled(t_ns)
            out[axis] = abs(segment.true_end - segment.true_start) / segment.duration_s if moving else 0.0
        return out

    def next_change_ns(self, t_ns: int) -> int | None:
        """The next time after `t_ns` at which some axis stops travelling (with motion errors: ends its
        profile or its ring, or W4's drift takes a step), or None."""
        if self._motion is not None:
            ends = [e for s in self._moves.values() for e in (s.profile_end_ns, s.ring_end_ns) if e > t_ns]
            drift_ns = self._motion.drift.next_step_ns(t_ns)
            if drift_ns is not None:
                ends.append(drift_ns)
        else:
            ends = [s.end_ns() for s in self._segments.values() if s.end_ns() > t_ns]
        if self._stall_at_ns is not None and self._stall_at_ns > t_ns:
            ends.append(self._stall_at_ns)
        return min(ends) if ends else None

    def _motion_speeds(self, t_ns: int) -> dict[str, float]:
        """Upper bounds of each axis's true speed from `t_ns` to the next change (unit/s), motion errors on."""
        assert self._motion is not None
        if self._stalled(t_ns):
            return dict.fromkeys(self.axes, 0.0)
        moves = [self._moves[a] for a in self.axes]
        return self._motion.true_speeds([m.true_speed_bound(t_ns) for m in moves],
                                        [m.reported_speed_bound(t_ns) for m in moves])
