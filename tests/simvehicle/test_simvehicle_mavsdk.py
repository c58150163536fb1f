"""The simulated vehicle through real native MAVSDK on real UDP sockets."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mavsdk.asyncio.plugins.action import ActionError
from mavsdk.asyncio.plugins.offboard import VelocityBodyYawspeed, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode
from mavsdk.autopilot import Autopilot

from aerobridge.geometry import geodetic_from_ned
from aerobridge.sim.px4_modes import Px4Mode
from aerobridge.sim.vehicle import SimVehicle

from .conftest import Drone, connect, fast_params, first, free_udp_port, takeoff, until, wait_ready


async def test_health_ok_then_arm_refused_without_gps_fix_and_accepted_with_it(
    drone: Drone,
) -> None:
    await wait_ready(drone)
    info = await drone.telemetry.home()
    assert info.absolute_altitude_m == pytest.approx(488.0, abs=3.0)
    drone.vehicle.set_gps_fix(False)
    await first(
        drone.telemetry.subscribe_health(), lambda h: not h.is_global_position_ok, "fix lost"
    )
    with pytest.raises(ActionError):
        await drone.action.arm()
    assert not drone.vehicle.truth.armed
    drone.vehicle.set_gps_fix(True)
    await wait_ready(drone)
    await drone.action.arm()
    await first(drone.telemetry.subscribe_armed(), lambda a: a, "armed telemetry")
    battery = await drone.telemetry.battery()
    assert 95.0 < battery.remaining_percent <= 100.0
    assert 22.0 < battery.voltage_v < 25.3


async def test_takeoff_goto_land_disarms(drone: Drone) -> None:
    await drone.action.set_takeoff_altitude(2.5)
    assert await drone.action.get_takeoff_altitude() == pytest.approx(2.5)
    await takeoff(drone)
    assert await first(drone.telemetry.subscribe_in_air(), lambda a: a, "in air")
    v = drone.vehicle
    assert -v.truth.p_ned_m[2] == pytest.approx(2.5, abs=1.0)  # truth differs by GPS error
    home = await drone.telemetry.home()
    target = geodetic_from_ned(v.reported_p_ned_m + np.array([3.0, 0.0, -0.5]), v.origin)
    await drone.action.goto_location(target.lat_deg, target.lon_deg, target.alt_amsl_m, 90.0)

    def near(p: object) -> bool:
        dn = math.radians(p.latitude_deg - target.lat_deg) * 6378137.0  # type: ignore[attr-defined]
        return abs(dn) < 0.3 and abs(p.absolute_altitude_m - target.alt_amsl_m) < 0.3  # type: ignore[attr-defined]

    await first(drone.telemetry.subscribe_position(), near, "goto target")
    await until(lambda: abs(v.truth.yaw_deg - 90.0) < 2.0, "goto yaw")
    mode = await first(drone.telemetry.subscribe_flight_mode(), lambda m: True, "mode")
    assert mode == FlightMode.HOLD
    await drone.action.land()
    await first(drone.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.LAND, "LAND")
    await first(drone.telemetry.subscribe_armed(), lambda a: not a, "disarmed after landing")
    assert not v.truth.in_air
    assert home.relative_altitude_m == pytest.approx(0.0, abs=0.01)


async def test_offboard_body_velocity_yaw_rate_then_stop_holds(drone: Drone) -> None:
    await takeoff(drone)
    v = drone.vehicle
    await drone.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
    await drone.offboard.start()
    await first(
        drone.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD, "OFFBOARD"
    )
    await drone.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 60.0))
    await until(lambda: abs(v.truth.yaw_deg - 90.0) < 10.0, "yawed to east")
    await drone.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
    await drone.offboard.set_velocity_body(VelocityBodyYawspeed(1.5, 0.0, 0.0, 0.0))
    # Body forward at heading ~90 deg is east.
    await until(lambda: v.truth.v_ned_m_s[1] > 1.3, "flying east")
    yaw = math.radians(v.truth.yaw_deg)
    assert v.truth.v_ned_m_s[0] == pytest.approx(1.5 * math.cos(yaw), abs=0.25)
    await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, -0.5, 0.0))
    await until(lambda: abs(v.truth.yaw_deg) < 3.0 and v.truth.v_ned_m_s[2] < -0.4, "ned+yaw")
    await drone.offboard.stop()
    await first(drone.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, "HOLD")
    await until(lambda: float(np.linalg.norm(v.truth.v_ned_m_s)) < 0.15, "stopped in hold")


async def test_rtl_climbs_returns_and_disarms(drone: Drone) -> None:
    await drone.action.set_return_to_launch_altitude(4.0)
    await takeoff(drone)
    v = drone.vehicle
    away = geodetic_from_ned(v.reported_p_ned_m + np.array([-4.0, 3.0, 0.0]), v.origin)
    await drone.action.goto_location(away.lat_deg, away.lon_deg, away.alt_amsl_m, 0.0)
    await until(lambda: float(np.hypot(*v.truth.p_ned_m[:2])) > 4.0, "away from home")
    await drone.action.return_to_launch()
    await first(
        drone.telemetry.subscribe_flight_mode(),
        lambda m: m == FlightMode.RETURN_TO_LAUNCH,
        "RTL mode",
    )
    peak = 0.0

    def done() -> bool:
        nonlocal peak
        peak = max(peak, float(-v.truth.p_ned_m[2]))
        return not v.truth.armed

    await until(done, "disarmed after RTL", timeout_s=45.0)
    assert peak > 3.0  # climbed toward RTL_RETURN_ALT before returning
    # Home is where it armed, as reported: within the GPS error of the true start point.
    assert float(np.hypot(*v.truth.p_ned_m[:2])) < 3.0


async def test_two_vehicles_in_one_process_have_their_own_system_ids() -> None:
    ports = [free_udp_port(), free_udp_port()]
    vehicles = [
        SimVehicle(
            instance=i,
            listen_port=0,
            target=("127.0.0.1", ports[i]),
            params=fast_params(),
            seed=i,
        )
        for i in range(2)
    ]
    for veh in vehicles:
        await veh.start()
    drones = []
    try:
        for veh, port in zip(vehicles, ports, strict=True):
            drones.append(await connect(veh, port))
        for d in drones:
            await wait_ready(d)
        await drones[1].action.arm()
        await until(lambda: vehicles[1].truth.armed, "vehicle 1 armed")
        assert not vehicles[0].truth.armed
        assert [await d.system.get_system_id() for d in drones] == [1, 2]
        assert [await d.system.autopilot_type() for d in drones] == [Autopilot.PX4] * 2
        assert [veh.sysid for veh in vehicles] == [1, 2]
    finally:
        for d in drones:
            d.mavsdk.destroy()
        for veh in vehicles:
            await veh.stop()


async def test_link_drop_disconnects_and_recovers(drone: Drone) -> None:
    await wait_ready(drone)
    drone.vehicle.set_link_up(False)
    await first(drone.system.is_connected_state(), lambda c: not c, "disconnected")
    assert drone.vehicle.truth.mode == Px4Mode.HOLD
    drone.vehicle.set_link_up(True)
    await first(drone.system.is_connected_state(), lambda c: c, "reconnected")
