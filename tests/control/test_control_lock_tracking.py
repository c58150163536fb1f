"""Holding the handoff pose over a moving receiver: lag compensation and the velocity feed."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from aerobridge.config.mission import LockGainsConfig
from aerobridge.control.estimator import RelativeStateFilter
from aerobridge.control.lock import LockGains, LockIntegrator, VelocityCommand, lock_command
from aerobridge.control.relative import ReceiverObservation
from aerobridge.geometry import Vec3

TAU_S = 0.4  # the simulated autopilot's velocity response (aerobridge.sim.dynamics)


def _config_gains() -> LockGains:
    c = LockGainsConfig()
    return LockGains(
        c.kp_position_1_s,
        c.kp_yaw_1_s,
        c.max_horizontal_speed_m_s,
        c.max_vertical_speed_m_s,
        c.max_yaw_rate_deg_s,
        c.max_accel_m_s2,
        c.max_yaw_accel_deg_s2,
        c.kv_velocity,
        c.ki_position_1_s2,
        c.max_integral_m_s,
        c.integral_radius_m,
    )


def _receiver(t: float) -> tuple[Vec3, Vec3]:
    """A hovering receiver following its GPS walk: ~6 cm/s, changing over seconds."""
    w = 2 * math.pi / 6.0
    a = np.array([0.06, 0.05, 0.03])
    phase = np.array([0.0, 1.0, 2.0])
    p = a / w * np.sin(w * t + phase)
    v = a * np.cos(w * t + phase)
    return p, v


def _hold(gains: LockGains, lag_compensation: bool) -> float:
    """Worst error while holding over the receiver with its velocity known (feed-forward)."""
    dt = 0.05
    p_rec, _ = _receiver(0.0)
    p, v = p_rec.copy(), np.zeros(3)
    prev: VelocityCommand | None = None
    worst = 0.0
    for k in range(400):
        t = k * dt
        p_rec, v_rec = _receiver(t)
        cmd = lock_command(
            p_rec, 0.0, p, 0.0, v_rec, gains, prev, dt, v if lag_compensation else None
        )
        prev = cmd
        for _ in range(10):  # the vehicle at 200 Hz between setpoints
            v = v + (cmd.v_ned_m_s - v) * (dt / 10) / TAU_S
            p = p + v * dt / 10
        if t > 4.0:
            worst = max(worst, float(np.linalg.norm(p - _receiver(t + dt)[0])))
    return worst


def test_lag_compensation_keeps_up_with_a_wandering_receiver() -> None:
    gains = _config_gains()
    assert gains.kv_velocity > 0
    compensated = _hold(gains, True)
    # The velocity lag costs the old law (kp 1.2, plain feed-forward) over 2 cm; the stiff,
    # lag-compensated law stays well inside the tolerance, and kv is part of why.
    old = _hold(replace(gains, kp_position_1_s=1.2, kv_velocity=0.0), True)
    assert old > 0.02
    assert compensated < 0.006
    assert compensated < 0.9 * _hold(gains, False)


def test_lag_compensation_only_with_own_velocity() -> None:
    gains = _config_gains()
    v_ff = np.array([0.1, 0.0, 0.0])
    without = lock_command(np.zeros(3), 0.0, np.zeros(3), 0.0, v_ff, gains, None, 0.05)
    assert math.isclose(without.north_m_s, 0.1)
    lagging = lock_command(np.zeros(3), 0.0, np.zeros(3), 0.0, v_ff, gains, None, 0.05, np.zeros(3))
    assert math.isclose(lagging.north_m_s, 0.1 * (1 + gains.kv_velocity))
    caught_up = lock_command(np.zeros(3), 0.0, np.zeros(3), 0.0, v_ff, gains, None, 0.05, v_ff)
    assert math.isclose(caught_up.north_m_s, 0.1)


def test_status_velocity_does_not_make_later_frames_out_of_order() -> None:
    """The receiver's status arrives before frames captured earlier (camera latency): fusing it
    must not advance the filter past them, or most frames would be dropped."""
    f = RelativeStateFilter()
    accepted = 0
    for k in range(60):
        t_capture = k / 30.0
        f.update_receiver_velocity(np.array([0.05, 0.0, 0.0]), t_capture + 0.05)
        accepted += f.update_vision(ReceiverObservation(t_capture, np.zeros(3), 0.0))
    assert accepted == 60


def _hold_in_wind(gains: LockGains, integrate: bool) -> float:
    """Final error holding a fixed target while a steady push (wind the autopilot's own slow
    integrator has not yet learnt) acts on the EBS."""
    dt, push = 0.05, np.array([0.3, -0.2, 0.0])
    p, v = np.zeros(3), np.zeros(3)
    prev: VelocityCommand | None = None
    integrator = LockIntegrator()
    for _ in range(200):
        trim = integrator.update(-p, dt, gains) if integrate else None
        cmd = lock_command(np.zeros(3), 0.0, p, 0.0, np.zeros(3), gains, prev, dt, v, trim)
        prev = cmd
        for _ in range(10):
            v = v + ((cmd.v_ned_m_s - v) / TAU_S + push) * (dt / 10)
            p = p + v * dt / 10
    return float(np.linalg.norm(p))


def test_integral_removes_the_wind_offset() -> None:
    gains = _config_gains()
    assert gains.ki_position_1_s2 > 0
    assert _hold_in_wind(gains, False) > 0.01  # P alone sits a centimetre and more downwind
    assert _hold_in_wind(gains, True) < 0.002


def test_integrator_is_bounded_and_only_near_the_target() -> None:
    gains = _config_gains()
    integrator = LockIntegrator()
    far = np.array([gains.integral_radius_m * 2, 0.0, 0.0])
    assert not integrator.update(far, 0.05, gains).any()  # approaching: no wind-up
    near = np.array([gains.integral_radius_m * 0.9, 0.0, 0.0])
    for _ in range(10_000):
        trim = integrator.update(near, 0.05, gains)
    assert np.isclose(trim[0], gains.max_integral_m_s)
    integrator.reset()
    assert not integrator.trim_ned_m_s.any()


def test_the_caps_bound_the_motion_relative_to_the_receiver_not_the_feed_forward() -> None:
    """In our velocity estimate's frame a hovering receiver moves at our EKF's bias (PX4 SIH:
    0.45 m/s up while the EBS truly sank, docs/safety.md). A 0.3 m/s vertical cap on the sum
    cannot follow it; the same cap on the relative part can, and still bounds the approach."""
    gains = replace(LockGains(), max_vertical_speed_m_s=0.3)
    v_ff = np.array([0.0, 0.0, -0.45])  # the receiver, as our biased frame sees it: climbing
    cmd = lock_command(np.zeros(3), 0.0, np.zeros(3), 0.0, v_ff, gains, None, 0.05)
    assert cmd.down_m_s == -0.45  # on target: follow it
    far = lock_command(np.array([0.0, 0.0, -5.0]), 0.0, np.zeros(3), 0.0, v_ff, gains, None, 0.05)
    assert far.down_m_s == -0.45 - 0.3  # the approach's own part capped
    # Closed loop, starting on target with the frame drifting: the gap stays closed.
    dt, p, p_rec, v = 0.05, np.zeros(3), np.zeros(3), np.array([0.0, 0.0, -0.45])
    prev: VelocityCommand | None = None
    worst = 0.0
    for _ in range(200):
        p_rec = p_rec + v_ff * dt
        prev = lock_command(p_rec, 0.0, p, 0.0, v_ff, replace(gains, max_accel_m_s2=50.0), prev, dt)
        v += (prev.v_ned_m_s - v) * dt / TAU_S
        p = p + v * dt
        worst = max(worst, float(np.linalg.norm(p - p_rec)))
    assert worst < 0.05, worst
