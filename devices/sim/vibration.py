"""Vibration of the cell's bodies (error source `vibration`): each body's small displacement in time, um.

Bodies: "w1" (the head carrying C1, the LTMI and the calibration ball), "w4" (the sucker, and A while it is
held), "w5" (B's gripper, and A once it rides on B), "c2" and "c3" (the fixed front and side cameras).
Each body's displacement is a deterministic function of run time, drawn per trial (devices.sim.error_budget
VibrationErrors, the stated assumption of a table without active isolation):

- steady: STEADY_COMPONENTS sinusoids per axis at frequencies drawn in `steady_hz`, random phases, of equal
  amplitudes whose sum has an rms of `steady_um` per axis (a vibration criterion is stated per axis);
- bursts: events (a door, a footstep, a nearby machine) at Poisson times, `burst_per_min` on average, shared
  by every body (one event shakes the whole table); each body answers with its own decaying oscillation
  A exp(-s / tau) sin(2 pi f s) along its own random direction, s the time since the event (it starts from
  rest: no jump), A drawn in `burst_um` (the envelope's peak), tau in `burst_decay_s`, f in `burst_hz`.

Burst times are drawn lazily, BURST_CHUNK_S of run time at a time, in time order, so start-up costs
nothing and any run length is covered; the result does not depend on the order of the queries. Every draw
comes from the source's own random stream (SimCell.error_rng["vibration"]). Magnitudes are drawn as unit
shares and then scaled, so a severity changes the amplitudes of the same motion, not the motion.

A sensor sees the relative displacement of what it looks at and of the body it sits on, at the instant it
samples (a frame's exposure is short against 1/60 s; an LTMI reading is taken at its read time).
"""

from __future__ import annotations

import math
from typing import Literal, get_args

import numpy as np

from devices.clock import NS_PER_S
from devices.sim.error_budget import VibrationErrors

Body = Literal["w1", "w4", "w5", "c2", "c3"]
BODIES: tuple[Body, ...] = get_args(Body)
"""The bodies that vibrate, in the order their values are drawn."""

STEADY_COMPONENTS = 3
"""Sinusoids per body and axis of the steady motion."""
BURST_CHUNK_S = 600.0
"""Run time (s) of burst events drawn at once, when the first query beyond the drawn horizon comes."""
BURST_SPAN_DECAYS = 12.0
"""A burst is summed for this many of its decay times (then below exp(-12) ~ 6e-6 of its peak)."""

_BODY_INDEX = {body: i for i, body in enumerate(BODIES)}


class Vibration:
    """The displacements (um, world axes) of the cell's bodies in run time, drawn per trial.

    Args:
        table: the source's table, magnitudes already scaled by the severity (zeros: no vibration).
        rng: the source's own random stream; nothing is drawn when the table is all zeros.
    """

    def __init__(self, table: VibrationErrors, rng: np.random.Generator) -> None:
        self._table, self._rng = table, rng
        self._steady_on = table.steady_um > 0.0
        self._bursts_on = table.burst_per_min > 0.0 and table.burst_um[1] > 0.0
        self.on = self._steady_on or self._bursts_on
        """False when nothing vibrates (the ideal world, or the source off): callers then skip the arithmetic."""
        n = len(BODIES)
        self._steady_amp_um = table.steady_um * math.sqrt(2.0 / STEADY_COMPONENTS)  # rms of K equal sines
        self._steady_omega = np.zeros((n, 3, STEADY_COMPONENTS))
        self._steady_phase = np.zeros((n, 3, STEADY_COMPONENTS))
        if self.on:  # drawn whenever anything vibrates: the same motion at every severity
            lo_hz, hi_hz = table.steady_hz
            self._steady_omega = 2.0 * math.pi * rng.uniform(lo_hz, hi_hz, size=(n, 3, STEADY_COMPONENTS))
            self._steady_phase = rng.uniform(0.0, 2.0 * math.pi, size=(n, 3, STEADY_COMPONENTS))
        self._horizon_s = 0.0
        self._times_s = np.zeros(0)
        self._amp_um = np.zeros((0, n))
        self._direction = np.zeros((0, n, 3))
        self._omega = np.zeros((0, n))
        self._decay_s = np.zeros((0, n))
        self._span_s = BURST_SPAN_DECAYS * table.burst_decay_s[1]
        self._cached_ns: int | None = None
        self._cached_um = np.zeros((n, 3))

    @classmethod
    def quiet(cls) -> Vibration:
        """No vibration at all (the ideal world)."""
        return cls(VibrationErrors().scaled(0.0), np.random.default_rng(0))

    def displacement_um(self, body: Body, t_ns: int) -> np.ndarray:
        """`body`'s displacement (3,) from its rigid pose at run time `t_ns`, um, world axes."""
        if not self.on:
            return np.zeros(3)
        return self._all_um(t_ns)[_BODY_INDEX[body]].copy()

    def displacement_mm(self, body: Body, t_ns: int) -> np.ndarray:
        """`body`'s displacement (3,) at `t_ns`, mm (world axes)."""
        return self.displacement_um(body, t_ns) / 1000.0

    def relative_mm(self, body: Body, viewer: Body, t_ns: int) -> np.ndarray:
        """How far (3,) `body` is displaced as seen from `viewer` (a sensor on it) at `t_ns`, mm."""
        if body == viewer or not self.on:
            return np.zeros(3)
        d = self._all_um(t_ns)
        result: np.ndarray = (d[_BODY_INDEX[body]] - d[_BODY_INDEX[viewer]]) / 1000.0
        return result

    def burst_times_s(self, until_s: float) -> np.ndarray:
        """The burst events' times (s) up to `until_s` (drawing further chunks as needed)."""
        self._draw_until(until_s)
        return self._times_s[self._times_s <= until_s].copy()

    def _all_um(self, t_ns: int) -> np.ndarray:
        """Every body's displacement (bodies, 3) at `t_ns`, um; the last time's is kept (a frame or a reading
        asks for several bodies at one time)."""
        if t_ns == self._cached_ns:
            return self._cached_um
        t_s = t_ns / NS_PER_S
        out = self._steady_amp_um * np.sin(self._steady_omega * t_s + self._steady_phase).sum(axis=2)
        if self._bursts_on:
            out += self._bursts_um(t_s)
        self._cached_ns, self._cached_um = t_ns, out
        return out

    def _bursts_um(self, t_s: float) -> np.ndarray:
        self._draw_until(t_s)
        times = self._times_s
        i0 = int(np.searchsorted(times, t_s - self._span_s, side="left"))
        i1 = int(np.searchsorted(times, t_s, side="right"))
        if i1 <= i0:
            return np.zeros((len(BODIES), 3))
        s = (t_s - times[i0:i1])[:, None]
        envelope = self._amp_um[i0:i1] * np.exp(-s / self._decay_s[i0:i1]) * np.sin(self._omega[i0:i1] * s)
        result: np.ndarray = np.einsum("mb,mbk->bk", envelope, self._direction[i0:i1])
        return result

    def _draw_until(self, t_s: float) -> None:
        """Draw the burst chunks up to past `t_s`, in time order (so the draws never depend on the queries)."""
        while self._horizon_s <= t_s:
            self._draw_chunk(self._horizon_s, self._horizon_s + BURST_CHUNK_S)
            self._horizon_s += BURST_CHUNK_S

    def _draw_chunk(self, t0_s: float, t1_s: float) -> None:
        table, rng, n = self._table, self._rng, len(BODIES)
        count = int(rng.poisson(table.burst_per_min * (t1_s - t0_s) / 60.0))
        times = np.sort(rng.uniform(t0_s, t1_s, size=count))
        lo_um, hi_um = table.burst_um
        amp = lo_um + (hi_um - lo_um) * rng.random((count, n))
        direction = rng.normal(size=(count, n, 3))
        direction /= np.maximum(np.linalg.norm(direction, axis=2, keepdims=True), 1e-12)
        omega = 2.0 * math.pi * rng.uniform(*table.burst_hz, size=(count, n))
        decay = rng.uniform(*table.burst_decay_s, size=(count, n))
        self._times_s = np.concatenate([self._times_s, times])
        self._amp_um = np.concatenate([self._amp_um, amp])
        self._direction = np.concatenate([self._direction, direction])
        self._omega = np.concatenate([self._omega, omega])
        self._decay_s = np.concatenate([self._decay_s, decay])
