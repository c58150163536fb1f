"""The pure multirotor dynamics: tracking, limits, attitude, wind drag, gusts, ground."""

from __future__ import annotations

import math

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


def test_velocity_tracks_first_order_with_time_constant() -> None:
    # A small step stays below the acceleration limit: a pure first-order response.
    s, trace = run(hover(), dyn.DynamicsInput(np.array([1.0, 0.0, 0.0])), 3.0)
    at_tau = trace[round(P.tau_velocity_s / DT) - 1]
    assert at_tau.v_ned_m_s[0] == pytest.approx(1.0 - math.exp(-1.0), abs=0.02)
    assert s.v_ned_m_s[0] == pytest.approx(1.0, abs=0.01)


def test_acceleration_and_tilt_are_limited() -> None:
    _, trace = run(hover(), dyn.DynamicsInput(np.array([12.0, 0.0, 0.0])), 1.0)
    accel = max(float(np.linalg.norm(s.a_ned_m_s2)) for s in trace if s.a_ned_m_s2 is not None)
    assert accel <= P.max_accel_m_s2 + 1e-6
    assert max(abs(s.pitch_deg) for s in trace) <= P.max_tilt_deg
    # Accelerating north at yaw 0 pitches the nose down.
    assert trace[10].pitch_deg < -5.0
    assert abs(trace[10].roll_deg) < 1e-6


def test_roll_is_consistent_with_sideways_acceleration() -> None:
    # Heading east (yaw 90) and accelerating south: that is to the vehicle's right.
    s0 = dyn.replace(hover(), yaw_deg=90.0)
    s, _ = run(s0, dyn.DynamicsInput(np.array([-2.0, 0.0, 0.0])), 0.1)
    expected = math.degrees(math.atan2(float(np.linalg.norm(s.a_ned_m_s2[:2])), dyn.GRAVITY_M_S2))  # type: ignore[index]
    assert s.roll_deg == pytest.approx(expected, abs=1.0)
    assert abs(s.pitch_deg) < 0.5


@pytest.mark.parametrize(
    ("cmd", "expect"),
    [
        ((30.0, 0.0, 0.0), (12.0, 0.0, 0.0)),
        ((0.0, 0.0, -10.0), (0.0, 0.0, -3.0)),
        ((0.0, 0.0, 10.0), (0.0, 0.0, 1.5)),
    ],
)
def test_speed_limits(cmd: tuple[float, float, float], expect: tuple[float, float, float]) -> None:
    s, _ = run(hover((0, 0, -500)), dyn.DynamicsInput(np.array(cmd)), 8.0)
    assert np.allclose(s.v_ned_m_s, expect, atol=0.05)


def test_yaw_rate_is_limited() -> None:
    s, _ = run(hover(), dyn.DynamicsInput(np.zeros(3), yaw_rate_cmd_deg_s=500.0), 1.0)
    assert s.yaw_deg == pytest.approx(P.max_yaw_rate_deg_s, abs=0.5)


def test_wind_drag_pushes_an_uncorrected_vehicle_downwind() -> None:
    # Zero velocity command, no outer loop: the wind force k*w against the lag: v = k*tau*w.
    wind = np.array([0.0, 5.0, 0.0])
    s, _ = run(hover(), dyn.DynamicsInput(np.zeros(3)), 8.0, wind_ned_m_s=wind)
    k, tau = P.drag_per_s, P.tau_velocity_s
    assert s.v_ned_m_s[1] == pytest.approx(k * tau * 5.0, abs=0.02)
    assert s.roll_deg < -1.0  # leaning into the westward thrust (left roll at yaw 0)


def test_thrust_scale_sags_and_disturbance_pushes() -> None:
    s, _ = run(hover(), dyn.DynamicsInput(np.zeros(3)), 0.5, thrust_scale=0.9)
    assert s.v_ned_m_s[2] > 0.1  # sinking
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
