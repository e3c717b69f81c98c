"""Incremental PI and PID controllers of the paper, eqs (20) to (22), and the n_T settle rule.

The paper writes the controller output as Delta u(k) from the error e(k) = measured - target. Driving the
feature toward its target needs the joint step opposite to that error, so the leaves apply u <- u - Delta u.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class IncrementalPI:
    """Eqs (20) and (21): Delta u(k) = K_P J^-1 (e(k) - e(k-1)) + K_I J^-1 e(k).

    `jacobian` (n x n) maps joint motion to feature motion; the errors are vectors of length n.
    """

    kp: float
    ki: float
    jacobian: np.ndarray
    _previous: np.ndarray | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        self.jacobian = np.atleast_2d(np.asarray(self.jacobian, dtype=float))
        self._j_inv = np.linalg.inv(self.jacobian)

    @property
    def inverse_jacobian(self) -> np.ndarray:
        """J^-1 (n x n)."""
        return self._j_inv

    def reset(self) -> None:
        """Forget e(k-1): the next step treats e(k-1) = e(k) (no derivative kick)."""
        self._previous = None

    def step(self, error: np.ndarray) -> np.ndarray:
        """Delta u(k) for the error e(k) (same unit as the error, mapped through J^-1)."""
        e = np.asarray(error, dtype=float).reshape(-1)
        previous = e if self._previous is None else self._previous
        self._previous = e
        return self.kp * (self._j_inv @ (e - previous)) + self.ki * (self._j_inv @ e)


@dataclass
class IncrementalPID:
    """Eq (22): Delta u(k) = K_P De(k) + K_I e(k) + K_D (e(k) - 2 e(k-1) + e(k-2)), scalar error."""

    kp: float
    ki: float
    kd: float
    _history: list[float] = field(default_factory=list, init=False)

    def reset(self) -> None:
        self._history = []

    def step(self, error: float | np.ndarray) -> float:
        """Delta u(k) for the error e(k) (a number, or an array of one); missing history is taken equal
        to e(k)."""
        e = float(np.asarray(error, dtype=float).reshape(-1)[0])
        e1 = self._history[-1] if self._history else e
        e2 = self._history[-2] if len(self._history) > 1 else e1
        self._history = [*self._history[-1:], e]
        return self.kp * (e - e1) + self.ki * e + self.kd * (e - 2.0 * e1 + e2)


@dataclass
class SettleCounter:
    """The paper's rule: done once the error stays inside tolerance for n_T consecutive periods."""

    tolerance: float
    n_settle: int
    count: int = 0

    def reset(self) -> None:
        self.count = 0

    def update(self, error_norm: float) -> bool:
        """Record one period's error magnitude; True when settled."""
        self.count = self.count + 1 if abs(error_norm) <= self.tolerance else 0
        return self.settled

    @property
    def settled(self) -> bool:
        return self.count >= self.n_settle


def clamp_norm(step: np.ndarray, max_norm: float) -> np.ndarray:
    """Scale `step` down so its Euclidean norm is at most `max_norm` (same unit)."""
    norm = float(np.linalg.norm(step))
    return step if norm <= max_norm else step * (max_norm / norm)
