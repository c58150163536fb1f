"""Flight layer settings: connection, readiness, offboard watchdog."""

from __future__ import annotations

from pydantic import Field

from aerobridge.config.base import Section


class FlightConfig(Section):
    connection_url: str = Field(
        "udpin://0.0.0.0:14540", description="MAVSDK connection string of the flight controller"
    )
    connect_timeout_s: float = Field(20.0, gt=0)
    ready_timeout_s: float = Field(60.0, gt=0)
    command_timeout_s: float = Field(10.0, gt=0)
    takeoff_altitude_m: float = Field(5.0, gt=0, le=120, description="Above home")
    goto_tolerance_m: float = Field(1.0, gt=0)
    goto_timeout_s: float = Field(120.0, gt=0)
    setpoint_stale_s: float = Field(
        0.3, gt=0, description="Watchdog: no fresh setpoint for this long -> zero velocity, hold"
    )
    telemetry_stale_s: float = Field(1.0, gt=0, description="Older telemetry counts as lost")
    connection_lost_s: float = Field(3.0, gt=0, description="No heartbeat for this long -> lost")
