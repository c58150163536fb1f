"""The flight layer over native MAVSDK on real UDP, against the simulated PX4 and PX4 v1.16 SITL
(SIH; started through ``AEROBRIDGE_PX4_SITL``, skipped without it). Each test reads like a flight
card; motion is judged on each target's ground truth (the simulator's, or SIH's)."""

from __future__ import annotations

import asyncio
import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mavsdk.asyncio import MavsdkError

from aerobridge.flight.errors import (
    ArmingDenied,
    ConnectionLost,
    FlightError,
    NotReady,
    OffboardDeactivated,
    OffboardNotActive,
    WatchdogTripped,
)
from aerobridge.flight.mavsdk_vehicle import MavsdkVehicle, distance_3d_m
from aerobridge.flight.types import (
    AccelerationNed,
    FlightMode,
    StatusSeverity,
    VelocityBody,
    VelocityNed,
)
from aerobridge.geometry import GeoPoint, geodetic_from_ned, ned_from_geodetic, wrap_deg
from aerobridge.log import read_flight_log
from tests.flight.conftest import TAKEOFF_ALT_M, Target, events, flight_cfg, start_sim, stop_target

SETPOINT_PERIOD_S = 0.05  # 20 Hz, paced (not synchronised) with sleeps


def now_s() -> float:
    return asyncio.get_running_loop().time()


def is_subsequence(wanted: list[Any], seen: list[Any]) -> bool:
    it = iter(seen)
    return all(any(w == s for s in it) for w in wanted)


def velocity_yaw(v: MavsdkVehicle) -> tuple[np.ndarray, float, float]:
    """The autopilot's own NED velocity, heading and their receive time: what it flies on. (Its
    EKF is 0.3-0.5 m/s and several degrees off the truth for seconds at a time, on SIH and on
    the simulated vehicle alike: the flight layer's contract is that PX4 flies the setpoint.)"""
    vel, att = v.velocity_ned(), v.attitude()
    assert vel is not None and att is not None
    return (
        np.array([vel.value.north_m_s, vel.value.east_m_s, vel.value.down_m_s]),
        att.value.yaw_deg,
        att.t_rx_s,
    )


async def stream(
    v: MavsdkVehicle, setpoint: VelocityBody | VelocityNed | AccelerationNed, duration_s: float
) -> None:
    t_end = now_s() + duration_s
    while now_s() < t_end:
        if isinstance(setpoint, VelocityBody):
            await v.set_velocity_body(setpoint)
        elif isinstance(setpoint, AccelerationNed):
            await v.set_acceleration_ned(setpoint)
        else:
            await v.set_velocity_ned(setpoint)
        await asyncio.sleep(SETPOINT_PERIOD_S)


async def test_card_ready_arm_takeoff_goto_hold_land(
    target: Target, vehicle: MavsdkVehicle, flight_log: Path
) -> None:
    await vehicle.wait_until_ready(30.0)
    health = vehicle.health()
    assert health is not None and health.value.armable and health.value.home_position_ok
    await vehicle.arm()
    await vehicle.takeoff(TAKEOFF_ALT_M, 30.0)
    pos = vehicle.position()
    assert pos is not None and pos.value.alt_rel_m >= TAKEOFF_ALT_M - 0.5
    if target.sim is not None:
        assert -target.sim.truth.p_ned_m[2] == pytest.approx(TAKEOFF_ALT_M, abs=1.0)

    here = vehicle.fresh_position()
    dest = geodetic_from_ned(
        np.array([0.0, 6.0, -1.0]), GeoPoint(here.lat_deg, here.lon_deg, here.alt_amsl_m)
    )
    await vehicle.goto(dest.lat_deg, dest.lon_deg, dest.alt_amsl_m, 90.0, 1.0, 40.0)
    assert distance_3d_m(vehicle.fresh_position(), *vars(dest).values()) <= 1.0
    if target.sim is not None:
        home = target.sim.origin
        p_true = target.sim.truth.p_ned_m
        p_dest = ned_from_geodetic(dest, home)
        assert float(np.linalg.norm(p_true - p_dest)) < 2.5  # tolerance + simulated GPS error

    await vehicle.hold()
    await vehicle.wait_flight_mode(FlightMode.HOLD, 10.0)
    await vehicle.land()
    await vehicle.wait_landed(60.0)
    in_air = vehicle.in_air()
    assert in_air is not None and not in_air.value

    assert is_subsequence(
        [
            "flight.connect",
            "flight.connected",
            "flight.wait_ready",
            "flight.ready",
            "flight.arm",
            "flight.takeoff.set_altitude",
            "flight.takeoff",
            "flight.takeoff.reached",
            "flight.goto",
            "flight.goto.reached",
            "flight.hold",
            "flight.land",
            "flight.landed",
        ],
        events(flight_log),
    )
    assert not [e for e in read_flight_log(flight_log) if e.get("level") == "error"]


async def test_offboard_body_then_ned_velocity_then_acceleration_tracked(
    target: Target, flying: MavsdkVehicle
) -> None:
    v = flying
    with pytest.raises(OffboardNotActive):
        await v.set_velocity_body(VelocityBody())
    await v.start_offboard(VelocityBody())
    # Stream at once: waiting (here for the 1 Hz heartbeat to show OFFBOARD) trips the watchdog.
    cmd = VelocityBody(forward_m_s=1.0, yawspeed_deg_s=30.0)
    await stream(v, cmd, 3.0)  # PX4's velocity loop is slow against SIH's drag: let it rise
    mode = v.flight_mode()
    assert mode is not None and mode.value is FlightMode.OFFBOARD
    _, yaw0, t0 = velocity_yaw(v)
    body_samples = []
    for _ in range(8):
        await stream(v, cmd, 0.25)
        vel, yaw, _t = velocity_yaw(v)
        c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
        body_samples.append((vel[0] * c + vel[1] * s, -vel[0] * s + vel[1] * c))
    _, yaw1, t1 = velocity_yaw(v)
    yaw_rate = wrap_deg(yaw1 - yaw0) / (t1 - t0)
    assert yaw_rate == pytest.approx(30.0, abs=8.0)
    forward = float(np.mean([f for f, _ in body_samples]))
    right = float(np.mean([r for _, r in body_samples]))
    # SIH: 1 m/s body-forward reaches 0.6-0.8 m/s within 4 s; turning at 30 deg/s the velocity
    # lags the turning setpoint a little (a right component).
    assert 0.5 < forward < 1.2
    assert right == pytest.approx(0.0, abs=0.4)

    ned = VelocityNed(north_m_s=0.0, east_m_s=1.0, down_m_s=0.0, yaw_deg=90.0)
    await stream(v, ned, 3.0)
    # Averaged like the body part: one sample of PX4's estimate strays from its setpoint by up to
    # 0.65 m/s (p95 on SIH, docs/sitl.md); a single one failed CI once at 0.33 m/s north.
    ned_samples = []
    for _ in range(8):
        await stream(v, ned, 0.25)
        vel, yaw, _t = velocity_yaw(v)
        ned_samples.append(vel)
    north, east = (float(np.mean([s[i] for s in ned_samples])) for i in (0, 1))
    assert 0.6 < east < 1.2
    assert north == pytest.approx(0.0, abs=0.4)
    assert wrap_deg(yaw - 90.0) == pytest.approx(0.0, abs=8.0)

    # Acceleration only (no velocity loop): 1.5 m/s^2 west for 1 s against SIH's drag takes
    # about 1.5 m/s off the eastward speed (v' = a - k v); a velocity loop would have held it.
    # Judged on the truth where there is one (the EKF's velocity strays 0.3-0.65 m/s on SIH).
    def velocity() -> np.ndarray:
        return target.truth().v_ned_m_s if target.has_truth else velocity_yaw(v)[0]

    t_acc, before = now_s(), velocity()
    await stream(v, AccelerationNed(east_m_s2=-1.5, yaw_deg=90.0), 1.0)
    change = velocity() - before
    assert -float(change[1]) > 0.8
    # North and height held to the push of the attitude error (0.3 m/s^2 on SIH), no more.
    assert abs(float(change[0])) < 0.5 and abs(float(change[2])) < 0.5
    _, yaw, _t = velocity_yaw(v)
    assert wrap_deg(yaw - 90.0) == pytest.approx(0.0, abs=8.0)  # the yaw went with it
    if target.tap is not None:
        sent = target.tap.of_type("SET_POSITION_TARGET_LOCAL_NED", since_s=t_acc)
        acc = [m for m in sent if math.isnan(m.vx)]
        assert acc and all(m.afy == pytest.approx(-1.5) and math.isnan(m.x) for m in acc)
    await stream(v, VelocityNed(yaw_deg=90.0), 1.0)

    await v.stop_offboard()
    await v.wait_flight_mode(FlightMode.HOLD, 10.0)
    assert v.offboard_error() is None


async def test_watchdog_stale_setpoints_zero_then_hold(
    target: Target, flying: MavsdkVehicle, flight_log: Path
) -> None:
    v = flying
    v.cfg = v.cfg.model_copy(update={"setpoint_stale_s": 0.3})
    v._watchdog.stale_s = 0.3  # what this test judges: the mission-loop watchdog's default
    await v.start_offboard(VelocityBody(forward_m_s=1.0))
    await stream(v, VelocityBody(forward_m_s=1.0), 1.0)
    t_last = now_s()  # the caller stalls from here on

    await asyncio.wait_for(v.offboard_ended.wait(), 10.0)
    assert isinstance(v.offboard_error(), WatchdogTripped)
    await v.wait_flight_mode(FlightMode.HOLD, 10.0)
    with pytest.raises(WatchdogTripped):
        await v.set_velocity_body(VelocityBody(forward_m_s=1.0))

    names = events(flight_log)
    assert is_subsequence(
        ["flight.offboard.start", "flight.watchdog.tripped", "flight.watchdog.hold"], names
    )
    tripped = next(
        e for e in read_flight_log(flight_log) if e["event"] == "flight.watchdog.tripped"
    )
    assert tripped["age_s"] >= v.cfg.setpoint_stale_s

    if target.tap is not None:
        sent = target.tap.of_type("SET_POSITION_TARGET_LOCAL_NED", since_s=t_last)
        # MAVSDK kept re-sending our last 1 m/s setpoint by itself (why the watchdog exists) ...
        assert any(m.vx == pytest.approx(1.0) for m in sent)
        # ... until the watchdog replaced it with zero velocity in the same body frame.
        zeros = [m for m in sent if (m.vx, m.vy, m.vz, m.yaw_rate) == (0.0, 0.0, 0.0, 0.0)]
        assert zeros and all(m.coordinate_frame == 8 for m in zeros)
        first_zero = sent.index(zeros[0])
        assert all(m.vx == 0.0 for m in sent[first_zero:])
    if target.sim is not None:
        # Zero velocity, then HOLD: it stops (the estimator's error keeps it moving a little).
        await v.telemetry.wait_until(
            lambda: float(np.linalg.norm(target.truth().v_ned_m_s[:2])) < 0.5, 10.0
        )
        assert float(np.linalg.norm(target.truth().v_ned_m_s[:2])) < 0.5


@pytest.mark.parametrize("target", ["sim"], indirect=True)  # the wire: the simulator's tap
async def test_a_stalled_acceleration_setpoint_becomes_zero_velocity(
    target: Target, flying: MavsdkVehicle
) -> None:
    # MAVSDK repeats the last setpoint by itself: an acceleration repeated keeps accelerating,
    # so the watchdog's zero is a velocity (NED, at the last yaw), never a zero acceleration.
    v = flying
    v.cfg = v.cfg.model_copy(update={"setpoint_stale_s": 0.3})
    v._watchdog.stale_s = 0.3
    await v.start_offboard(VelocityNed(yaw_deg=45.0))
    await stream(v, AccelerationNed(north_m_s2=0.5, yaw_deg=45.0), 0.5)
    t_last = now_s()
    await asyncio.wait_for(v.offboard_ended.wait(), 10.0)
    assert isinstance(v.offboard_error(), WatchdogTripped)
    await v.wait_flight_mode(FlightMode.HOLD, 10.0)  # after the zero
    assert target.tap is not None
    sent = target.tap.of_type("SET_POSITION_TARGET_LOCAL_NED", since_s=t_last)
    zeros = [m for m in sent if (m.vx, m.vy, m.vz) == (0.0, 0.0, 0.0)]
    assert zeros and all(m.coordinate_frame == 1 for m in zeros)
    assert all(m.yaw == pytest.approx(math.radians(45.0)) for m in zeros)
    assert all(not math.isnan(m.vx) for m in sent[sent.index(zeros[0]) :])


async def test_offboard_loss_failsafe_is_reported_not_fought(
    target: Target, flying: MavsdkVehicle, flight_log: Path
) -> None:
    v = flying
    await v.start_offboard(VelocityBody())
    await stream(v, VelocityBody(), 0.5)
    v.abandon_offboard()  # setpoint stream stops at the MAVLink level; no mode command
    t_drop = now_s()

    await asyncio.wait_for(v.offboard_ended.wait(), 15.0)
    err = v.offboard_error()
    assert isinstance(err, OffboardDeactivated) and not isinstance(err, WatchdogTripped)
    mode = v.flight_mode()
    assert mode is not None and mode.value is not FlightMode.OFFBOARD
    with pytest.raises(OffboardDeactivated):
        await v.set_velocity_body(VelocityBody())
    await v.stop_offboard()  # the autopilot is in charge: commands nothing

    stop_events = [e for e in read_flight_log(flight_log) if e["event"] == "flight.offboard.stop"]
    assert stop_events and stop_events[-1].get("skipped") is True
    assert is_subsequence(
        ["flight.offboard.abandoned", "flight.offboard.deactivated"], events(flight_log)
    )
    if target.tap is not None:
        assert not target.tap.of_type("SET_POSITION_TARGET_LOCAL_NED", since_s=t_drop + 0.2)
        set_modes = [
            m for m in target.tap.of_type("COMMAND_LONG", since_s=t_drop) if m.command == 176
        ]
        assert not set_modes


async def test_after_an_offboard_failsafe_the_next_arm_switches_to_hold(
    target: Target, flying: MavsdkVehicle, flight_log: Path
) -> None:
    # PX4 v1.16: after a disarm the vehicle returns to the last mode it could arm in; left in
    # OFFBOARD without a setpoint stream it refuses every arm ("Resolve system health failures
    # first"). The flight layer says why, and arms in HOLD as a PX4 user would.
    v = flying
    await v.start_offboard(VelocityBody())
    await stream(v, VelocityBody(), 1.0)
    v.abandon_offboard()  # the stream dies: PX4's offboard-loss failsafe takes over
    await asyncio.wait_for(v.offboard_ended.wait(), 15.0)
    in_air = v.in_air()
    if in_air is not None and in_air.value:
        await v.land()  # PX4's failsafe may be landing already; the simulator holds
    await v.wait_landed(60.0)
    armed = v.telemetry.armed
    assert await v.telemetry.wait_until(
        lambda: armed.sample is not None and not armed.sample.value, 15.0
    )
    mode = v.flight_mode()
    assert mode is not None and mode.value is not FlightMode.HOLD, mode
    with pytest.raises(MavsdkError):
        await v._action.arm()  # what the old flight layer did: arm in whatever mode it found
    assert await v.telemetry.wait_until(
        lambda: "Resolve system health failures first" in " ".join(v.readiness_failures()), 5.0
    ), v.readiness_failures()
    assert "not armable" in " ".join(v.readiness_failures())

    await v.arm()
    assert await v.telemetry.wait_until(
        lambda: armed.sample is not None and armed.sample.value, 5.0
    )
    assert "flight.arm.hold_first" in events(flight_log)
    await v.land_and_reset(30.0)
    state = v.state()
    assert state.armed is not None and not state.armed.value
    assert state.flight_mode is not None and state.flight_mode.value is FlightMode.HOLD


async def test_arm_denied_says_why(sim_target: Target) -> None:
    sim = sim_target.require_sim()
    v = MavsdkVehicle(flight_cfg(), name="lowbatt")
    await v.connect(sim_target.url, 15.0)
    try:
        await v.wait_until_ready(30.0)
        sim.set_battery_percent(5.0)
        with pytest.raises(ArmingDenied, match="Preflight Fail: low battery"):
            await v.arm()
    finally:
        await v.close()


async def test_state_changes_are_numbered_and_stamped(
    target: Target, vehicle: MavsdkVehicle
) -> None:
    v = vehicle
    await v.wait_until_ready(30.0)
    watch = v.watch_state()
    await v.arm()
    await v.takeoff(TAKEOFF_ALT_M, 30.0)
    await v.land()
    await v.wait_landed(60.0)
    armed = v.telemetry.armed
    assert await v.telemetry.wait_until(
        lambda: armed.sample is not None and not armed.sample.value, 15.0
    )
    changes = watch.pending()
    watch.close()
    seen = [(c.field, getattr(c.new, "value", c.new)) for c in changes]
    # Armed, took off, flew, landed, disarmed by landing: every step, in order per field (one
    # HEARTBEAT carries mode and armed state together: their order between fields is free).
    assert is_subsequence([("armed", True), ("armed", False)], seen), seen
    assert is_subsequence([("flight_mode", "takeoff"), ("flight_mode", "land")], seen), seen
    assert is_subsequence(
        [
            ("landed_state", "taking_off"),
            ("landed_state", "landing"),
            ("landed_state", "on_ground"),
        ],
        seen,
    ), seen
    assert seen.index(("armed", False)) > seen.index(("landed_state", "on_ground"))
    assert [c.seq for c in changes] == sorted(c.seq for c in changes)
    assert all(a.t_rx_s <= b.t_rx_s for a, b in itertools.pairwise(changes))
    assert v.state().last_change_seq >= changes[-1].seq


async def test_return_to_launch(target: Target, flying: MavsdkVehicle) -> None:
    v = flying
    home = v.home()
    assert home is not None
    here = v.fresh_position()
    away = geodetic_from_ned(
        np.array([5.0, 0.0, 0.0]), GeoPoint(here.lat_deg, here.lon_deg, here.alt_amsl_m)
    )
    await v.goto(away.lat_deg, away.lon_deg, away.alt_amsl_m, 0.0, 1.0, 30.0)
    await v.return_to_launch()
    await v.wait_flight_mode(FlightMode.RETURN_TO_LAUNCH, 10.0)
    await v.wait_landed(120.0)
    pos = v.fresh_position()
    horizontal_m = distance_3d_m(pos, home.value.lat_deg, home.value.lon_deg, pos.alt_amsl_m)
    assert horizontal_m < 2.0
    if target.sim is not None:  # the simulator's world origin is its home
        assert float(np.linalg.norm(target.truth().p_ned_m[:2])) < 2.0


async def test_connection_loss_is_detected_and_recovers(sim_target: Target) -> None:
    sim = sim_target.require_sim()
    v = MavsdkVehicle(flight_cfg(connection_lost_s=1.5), name="lossy")
    await v.connect(sim_target.url, 15.0)
    try:
        await v.wait_until_ready(30.0)
        pending = asyncio.ensure_future(v.wait_flight_mode(FlightMode.OFFBOARD, 60.0))
        sim.set_link_up(False)
        reason = await asyncio.wait_for(v.wait_connection_lost(), 15.0)
        assert reason
        with pytest.raises(ConnectionLost):
            await asyncio.wait_for(pending, 5.0)
        with pytest.raises(ConnectionLost):
            await v.arm()
        assert not v.is_connected()

        sim.set_link_up(True)
        assert await v.telemetry.wait_until(v.is_connected, 15.0)
        await v.arm()
    finally:
        await v.close()


async def test_status_text_reaches_the_autopilot_link(sim_target: Target) -> None:
    tap = sim_target.tap
    assert tap is not None
    v = MavsdkVehicle(flight_cfg(), name="gcs-text")
    await v.connect(sim_target.url, 15.0)
    try:
        t0 = now_s()
        await v.send_status_text("phase: approach", StatusSeverity.WARNING)
        msg = await tap.wait_for("STATUSTEXT", 10.0, since_s=t0)
        assert msg.text == "phase: approach"
        assert msg.severity == 4  # MAV_SEVERITY_WARNING
        # A companion computer of system 1: QGC files it under that vehicle.
        assert msg.get_srcSystem() == 1
        assert msg.get_srcComponent() != 1
        long_text = "x" * 60 + "END"
        t1 = now_s()
        await v.send_status_text(long_text)
        await tap.wait_for("STATUSTEXT", 10.0, since_s=t1)
        chunks = [m for m in tap.of_type("STATUSTEXT", since_s=t1)]
        assert len(chunks) == 2 and chunks[0].id == chunks[1].id != 0
        assert "".join(c.text for c in chunks) == long_text
    finally:
        await v.close()


async def test_two_vehicles_in_one_process(flight_log: Path) -> None:
    a, b = await start_sim(instance=0, seed=1), await start_sim(instance=1, seed=2)
    va = MavsdkVehicle(flight_cfg(mavlink_system_id=1), name="a")
    vb = MavsdkVehicle(flight_cfg(mavlink_system_id=2), name="b")
    try:
        await asyncio.gather(va.connect(a.url, 15.0), vb.connect(b.url, 15.0))
        await asyncio.gather(va.wait_until_ready(30.0), vb.wait_until_ready(30.0))
        await asyncio.gather(va.arm(), vb.arm())
        await asyncio.gather(va.takeoff(1.5, 30.0), vb.takeoff(3.0, 30.0))
        assert a.sim is not None and b.sim is not None
        await asyncio.gather(va.hold(), vb.hold())
        alt_a, alt_b = -a.sim.truth.p_ned_m[2], -b.sim.truth.p_ned_m[2]
        assert alt_a == pytest.approx(1.5, abs=0.8)
        assert alt_b == pytest.approx(3.0, abs=0.8)

        assert b.tap is not None and a.tap is not None
        t0 = now_s()
        await vb.send_status_text("b: holding")
        msg = await b.tap.wait_for("STATUSTEXT", 10.0, since_s=t0)
        assert msg.get_srcSystem() == 2
        assert not a.tap.of_type("STATUSTEXT", since_s=t0)
        connected = [e for e in read_flight_log(flight_log) if e["event"] == "flight.connected"]
        assert {(e["vehicle"], e["system_id"]) for e in connected} == {("a", 1), ("b", 2)}
    finally:
        await asyncio.gather(va.close(), vb.close())
        await stop_target(a)
        await stop_target(b)


async def test_not_ready_names_the_failed_check(sim_target: Target) -> None:
    sim = sim_target.require_sim()
    sim.set_gps_fix(False)
    v = MavsdkVehicle(flight_cfg(), name="nofix")
    await v.connect(sim_target.url, 15.0)
    try:
        with pytest.raises(NotReady, match="global position not ok"):
            await v.wait_until_ready(2.0)
        sim.set_gps_fix(True)
        await v.wait_until_ready(30.0)
    finally:
        await v.close()


async def test_close_wakes_waiters_and_refuses_later_calls(sim_target: Target) -> None:
    v = MavsdkVehicle(flight_cfg(), name="closing")
    await v.connect(sim_target.url, 15.0)
    pending = asyncio.ensure_future(v.wait_flight_mode(FlightMode.OFFBOARD, 60.0))
    await asyncio.sleep(0)
    await v.close()
    with pytest.raises(ConnectionLost, match="closed"):
        await asyncio.wait_for(pending, 5.0)
    with pytest.raises(FlightError, match="after close"):
        await v.arm()
    await v.close()  # idempotent
