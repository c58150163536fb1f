"""MAVSDK structs -> flight-layer types, using MAVSDK's own telemetry classes."""

from __future__ import annotations

import math

from mavsdk.asyncio.plugins.telemetry import (
    Battery,
    EulerAngle,
    FlightMode,
    Health,
    HomePosition,
    Position,
    VelocityNed,
)

from aerobridge.flight import convert
from aerobridge.flight.types import FlightMode as Mode
from aerobridge.flight.types import Health as OurHealth


def test_flight_modes_map_by_name_and_unknown_ones_are_other() -> None:
    assert convert.flight_mode(FlightMode.OFFBOARD) is Mode.OFFBOARD
    assert convert.flight_mode(FlightMode.HOLD) is Mode.HOLD
    assert convert.flight_mode(FlightMode.RETURN_TO_LAUNCH) is Mode.RETURN_TO_LAUNCH
    assert convert.flight_mode(FlightMode.LAND) is Mode.LAND
    assert convert.flight_mode(FlightMode.FOLLOW_ME) is Mode.OTHER
    assert convert.flight_mode(FlightMode.ACRO) is Mode.OTHER


def test_position_home_velocity_attitude_battery() -> None:
    p = convert.position(Position(47.1, 8.5, 500.0, 12.0))
    assert (p.lat_deg, p.lon_deg, p.alt_amsl_m, p.alt_rel_m) == (47.1, 8.5, 500.0, 12.0)
    home = HomePosition()
    home.latitude_deg, home.longitude_deg = 47.0, 8.0
    home.absolute_altitude_m, home.relative_altitude_m = 488.0, 0.0
    assert convert.position(home).alt_amsl_m == 488.0
    v = convert.velocity_ned(VelocityNed(1.0, -2.0, 0.5))
    assert (v.north_m_s, v.east_m_s, v.down_m_s) == (1.0, -2.0, 0.5)
    a = convert.attitude(EulerAngle(1.0, 2.0, 90.0, 0))
    assert (a.roll_deg, a.pitch_deg, a.yaw_deg) == (1.0, 2.0, 90.0)
    b = convert.battery(Battery())
    assert math.isnan(b.voltage_v)  # unknown stays NaN, not 0


def test_health_and_readiness_failures_name_each_check() -> None:
    h = convert.health(Health())
    assert h == OurHealth(False, False, False, False)
    assert convert.readiness_failures(h) == [
        "global position not ok",
        "home position not ok",
        "not armable",
    ]
    assert convert.readiness_failures(OurHealth(True, True, True, True)) == []
    assert convert.readiness_failures(None) == ["no health telemetry received"]
