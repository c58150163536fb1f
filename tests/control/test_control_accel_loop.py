"""The hold's velocity-to-acceleration loop (``control/accel_loop.py``), alone."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aerobridge.control.accel_loop import AccelLoop, AccelLoopGains

G = AccelLoopGains()


def fly(loop: AccelLoop, v_sp: np.ndarray, drag_m_s2: np.ndarray, s: float) -> np.ndarray:
    """A point mass that flies the acceleration it is given plus a constant push (drag in wind,
    which PX4 does not compensate in acceleration mode)."""
    v = np.zeros(3)
    dt = 0.05
    for _ in range(int(s / dt)):
        a = loop.update(v_sp, v, dt, G)
        v = v + (a + drag_m_s2) * dt
    return v


def test_the_integral_takes_a_steady_push_and_the_velocity_error_goes_to_zero() -> None:
    loop = AccelLoop()
    drag = np.array([-1.5, 0.8, 0.0])
    v = fly(loop, np.array([0.2, 0.0, 0.0]), drag, 20.0)
    assert v == pytest.approx([0.2, 0.0, 0.0], abs=1e-3)
    assert loop.integral_m_s2 == pytest.approx(-drag, abs=1e-3)
    # Without the integral the same push leaves a steady error of push / kv.
    p_only = AccelLoopGains(ki_1_s2=0.0)
    loop2, v2 = AccelLoop(), np.zeros(3)
    for _ in range(400):
        v2 = v2 + (loop2.update(np.array([0.2, 0.0, 0.0]), v2, 0.05, p_only) + drag) * 0.05
    assert v2[0] == pytest.approx(0.2 + drag[0] / p_only.kv_1_s, abs=1e-3)


def test_output_is_bounded_and_keeps_its_direction() -> None:
    loop = AccelLoop()
    a = loop.update(np.array([3.0, 4.0, -5.0]), np.zeros(3), 0.05, G)
    assert math.hypot(a[0], a[1]) == pytest.approx(G.max_horizontal_m_s2)
    assert a[1] / a[0] == pytest.approx(4.0 / 3.0)
    assert a[2] == pytest.approx(-G.max_vertical_m_s2)


def test_no_wind_up_while_pinned() -> None:
    """Seconds of a velocity error the output cannot answer, then the error flips: the output
    follows at once instead of unwinding an integral first."""
    loop = AccelLoop()
    for _ in range(200):
        loop.update(np.array([5.0, 0.0, 0.0]), np.zeros(3), 0.05, G)
    assert abs(loop.integral_m_s2[0]) < 0.5
    a = loop.update(np.array([-0.5, 0.0, 0.0]), np.zeros(3), 0.05, G)
    assert a[0] < 0


def test_the_integral_is_clipped() -> None:
    loop = AccelLoop()
    big = AccelLoopGains(max_horizontal_m_s2=20.0, max_integral_m_s2=1.0)
    for _ in range(400):
        loop.update(np.array([1.0, 0.0, 0.0]), np.zeros(3), 0.05, big)
    assert loop.integral_m_s2[0] == pytest.approx(1.0)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_input_gives_zero_and_keeps_the_integral(bad: float) -> None:
    loop = AccelLoop()
    loop.update(np.array([0.3, 0.0, 0.0]), np.zeros(3), 0.05, G)
    kept = loop.integral_m_s2.copy()
    a = loop.update(np.array([bad, 0.0, 0.0]), np.zeros(3), 0.05, G)
    assert np.all(a == 0.0)
    assert loop.integral_m_s2 == pytest.approx(kept)
    a = loop.update(np.zeros(3), np.array([0.0, bad, 0.0]), 0.05, G)
    assert np.all(a == 0.0)
