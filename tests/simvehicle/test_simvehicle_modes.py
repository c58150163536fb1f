"""The simulated autopilot's modes and controllers, stepped in simulated time (no sockets)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aerobridge.sim.dynamics import GustState, WindParams, step_gust, wind_at
from aerobridge.sim.px4_autopilot import (
    ACCEPTED,
    DENIED,
    FRAME_BODY_NED,
    FRAME_LOCAL_NED,
    TEMPORARILY_REJECTED,
    LandedState,
    OffboardSetpoint,
)
from aerobridge.sim.px4_modes import Px4Mode
from aerobridge.sim.vehicle import SimVehicle, SimVehicleParams
from aerobridge.sim.vehicle_sensors import GpsError, GpsErrorParams

DT = 0.01
MASK_VEL_YAWRATE = 0x5C7
MASK_VEL_YAW = 0x9C7


def make(seed: int = 0, gps_error: bool = False, **px4: float) -> SimVehicle:
    params = SimVehicleParams(
        px4_params={"MIS_TAKEOFF_ALT": 3.0, "RTL_RETURN_ALT": 6.0, **px4},
        gps_fix_delay_s=0.2,
        gps_error=gps_error,
        ideal=True,  # modes and controllers on the truth; estimator errors: their own tests
    )
    return SimVehicle(instance=0, params=params, seed=seed, run_physics=False)


def mode(v: SimVehicle) -> Px4Mode:
    return v.truth.mode


def landed(v: SimVehicle) -> LandedState:
    return v.autopilot.state.landed_state


def run(v: SimVehicle, seconds: float, **kw: object) -> None:
    for _ in range(round(seconds / DT)):
        v.step(DT, **kw)  # type: ignore[arg-type]


def run_until(v: SimVehicle, cond, timeout_s: float, what: str) -> float:  # type: ignore[no-untyped-def]
    t0 = v.sim_time_s()
    while v.sim_time_s() - t0 < timeout_s:
        v.step(DT)
        if cond():
            return v.sim_time_s() - t0
    raise AssertionError(f"not reached in {timeout_s} s of sim time: {what}")


def arm(v: SimVehicle) -> int:
    result = v.autopilot.arm(v.sim_time_s(), True, False, v.arming_inputs())
    if result == ACCEPTED:
        v.on_armed()
    return result


def airborne(v: SimVehicle, seed: int = 0) -> SimVehicle:
    run(v, 0.3)
    assert arm(v) == ACCEPTED
    assert v.autopilot.takeoff(v.sim_time_s()) == ACCEPTED
    run_until(v, lambda: v.truth.mode == Px4Mode.HOLD, 15.0, "takeoff complete")
    run(v, 2.0)
    return v


def setpoint(
    v: SimVehicle,
    frame: int,
    mask: int,
    vel: tuple[float, float, float],
    yaw_deg: float = 0.0,
    rate: float = 0.0,
) -> None:
    v.autopilot.on_setpoint(
        OffboardSetpoint(frame, mask, np.zeros(3), np.array(vel), yaw_deg, rate, v.sim_time_s())
    )


def test_arming_needs_gps_fix_and_home_then_takeoff_climbs_to_mis_takeoff_alt() -> None:
    v = make()
    assert arm(v) == TEMPORARILY_REJECTED  # no fix yet
    assert not v.truth.armed
    run(v, 0.3)
    assert arm(v) == ACCEPTED
    assert arm(v) == ACCEPTED  # a duplicate is harmless
    assert v.autopilot.takeoff(v.sim_time_s()) == ACCEPTED
    assert landed(v) == LandedState.ON_GROUND
    run(v, 1.0)
    assert landed(v) == LandedState.ON_GROUND  # motors spooling up (COM_SPOOLUP_TIME)
    assert v.truth.p_ned_m[2] == 0.0
    run(v, 3.0)  # the takeoff ramp (MPC_TKO_RAMP_T) lifts it
    assert landed(v) == LandedState.TAKEOFF
    run_until(v, lambda: v.truth.mode == Px4Mode.HOLD, 15.0, "takeoff complete")
    run(v, 3.0)
    assert -v.truth.p_ned_m[2] == pytest.approx(3.0, abs=0.25)
    assert landed(v) == LandedState.IN_AIR
    assert v.truth.in_air


def test_takeoff_refused_when_disarmed_and_low_battery_refuses_arming() -> None:
    v = make()
    run(v, 0.3)
    assert v.autopilot.takeoff(v.sim_time_s()) == TEMPORARILY_REJECTED
    v.set_battery_percent(5.0)
    assert arm(v) == TEMPORARILY_REJECTED


def test_armed_on_ground_disarms_itself_after_com_disarm_prflt() -> None:
    v = make(COM_DISARM_PRFLT=2.0)
    run(v, 0.3)
    assert arm(v) == ACCEPTED
    run(v, 1.5)
    assert v.truth.armed
    run(v, 1.0)
    assert not v.truth.armed


def test_reposition_is_speed_limited_and_holds_there_with_its_yaw() -> None:
    v = airborne(make(MPC_XY_CRUISE=3.0))
    target = v.truth.p_ned_m + np.array([15.0, 5.0, -1.0])
    assert v.autopilot.reposition(v.sim_time_s(), target, 90.0, None) == ACCEPTED
    peak = 0.0
    for _ in range(round(15.0 / DT)):
        v.step(DT)
        peak = max(peak, float(np.hypot(*v.truth.v_ned_m_s[:2])))
    # Cruise-limited: the planner flies MPC_XY_CRUISE, the vehicle a little around it.
    assert 2.4 < peak <= 3.4
    assert np.linalg.norm(v.truth.p_ned_m - target) < 0.3
    assert v.truth.yaw_deg == pytest.approx(90.0, abs=1.0)
    assert mode(v) == Px4Mode.HOLD


def test_land_descends_and_disarms_on_the_ground() -> None:
    v = airborne(make(COM_DISARM_LAND=1.0))
    assert v.autopilot.land(v.sim_time_s()) == ACCEPTED
    run(v, 1.5)
    assert landed(v) == LandedState.LANDING
    assert v.truth.v_ned_m_s[2] == pytest.approx(0.7, abs=0.1)  # MPC_LAND_SPEED
    run_until(v, lambda: not v.truth.in_air, 10.0, "touchdown")
    assert v.truth.armed
    run_until(v, lambda: not v.truth.armed, 3.0, "disarm after landing")
    assert landed(v) == LandedState.ON_GROUND


def test_rtl_climbs_returns_lands_and_disarms() -> None:
    v = airborne(make(COM_DISARM_LAND=0.5, MPC_XY_CRUISE=4.0))
    away = v.truth.p_ned_m + np.array([-12.0, 8.0, 0.0])
    v.autopilot.reposition(v.sim_time_s(), away, None, None)
    run(v, 8.0)
    assert v.autopilot.set_mode(v.sim_time_s(), Px4Mode.RTL) == ACCEPTED
    max_alt = 0.0
    for _ in range(round(40.0 / DT)):
        v.step(DT)
        max_alt = max(max_alt, float(-v.truth.p_ned_m[2]))
        if not v.truth.armed:
            break
    assert not v.truth.armed
    assert max_alt == pytest.approx(6.0, abs=0.4)  # RTL_RETURN_ALT
    assert np.hypot(*v.truth.p_ned_m[:2]) < 0.5
    assert v.truth.p_ned_m[2] == 0.0


def test_offboard_entry_needs_a_live_stream() -> None:
    v = airborne(make())
    t = v.sim_time_s()
    assert v.autopilot.set_mode(t, Px4Mode.OFFBOARD) == TEMPORARILY_REJECTED  # no setpoints
    setpoint(v, FRAME_BODY_NED, MASK_VEL_YAWRATE, (0.0, 0.0, 0.0))
    # One setpoint: the switch waits for the stream to qualify, then gives up.
    assert v.autopilot.set_mode(v.sim_time_s(), Px4Mode.OFFBOARD) is None
    result = None
    while result is None:
        v.step(DT)
        result = v.autopilot.poll_pending_offboard(v.sim_time_s())
    assert result == TEMPORARILY_REJECTED and mode(v) == Px4Mode.HOLD
    for _ in range(5):
        setpoint(v, FRAME_BODY_NED, MASK_VEL_YAWRATE, (0.0, 0.0, 0.0))
        run(v, 0.05)
    assert v.autopilot.set_mode(v.sim_time_s(), Px4Mode.OFFBOARD) == ACCEPTED
    assert mode(v) == Px4Mode.OFFBOARD


def stream(
    v: SimVehicle,
    seconds: float,
    frame: int,
    mask: int,
    vel: tuple[float, float, float],
    yaw_deg: float = 0.0,
    rate: float = 0.0,
) -> None:
    for _ in range(round(seconds / 0.05)):
        setpoint(v, frame, mask, vel, yaw_deg, rate)
        run(v, 0.05)


def test_offboard_body_velocity_is_rotated_by_yaw_and_yaw_rate_is_flown() -> None:
    v = airborne(make())
    stream(v, 0.3, FRAME_BODY_NED, MASK_VEL_YAWRATE, (0.0, 0.0, 0.0))
    assert v.autopilot.set_mode(v.sim_time_s(), Px4Mode.OFFBOARD) == ACCEPTED
    # Turn to face east with a yaw rate, then fly "forward": that must be east.
    # The yaw-rate loop lags by its time constant tau, in and out: 45 deg/s for 2 s turns
    # 90 deg (plus 45 * tau of lag-out, minus the same of lag-in).
    stream(v, 2.0, FRAME_BODY_NED, MASK_VEL_YAWRATE, (0.0, 0.0, 0.0), rate=45.0)
    stream(v, 2.0, FRAME_BODY_NED, MASK_VEL_YAWRATE, (0.0, 0.0, 0.0))
    assert v.truth.yaw_deg == pytest.approx(90.0, abs=3.0)
    stream(v, 15.0, FRAME_BODY_NED, MASK_VEL_YAWRATE, (2.0, 0.0, 0.0))
    assert np.allclose(v.truth.v_ned_m_s, [0.0, 2.0, 0.0], atol=0.15)


def test_offboard_ned_velocity_with_absolute_yaw() -> None:
    v = airborne(make())
    stream(v, 0.3, FRAME_LOCAL_NED, MASK_VEL_YAW, (0.0, 0.0, 0.0))
    assert v.autopilot.set_mode(v.sim_time_s(), Px4Mode.OFFBOARD) == ACCEPTED
    stream(v, 15.0, FRAME_LOCAL_NED, MASK_VEL_YAW, (-1.0, 1.0, -0.5), yaw_deg=-45.0)
    assert np.allclose(v.truth.v_ned_m_s, [-1.0, 1.0, -0.5], atol=0.1)
    assert v.truth.yaw_deg == pytest.approx(-45.0, abs=1.0)


@pytest.mark.parametrize(
    ("act", "want"),
    [(0, Px4Mode.LAND), (3, Px4Mode.RTL), (4, Px4Mode.LAND), (5, Px4Mode.HOLD)],
)
def test_offboard_loss_after_com_of_loss_t_runs_com_obl_rc_act(act: int, want: Px4Mode) -> None:
    # PX4 v1.16 (SIH, measured): the default 0 (Position) needs RC, so a companion-only vehicle
    # lands where it is; 3 returns, 5 holds.
    v = airborne(make(COM_OBL_RC_ACT=float(act)))
    z0 = float(v.truth.p_ned_m[2])
    stream(v, 0.3, FRAME_BODY_NED, MASK_VEL_YAWRATE, (0.0, 0.0, 0.0))
    assert v.autopilot.set_mode(v.sim_time_s(), Px4Mode.OFFBOARD) == ACCEPTED
    stream(v, 2.0, FRAME_BODY_NED, MASK_VEL_YAWRATE, (2.0, 0.0, 0.0))
    v.autopilot.status_texts.clear()
    run(v, 0.9)
    assert mode(v) == Px4Mode.OFFBOARD  # still flying the last setpoint
    run(v, 0.2)
    assert mode(v) == want
    texts = [t for _, t in v.autopilot.status_texts]
    assert texts[0] == "Failsafe activated", texts
    v_north = []
    for _ in range(round(4.0 / DT)):
        v.step(DT)
        v_north.append(float(v.truth.v_ned_m_s[0]))
    if want != Px4Mode.RTL:  # (RTL flies home, which is behind)
        assert min(v_north) > -0.2  # brakes to a stop ahead; not back to the switch point
    if want == Px4Mode.HOLD:
        assert np.linalg.norm(v.truth.v_ned_m_s) < 0.1
    elif want == Px4Mode.LAND:
        assert "Landing at current position" in texts
        assert float(v.truth.p_ned_m[2]) > z0 + 1.0  # descending where it is
        assert np.linalg.norm(v.truth.v_ned_m_s[:2]) < 0.1
    else:
        assert float(v.truth.p_ned_m[2]) < z0 - 0.5  # RTL climbs first


def test_hold_in_gusty_wind_shows_small_real_errors() -> None:
    v = airborne(make())
    wp = WindParams(steady_ned_m_s=(0.0, 6.0, 0.0), gust_sigma_m_s=1.5, gust_correlation_s=2.0)
    rng = np.random.default_rng(3)
    gust = GustState.calm()
    hold = v.truth.p_ned_m.copy()
    errors = []
    for i in range(round(40.0 / DT)):
        gust = step_gust(gust, wp, DT, rng)
        v.step(DT, wind_ned_m_s=wind_at(gust, wp))
        if i * DT > 10.0:
            errors.append(float(np.linalg.norm(v.truth.p_ned_m - hold)))
    assert 0.02 < float(np.mean(errors)) < 0.6
    assert max(errors) < 1.5
    assert v.truth.roll_deg < -2.0  # the wind blows east: lean left (west) into it


def test_gps_error_is_seeded_bounded_and_slowly_varying() -> None:
    def errors(seed: int) -> np.ndarray:
        gps = GpsError(GpsErrorParams(), np.random.default_rng(seed))
        out = []
        for _ in range(600):
            for _ in range(10):
                gps.step(0.1)
            out.append(gps.error_ned_m)
        return np.array(out)  # one sample a second for 10 minutes

    a, b, c = errors(5), errors(5), errors(6)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    horizontal = np.hypot(a[:, 0], a[:, 1])
    assert 0.3 < float(np.sqrt(np.mean(horizontal**2))) < 2.0  # "about 1 m"
    assert float(np.max(np.abs(a[:, :2]))) <= 3 * 0.7 + 1e-9
    assert float(np.max(np.abs(np.diff(a, axis=0)))) < 0.3  # per second: no jumps


def test_gps_error_and_glitch_touch_the_report_not_the_truth() -> None:
    v = make(gps_error=True)
    run(v, 0.5)
    assert 0.0 < float(np.linalg.norm(v.reported_p_ned_m - v.truth.p_ned_m)) < 3.0
    truth_before = v.truth.p_ned_m
    before = v.reported_p_ned_m
    local_before = v.snapshot().p_local_ned_m
    v.gps_glitch(np.array([5.0, 0.0, 0.0]))
    assert v.reported_p_ned_m[0] - before[0] == pytest.approx(5.0, abs=0.01)
    assert v.snapshot().p_local_ned_m[0] - local_before[0] == pytest.approx(5.0, abs=0.01)
    assert np.array_equal(v.truth.p_ned_m, truth_before)


def test_battery_drains_faster_in_hover_than_idle() -> None:
    idle = make()
    run(idle, 20.0)
    idle_used = 100.0 - idle.battery_percent
    v = airborne(make())
    start = v.battery_percent
    run(v, 20.0)
    hover_used = start - v.battery_percent
    assert hover_used > 20 * idle_used > 0
    # 24 A from 10 Ah: about 0.067 %/s.
    assert hover_used == pytest.approx(20 * 24.0 / 36.0 / 10.0, rel=0.15)
    assert math.isfinite(v.snapshot().voltage_v) and v.snapshot().voltage_v < 25.2


def test_after_a_disarm_px4_returns_to_offboard_and_refuses_to_arm_there_until_hold() -> None:
    # PX4 v1.16 (UserModeIntention::onDisarm): after landing, the vehicle returns to the last
    # mode it could arm in; OFFBOARD without a setpoint stream then refuses every arm.
    v = airborne(make(COM_DISARM_LAND=0.5))
    stream(v, 0.3, FRAME_BODY_NED, MASK_VEL_YAWRATE, (0.0, 0.0, 0.0))
    assert v.autopilot.set_mode(v.sim_time_s(), Px4Mode.OFFBOARD) == ACCEPTED
    stream(v, 1.0, FRAME_BODY_NED, MASK_VEL_YAWRATE, (0.0, 0.0, 0.0))
    assert v.autopilot.land(v.sim_time_s()) == ACCEPTED
    run_until(v, lambda: not v.truth.armed, 30.0, "landed and disarmed")
    assert mode(v) == Px4Mode.OFFBOARD
    v.autopilot.status_texts.clear()
    assert arm(v) == DENIED
    texts = [t for _, t in v.autopilot.status_texts]
    assert "Preflight Fail: No offboard signal" in texts
    assert "Arming denied: Resolve system health failures first" in texts
    assert not v.snapshot().armable_mode
    assert v.autopilot.set_mode(v.sim_time_s(), Px4Mode.HOLD) == ACCEPTED
    assert v.snapshot().armable_mode
    assert arm(v) == ACCEPTED


def test_arming_is_refused_in_land_and_rtl() -> None:
    v = make()
    run(v, 0.3)
    for m in (Px4Mode.LAND, Px4Mode.RTL):
        assert v.autopilot.set_mode(v.sim_time_s(), m) == ACCEPTED
        assert arm(v) == DENIED
    assert v.autopilot.set_mode(v.sim_time_s(), Px4Mode.HOLD) == ACCEPTED
    assert arm(v) == ACCEPTED
