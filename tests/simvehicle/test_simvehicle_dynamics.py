"""The pure multirotor dynamics with PX4's inner loops: the velocity step as in SIH, limits,
attitude, wind and the integrator, the estimate-driven loop, gusts, ground."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from aerobridge.sim import dynamics as dyn

P = dyn.DynamicsParams()
DT = 0.005


def hover(p_ned_m: tuple[float, float, float] = (0.0, 0.0, -10.0)) -> dyn.DynamicsState:
    s = dyn.DynamicsState.at_rest(np.array(p_ned_m))
    return dyn.DynamicsState(p_ned_m=s.p_ned_m, v_ned_m_s=s.v_ned_m_s, on_ground=False)


def run(
    state: dyn.DynamicsState, cmd: dyn.DynamicsInput, seconds: float, **kw: object
) -> tuple[dyn.DynamicsState, list[dyn.DynamicsState]]:
    trace = []
    for _ in range(round(seconds / DT)):
        state = dyn.step(state, cmd, P, DT, **kw)  # type: ignore[arg-type]
        trace.append(state)
    return state, trace


def test_hover_stays_put() -> None:
    s, _ = run(hover(), dyn.DynamicsInput(np.zeros(3)), 2.0)
    assert np.allclose(s.p_ned_m, [0, 0, -10], atol=1e-9)
    assert abs(s.roll_deg) < 1e-9 and abs(s.pitch_deg) < 1e-9


def test_velocity_step_is_px4_like_fast_then_creeping() -> None:
    # PX4's velocity loop (P 1.8, I 0.4) against SIH's drag (1 /s): about P/(P+k) = 0.64 of the
    # step comes within a second, the integrator takes over the drag slowly (SIH: 1 m/s
    # body-forward reaches 0.6-0.8 m/s within 4 s).
    _, trace = run(hover(), dyn.DynamicsInput(np.array([1.0, 0.0, 0.0])), 20.0)

    def v_at(t_s: float) -> float:
        return float(trace[round(t_s / DT) - 1].v_ned_m_s[0])

    assert 0.45 < v_at(1.0) < 0.75
    assert 0.65 < v_at(4.0) < 0.9
    assert v_at(20.0) == pytest.approx(1.0, abs=0.03)  # the integrator carries the drag
    assert trace[-1].vel_integral_m_s2[0] == pytest.approx(P.drag_per_s * 1.0, abs=0.05)


def test_tilt_and_thrust_are_limited() -> None:
    _, trace = run(hover(), dyn.DynamicsInput(np.array([12.0, 0.0, -3.0])), 2.0)
    assert max(abs(s.pitch_deg) for s in trace) <= P.max_tilt_deg + 1e-6
    thrust = max(float(np.linalg.norm(s.thrust_ned_m_s2)) for s in trace if s.thrust_ned_m_s2 is not None)  # fmt: skip
    assert thrust <= P.max_thrust_m_s2 + 1e-6
    # Accelerating north at yaw 0 pitches the nose down.
    assert trace[40].pitch_deg < -5.0
    assert abs(trace[40].roll_deg) < 1e-6


def test_roll_is_consistent_with_sideways_acceleration() -> None:
    # Heading east (yaw 90) and accelerating south: that is to the vehicle's right.
    s0 = dyn.replace(hover(), yaw_deg=90.0)
    s, _ = run(s0, dyn.DynamicsInput(np.array([-2.0, 0.0, 0.0])), 0.5)
    assert s.roll_deg > 5.0
    assert abs(s.pitch_deg) < 0.5


@pytest.mark.parametrize(
    ("cmd", "expect"),
    [
        ((0.0, 0.0, -10.0), (0.0, 0.0, -3.0)),
        ((0.0, 0.0, 10.0), (0.0, 0.0, 1.5)),
    ],
)
def test_speed_limits(cmd: tuple[float, float, float], expect: tuple[float, float, float]) -> None:
    s, _ = run(hover((0, 0, -500)), dyn.DynamicsInput(np.array(cmd)), 40.0)
    assert np.allclose(s.v_ned_m_s, expect, atol=0.1)


def test_horizontal_speed_is_clamped_and_drag_caps_it_at_the_tilt_limit() -> None:
    assert np.allclose(dyn.limit_velocity_command(np.array([30.0, 0.0, 0.0]), P), [12.0, 0, 0])
    # At 45 degrees the thrust's horizontal part is g: SIH's drag (1 /s) balances it at ~9.8 m/s.
    s, _ = run(hover((0, 0, -500)), dyn.DynamicsInput(np.array([30.0, 0.0, 0.0])), 40.0)
    cap = dyn.GRAVITY_M_S2 * math.tan(math.radians(P.max_tilt_deg)) / P.drag_per_s
    assert 0.9 * cap < s.v_ned_m_s[0] <= cap + 0.05


def test_yaw_rate_is_first_order_and_limited() -> None:
    _, trace = run(hover(), dyn.DynamicsInput(np.zeros(3), yaw_rate_cmd_deg_s=30.0), 3.0)
    at_tau = trace[round(P.yaw_rate_tau_s / DT) - 1].yaw_rate_deg_s
    gain = P.yaw_rate_gain  # SIH turns at 29.1 deg/s when asked for 30
    assert at_tau == pytest.approx(30.0 * gain * (1.0 - math.exp(-1.0)), abs=0.6)
    s, _ = run(hover(), dyn.DynamicsInput(np.zeros(3), yaw_rate_cmd_deg_s=500.0), 3.0)
    assert s.yaw_rate_deg_s == pytest.approx(P.max_yaw_rate_deg_s * gain, abs=1.0)


def test_steady_wind_is_taken_over_by_the_velocity_integrator() -> None:
    # Zero velocity command: the wind force k*w first pushes the vehicle downwind, then PX4's
    # velocity integrator learns it and the vehicle stops, leaning into the wind.
    wind = np.array([0.0, 5.0, 0.0])
    _, trace = run(hover(), dyn.DynamicsInput(np.zeros(3)), 30.0, wind_ned_m_s=wind)
    assert max(s.v_ned_m_s[1] for s in trace) > 0.5
    end = trace[-1]
    assert abs(end.v_ned_m_s[1]) < 0.05
    assert end.vel_integral_m_s2[1] == pytest.approx(-P.drag_per_s * 5.0, abs=0.1)
    assert end.roll_deg < -10.0  # leaning into the westward thrust (left roll at yaw 0)


def test_the_loop_flies_the_estimate_so_its_error_moves_the_truth() -> None:
    # The estimator believes 0.3 m/s north more than the truth: holding "zero" flies south.
    err = np.array([0.3, 0.0, 0.0])
    s, _ = run(hover(), dyn.DynamicsInput(np.zeros(3), v_est_error_ned_m_s=err), 30.0)
    assert s.v_ned_m_s[0] == pytest.approx(-0.3, abs=0.02)


def test_acceleration_only_bypasses_the_velocity_loop_and_its_estimate() -> None:
    # PX4's acceleration-only offboard: velocity NaN, the acceleration is the setpoint. SIH's
    # drag is not compensated (v' = a - k v), and an estimator that believes 0.3 m/s more
    # north than the truth moves nothing (the velocity loop it would fly is off).
    nan = np.full(3, np.nan)
    cmd = dyn.DynamicsInput(
        nan, a_ff_ned_m_s2=np.array([1.0, 0.0, 0.0]), v_est_error_ned_m_s=np.array([0.3, 0, 0])
    )
    s, _ = run(hover(), cmd, 1.0)
    k = P.drag_per_s
    expected = (1.0 / k) * (1.0 - math.exp(-k * 1.0))  # 0.63 m/s after 1 s
    assert s.v_ned_m_s[0] == pytest.approx(expected, abs=0.08)  # the attitude loop's lag
    assert np.allclose(s.vel_integral_m_s2, 0.0)
    assert abs(s.v_ned_m_s[2]) < 0.01 and abs(s.v_ned_m_s[1]) < 1e-9  # holds height: hover thrust
    # The same acceleration on top of a velocity loop is a feed-forward: the loop still flies
    # its estimate, so the error shows up and the integrator works.
    both = dyn.DynamicsInput(np.zeros(3), a_ff_ned_m_s2=np.array([1.0, 0.0, 0.0]))
    s2, _ = run(hover(), both, 1.0)
    assert s2.v_ned_m_s[0] < s.v_ned_m_s[0] - 0.2
    assert s2.vel_integral_m_s2[0] != 0.0
    # One axis free, the others looped: a NaN is per axis.
    mixed = dyn.DynamicsInput(np.array([np.nan, 0.5, 0.0]), a_ff_ned_m_s2=np.array([1.0, 0, 0]))
    s3, _ = run(hover(), mixed, 1.0)
    assert s3.v_ned_m_s[0] == pytest.approx(expected, abs=0.08)
    assert s3.v_ned_m_s[1] > 0.2 and s3.vel_integral_m_s2[0] == 0.0
    # PX4 zeroes a NaN axis's velocity error, not its integrator (PositionControl
    # _velocityControl: setZeroIfNanVector3f(vel_error)): learnt in a wind, it is kept through
    # acceleration setpoints and flies again with the next velocity setpoint.
    learnt = replace(hover(), vel_integral_m_s2=np.array([0.7, -0.4, 0.0]))
    s4, _ = run(learnt, dyn.DynamicsInput(nan, a_ff_ned_m_s2=np.zeros(3)), 1.0)
    assert s4.vel_integral_m_s2[0:2] == pytest.approx([0.7, -0.4])


def test_thrust_scale_sags_and_disturbance_pushes() -> None:
    s, _ = run(hover(), dyn.DynamicsInput(np.zeros(3)), 0.5, thrust_scale=0.9)
    assert s.v_ned_m_s[2] > 0.05  # sinking
    s, _ = run(
        hover(),
        dyn.DynamicsInput(np.zeros(3)),
        0.5,
        accel_disturbance_ned_m_s2=np.array([1.0, 0.0, 0.0]),
    )
    assert s.v_ned_m_s[0] > 0.05


def test_ground_contact_and_liftoff() -> None:
    ground = dyn.DynamicsState.at_rest(np.zeros(3))
    s, _ = run(ground, dyn.DynamicsInput(np.zeros(3), thrust_on=False), 1.0)
    assert s.on_ground and s.p_ned_m[2] == 0.0 and np.allclose(s.v_ned_m_s, 0.0)
    s, _ = run(ground, dyn.DynamicsInput(np.array([0.0, 0.0, -1.0])), 1.0)
    assert not s.on_ground and s.p_ned_m[2] < -0.3
    # Motors off in the air: it falls and lands, then rests.
    s, _ = run(s, dyn.DynamicsInput(np.zeros(3), thrust_on=False), 2.0)
    assert s.on_ground and s.p_ned_m[2] == 0.0


def test_gusts_are_seeded_and_have_the_configured_sigma() -> None:
    wp = dyn.WindParams(steady_ned_m_s=(1.0, 0.0, 0.0), gust_sigma_m_s=1.5, gust_correlation_s=1.0)

    def series(seed: int) -> np.ndarray:
        rng = np.random.default_rng(seed)
        g = dyn.GustState.calm()
        out = []
        for _ in range(40000):
            g = dyn.step_gust(g, wp, 0.01, rng)
            out.append(dyn.wind_at(g, wp))
        return np.array(out)

    a, b, c = series(1), series(1), series(2)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a[:, 0].mean() == pytest.approx(1.0, abs=0.2)
    assert a[:, 1].std() == pytest.approx(1.5, rel=0.15)
    assert np.allclose(a[:, 2], 0.0)  # no vertical sigma configured
    # Correlated: neighbouring samples almost equal, 3 s apart nearly independent.
    lag1 = np.corrcoef(a[:-1, 1], a[1:, 1])[0, 1]
    lag300 = np.corrcoef(a[:-300, 1], a[300:, 1])[0, 1]
    assert lag1 > 0.98 and lag300 < 0.2
