"""The motion error source: how a real precision stage moves (table `MotionErrors`, [sim.errors.motion]).

One `StageMotion` per stage, drawn per trial from the source's own random stream. It plans each axis's
move as a `MotionSegment`:
- a rest-to-rest speed profile: accelerate at `acceleration_mm_s2`, cruise at the axis's speed if the move
  is long enough (trapezoid), decelerate (a triangle for a short move);
- a landing ring after the profile ends: a damped oscillation `A exp(-t/tau) sin(2 pi f t)` about the
  landing, starting in the move's direction (an overshoot). Its amplitude is `ring_um` times the move's
  peak speed over the axis's speed: the ring is the servo's following error let go at the end of the move,
  and a velocity loop's following error grows with the speed (a datasheet's velocity error constant), so
  a full-speed move rings with `ring_um` and a 1 um servo step, which peaks at ~5 % of the speed, barely
  rings. The controller reports on target once the ring's envelope is within `on_target_window_um`;
- backlash: each linear axis has a lost motion drawn 0..`backlash_um`; the true position lags the
  reported one by it after a reversal (a play of that width between the screw and the carriage);
- straightness and crosstalk: each axis's true position moves by a per-trial coefficient (uniform
  +-`crosstalk_um_per_mm`) times each other axis's displacement from its start (a repeatable function of
  position, as straightness is: a move out and back returns);
- thermal drift (the stage built with `drifts`, W4 against W1): the true x, y, z drift linearly in time
  at per-trial rates (uniform +-`drift_um_per_min`), in steps of 1 nm.

Units: a stage's axis unit (mm for x, y, z; deg for theta_*). The table's um figures are read as
1/1000 of the axis unit for every axis (deg/1000 on a rotary one), `acceleration_mm_s2` as unit/s^2.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from devices.clock import NS_PER_S
from devices.sim.config import AxisConfig
from devices.sim.error_budget import MotionErrors

UM_PER_UNIT = 1000.0
"""The table's um per axis unit (mm; for a rotary axis deg/1000 per deg)."""

RING_TAIL_UNIT = 1e-6
"""The ring is dropped once its envelope is below this (axis unit: 1 nm), below the contact resolution."""

DRIFT_STEP_UNIT = 1e-6
"""The drift's step, axis unit (1 nm): below the contact resolution (~4 nm, devices.sim.world)."""


_MIN_PER_S = 1.0 / 60.0


def rotary(axis: str) -> bool:
    """True for a rotary axis (theta_*: deg), False for a linear one (mm)."""
    return axis.startswith("theta")


@dataclass(frozen=True)
class Profile:
    """A rest-to-rest move of `distance` (axis unit): accelerate, cruise at `peak_speed` if reached, decelerate.

    Attributes:
        distance: travel, axis unit (>= 0).
        peak_speed: the highest speed reached, unit/s (the axis's speed for a trapezoid).
        accel: acceleration and deceleration, unit/s^2.
        duration_s: the whole move, s.
    """

    distance: float
    peak_speed: float
    accel: float
    duration_s: float

    @classmethod
    def plan(cls, distance: float, speed: float, accel: float) -> Profile:
        """The fastest profile over `distance` with at most `speed` (unit/s) and `accel` (unit/s^2)."""
        if distance <= 0.0:
            return cls(0.0, 0.0, accel, 0.0)
        if distance >= speed * speed / accel:  # long enough to reach the speed: trapezoid
            return cls(distance, speed, accel, distance / speed + speed / accel)
        peak = math.sqrt(distance * accel)  # triangle
        return cls(distance, peak, accel, 2.0 * peak / accel)

    def speed_bound(self, t_s: float) -> float:
        """An upper bound of the speed from `t_s` after the start to the end (unit/s): the peak speed until
        the deceleration begins, then the speed at `t_s` (it only falls from there)."""
        left_s = self.duration_s - t_s
        if left_s <= 0.0:
            return 0.0
        return min(self.peak_speed, self.accel * left_s)

    def share(self, t_s: float) -> float:
        """Share of the distance covered `t_s` after the start (0..1)."""
        if t_s >= self.duration_s or self.distance <= 0.0:
            return 1.0
        if t_s <= 0.0:
            return 0.0
        ramp_s = self.peak_speed / self.accel
        if t_s < ramp_s:
            covered = 0.5 * self.accel * t_s * t_s
        elif t_s <= self.duration_s - ramp_s:
            covered = 0.5 * self.peak_speed * ramp_s + self.peak_speed * (t_s - ramp_s)
        else:
            left_s = self.duration_s - t_s
            covered = self.distance - 0.5 * self.accel * left_s * left_s
        return min(max(covered / self.distance, 0.0), 1.0)


@dataclass(frozen=True)
class Ring:
    """The landing's damped ring `amplitude exp(-t/decay_s) sin(omega t)`, t from the profile's end.

    Attributes:
        amplitude: signed peak envelope, axis unit (the sign: the move's direction, an overshoot first).
        omega_rad_s: angular frequency, rad/s.
        decay_s: decay time constant, s.
    """

    amplitude: float
    omega_rad_s: float
    decay_s: float

    def offset(self, t_s: float) -> float:
        """The ring's displacement `t_s` after the profile ended (axis unit)."""
        return self.amplitude * math.exp(-t_s / self.decay_s) * math.sin(self.omega_rad_s * t_s)

    def within_s(self, window: float) -> float:
        """Time after the profile's end from which the envelope stays within `window` (axis unit), s."""
        size = abs(self.amplitude)
        return self.decay_s * math.log(size / window) if size > window else 0.0

    def speed_bound(self, t_s: float) -> float:
        """An upper bound of the ring's speed from `t_s` on (unit/s): the envelope times (omega + 1/decay)."""
        return abs(self.amplitude) * math.exp(-max(t_s, 0.0) / self.decay_s) * (self.omega_rad_s + 1.0 / self.decay_s)


_NO_RING = Ring(0.0, 1.0, 1.0)


@dataclass(frozen=True)
class MotionSegment:
    """One axis's move with the motion errors: its profile, then its ring (times in ns of run time).

    `start`/`end` are the reported (commanded) positions, `true_start`/`true_end` the axis's own true ones
    (landing error and backlash included; crosstalk and drift are the stage's, added on top).
    """

    start: float
    end: float
    true_start: float
    true_end: float
    t0_ns: int
    profile: Profile
    ring: Ring
    profile_end_ns: int
    settled_ns: int
    ring_end_ns: int

    @classmethod
    def static(cls, value: float, true_value: float, t_ns: int) -> MotionSegment:
        """An axis at rest at `value` (reported) and `true_value` (true)."""
        return cls(value, value, true_value, true_value, t_ns, Profile(0.0, 0.0, 1.0, 0.0), _NO_RING,
                   t_ns, t_ns, t_ns)

    def at(self, t_ns: int) -> tuple[float, float]:
        """(reported, true) position at t_ns, axis unit; the true one rings after the profile's end."""
        if t_ns >= self.profile_end_ns:
            true = self.true_end
            if t_ns < self.ring_end_ns:
                true += self.ring.offset((t_ns - self.profile_end_ns) / NS_PER_S)
            return self.end, true
        share = self.profile.share((t_ns - self.t0_ns) / NS_PER_S)
        return (self.start + share * (self.end - self.start),
                self.true_start + share * (self.true_end - self.true_start))

    def busy(self, t_ns: int) -> bool:
        """True until the controller reports on target (profile done, ring within the window)."""
        return t_ns < self.settled_ns

    def duration_s(self) -> float:
        """From the command to on target, s."""
        return (self.settled_ns - self.t0_ns) / NS_PER_S

    def reported_speed_bound(self, t_ns: int) -> float:
        """Upper bound of the reported speed from t_ns to the profile's end (unit/s)."""
        if t_ns >= self.profile_end_ns:
            return 0.0
        return self.profile.speed_bound((t_ns - self.t0_ns) / NS_PER_S)

    def true_speed_bound(self, t_ns: int) -> float:
        """Upper bound of the axis's own true speed from t_ns to its next change (unit/s)."""
        if t_ns < self.profile_end_ns:
            if self.profile.distance <= 0.0:
                return 0.0
            speed = self.profile.speed_bound((t_ns - self.t0_ns) / NS_PER_S)
            return abs(self.true_end - self.true_start) * speed / self.profile.distance
        if t_ns < self.ring_end_ns:
            return self.ring.speed_bound((t_ns - self.profile_end_ns) / NS_PER_S)
        return 0.0


class Drift:
    """A linear drift in time (each axis at its own rate), taken in steps of at most `DRIFT_STEP_UNIT`.

    Between steps the stage is at rest for the contact physics (its speed bound stays 0, so a stage at rest
    costs nothing to integrate); each step is a change (`next_step_ns`). The staircase stays within one
    step (1 nm) of the straight line, below the contact resolution.

    Args:
        rate_per_s: drift rate of each axis, unit/s.
        t0_ns: when the drift starts (the trial's start).
    """

    def __init__(self, rate_per_s: Mapping[str, float], t0_ns: int) -> None:
        self.rate_per_s = dict(rate_per_s)
        self.t0_ns = t0_ns
        fastest = max((abs(r) for r in self.rate_per_s.values()), default=0.0)
        self.step_ns = max(1, round(DRIFT_STEP_UNIT / fastest * NS_PER_S)) if fastest > 0.0 else 0

    def elapsed_s(self, t_ns: int) -> float:
        """The drift's time at `t_ns`: the time since t0 down to the last step, s."""
        if self.step_ns == 0 or t_ns <= self.t0_ns:
            return 0.0
        return (t_ns - self.t0_ns) // self.step_ns * self.step_ns / NS_PER_S

    def next_step_ns(self, t_ns: int) -> int | None:
        """The first step after `t_ns`, or None without drift."""
        if self.step_ns == 0:
            return None
        if t_ns < self.t0_ns:
            return self.t0_ns + self.step_ns
        return self.t0_ns + ((t_ns - self.t0_ns) // self.step_ns + 1) * self.step_ns


class StageMotion:
    """One stage's motion errors for a trial: the draws, the backlash state, and each move's plan.

    Args:
        errors: the motion table, magnitudes already scaled by the severity (SimConfig.error_table).
        axes: the stage's axes by name, in order.
        start: each axis's position at the trial's start (crosstalk counts displacements from it).
        t0_ns: the trial's start (drift counts time from it).
        rng: the motion source's stream; draws, in this order: each linear axis's lost motion (axis
            order), each ordered pair's crosstalk (axis order, then the other axis's order), and if
            `drifts` each axis's drift rate.
        drifts: True for the stage that drifts thermally against W1 (W4).
    """

    def __init__(self, errors: MotionErrors, axes: Mapping[str, AxisConfig], start: Mapping[str, float],
                 t0_ns: int, rng: np.random.Generator, *, drifts: bool = False) -> None:
        self.errors = errors
        names = tuple(axes)
        self.axes = names
        self._start = tuple(float(start[a]) for a in names)
        linear = tuple(a for a in names if not rotary(a))
        lost = rng.uniform(0.0, 1.0, size=len(linear)) * errors.backlash_um / UM_PER_UNIT
        self.backlash: dict[str, float] = dict.fromkeys(names, 0.0)
        self.backlash.update({a: float(v) for a, v in zip(linear, lost, strict=True)})
        pairs = [(i, j) for i in range(len(names)) for j in range(len(names)) if i != j]
        coeff = rng.uniform(-1.0, 1.0, size=len(pairs)) * errors.crosstalk_um_per_mm / UM_PER_UNIT
        # _crosstalk[i]: (j, true displacement of axis i per unit of axis j's displacement)
        self._crosstalk: tuple[tuple[tuple[int, float], ...], ...] = tuple(
            tuple((j, float(c)) for (owner, j), c in zip(pairs, coeff, strict=True) if owner == i and c != 0.0)
            for i in range(len(names)))
        rates = (rng.uniform(-1.0, 1.0, size=len(names)) * errors.drift_um_per_min / UM_PER_UNIT * _MIN_PER_S
                 if drifts else np.zeros(len(names)))
        self.drift = Drift({a: float(r) for a, r in zip(names, rates, strict=True)}, t0_ns)
        self._drift_rates = tuple(self.drift.rate_per_s[a] for a in names)
        self._play = dict.fromkeys(names, 0.0)  # true minus reported from the backlash, 0..lost motion
        self._omega = 2.0 * math.pi * errors.ring_hz
        self._window = errors.on_target_window_um / UM_PER_UNIT

    def crosstalk(self, axis: str, other: str) -> float:
        """True displacement of `axis` per unit of `other`'s displacement (the per-trial coefficient)."""
        i, j = self.axes.index(axis), self.axes.index(other)
        return dict(self._crosstalk[i]).get(j, 0.0)

    def plan(self, axis: str, reported: float, value: float, true: float, landing: float, t_ns: int,
             speed: float) -> MotionSegment:
        """The move of `axis` from `reported`/`true` now to the commanded `value`, landing (before the
        backlash) at `landing`; `speed` is the axis's travel speed, unit/s."""
        step = value - reported
        # The play between screw and carriage: moving up pushes it to 0, moving down drags it to the lost
        # motion (the carriage lags behind, above the reported position); a short reversal stays in between.
        # The trial starts as after a move up (the stage homes upwards).
        play = min(max(self._play[axis] - step, 0.0), self.backlash[axis])
        self._play[axis] = play
        true_end = landing + play
        distance = abs(step) if step != 0.0 else abs(true_end - true)  # only the landing error changes
        profile = Profile.plan(distance, speed, self.errors.acceleration_mm_s2)
        direction = math.copysign(1.0, step if step != 0.0 else true_end - true)
        size = self.errors.ring_um / UM_PER_UNIT * min(profile.peak_speed / speed, 1.0)
        ring = Ring(direction * size, self._omega, self.errors.ring_decay_s) if size > 0.0 else _NO_RING
        end_ns = t_ns + round(profile.duration_s * NS_PER_S)
        settled_ns = end_ns + round(ring.within_s(self._window) * NS_PER_S)
        ring_end_ns = end_ns + round(ring.within_s(RING_TAIL_UNIT) * NS_PER_S)
        return MotionSegment(reported, value, true, true_end, t_ns, profile, ring, end_ns, settled_ns,
                             max(ring_end_ns, settled_ns))

    def true_positions(self, at: Sequence[tuple[float, float]], t_ns: int) -> dict[str, float]:
        """Each axis's true position at `t_ns` from its (reported, own true) position `at` (axis order):
        its own, plus the crosstalk of the others' displacements from the start, plus the drift."""
        drift_s = self.drift.elapsed_s(t_ns)
        out = {}
        for i, axis in enumerate(self.axes):
            value = at[i][1] + self._drift_rates[i] * drift_s
            for j, c in self._crosstalk[i]:
                value += c * (at[j][0] - self._start[j])
            out[axis] = value
        return out

    def true_speeds(self, own: Sequence[float], reported: Sequence[float]) -> dict[str, float]:
        """Upper bounds of each axis's true speed (unit/s) until the next change, from the axes' own and
        reported speed bounds (axis order). The drift moves only at its steps (changes): no speed term."""
        out = {}
        for i, axis in enumerate(self.axes):
            value = own[i]
            for j, c in self._crosstalk[i]:
                value += abs(c) * reported[j]
            out[axis] = value
        return out
