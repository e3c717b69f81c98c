"""The controllers against eqs (20) to (22), and the n_T settle rule."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from behaviors.controllers import IncrementalPI, IncrementalPID, SettleCounter, clamp_norm


def test_pi_follows_eq20_term_by_term() -> None:
    J = np.array([[1.0, 0.1], [0.0, 2.0]])
    pi = IncrementalPI(kp=0.08, ki=0.35, jacobian=J)
    e0, e1 = np.array([1.0, -0.5]), np.array([0.6, -0.2])
    pi.step(e0)
    expected = 0.08 * np.linalg.inv(J) @ (e1 - e0) + 0.35 * np.linalg.inv(J) @ e1
    np.testing.assert_allclose(pi.step(e1), expected, rtol=1e-12)


def test_pi_first_step_has_no_proportional_kick() -> None:
    pi = IncrementalPI(kp=10.0, ki=0.5, jacobian=np.eye(2))
    np.testing.assert_allclose(pi.step(np.array([2.0, 4.0])), [1.0, 2.0])


def test_pid_follows_eq22_term_by_term() -> None:
    pid = IncrementalPID(kp=0.09, ki=0.29, kd=0.04)
    errors = [5.0, 3.0, 2.5, 1.0]
    outputs = [pid.step(e) for e in errors]
    e, e1, e2 = errors[3], errors[2], errors[1]
    assert outputs[3] == pytest.approx(0.09 * (e - e1) + 0.29 * e + 0.04 * (e - 2 * e1 + e2))


def test_pid_reset_forgets_history() -> None:
    pid = IncrementalPID(kp=1.0, ki=0.0, kd=1.0)
    pid.step(10.0)
    pid.reset()
    assert pid.step(3.0) == 0.0  # no history: De = 0 and the second difference is 0


@given(st.floats(-50, 50), st.floats(-50, 50))
def test_closed_loop_pi_converges_on_a_unit_plant(x0: float, y0: float) -> None:
    """With Table I's centre gains and J = I the error shrinks to < 1 % in 40 periods."""
    pi = IncrementalPI(kp=0.05, ki=0.38, jacobian=np.eye(2))
    position, target = np.array([x0, y0]), np.zeros(2)
    for _ in range(40):
        position = position - pi.step(position - target)
    assert np.linalg.norm(position) <= 0.01 * max(1.0, np.hypot(x0, y0))


@given(st.floats(-80, 80))
def test_closed_loop_pid_converges_on_a_unit_plant(z0: float) -> None:
    pid = IncrementalPID(kp=0.09, ki=0.29, kd=0.04)
    z = z0
    for _ in range(50):
        z -= pid.step(z)
    assert abs(z) <= 0.01 * max(1.0, abs(z0))


def test_settle_needs_n_consecutive_periods() -> None:
    settle = SettleCounter(tolerance=1.0, n_settle=3)
    assert [settle.update(e) for e in (0.5, 0.5, 2.0, 0.1, 0.2, 0.3)] == [False, False, False, False, False, True]


@given(st.lists(st.floats(-100, 100), min_size=2, max_size=2), st.floats(0.1, 10))
def test_clamp_norm_bounds_the_step(step: list[float], bound: float) -> None:
    clamped = clamp_norm(np.array(step), bound)
    assert np.linalg.norm(clamped) <= bound + 1e-9
    if np.linalg.norm(step) <= bound:
        np.testing.assert_allclose(clamped, step)
