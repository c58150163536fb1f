from __future__ import annotations

import asyncio

from aerobridge.flight.mavsdk_vehicle import MavsdkVehicle
from aerobridge.flight.types import FlightMode
from tests.flight.conftest import flight_cfg
from tests.flight.flight_fakes import ManualClock


async def test_heartbeat_silence_marks_lost_on_our_clock_not_mavsdks() -> None:
    """MAVSDK may still say 'connected'; our own heartbeat-age check must trip at connection_lost_s."""
    clock = ManualClock(0.0)
    v = MavsdkVehicle(flight_cfg(connection_lost_s=1.0), clock, name="hb")
    v.telemetry.put(v.telemetry.flight_mode, FlightMode.HOLD)  # one heartbeat at t=0
    task = asyncio.ensure_future(v._watch_heartbeat())
    try:
        for _ in range(4):  # t = 0.25 .. 1.0: still fresh
            await clock.advance(0.25)
            assert not v.connection_lost.is_set()
        await clock.advance(0.25)  # t = 1.25 > 1.0
        assert v.connection_lost.is_set()
        assert "no heartbeat" in await v.wait_connection_lost()
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
