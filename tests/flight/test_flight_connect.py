"""Connecting: bad strings, busy ports and silence fail fast with the right error."""

from __future__ import annotations

import socket
import time

import pytest

from aerobridge.config.flight import FlightConfig
from aerobridge.flight.errors import (
    ConnectFailed,
    ConnectTimeout,
    FlightError,
    InvalidConnectionUrl,
)
from aerobridge.flight.mavsdk_vehicle import MavsdkVehicle
from tests.flight.flight_udp_tap import free_udp_port


async def test_bad_url_is_refused_before_mavsdk() -> None:
    v = MavsdkVehicle(FlightConfig())
    with pytest.raises(InvalidConnectionUrl, match=r"0\.0\.0\.0"):
        await v.connect("udpin://localhost:14540", 1.0)
    await v.close()


async def test_busy_port_is_connect_failed() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("0.0.0.0", 0))
        port = s.getsockname()[1]
        v = MavsdkVehicle(FlightConfig())
        with pytest.raises(ConnectFailed, match="BIND_ERROR"):
            await v.connect(f"udpin://0.0.0.0:{port}", 1.0)
        await v.close()


async def test_silence_is_connect_timeout_and_frees_the_port() -> None:
    port = free_udp_port()
    v = MavsdkVehicle(FlightConfig())
    t0 = time.monotonic()
    with pytest.raises(ConnectTimeout, match=f"{port}"):
        await v.connect(f"udpin://0.0.0.0:{port}", 0.5)
    assert time.monotonic() - t0 < 30.0  # bounded (generous: shared CI cores)
    await v.close()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("0.0.0.0", port))  # released after the failed connect


async def test_operations_before_connect_raise() -> None:
    v = MavsdkVehicle(FlightConfig())
    with pytest.raises(FlightError, match="before connect"):
        await v.arm()
    with pytest.raises(FlightError, match="before connect"):
        await v.start_offboard()
    assert v.position() is None and not v.is_connected()
    await v.close()


def test_implements_the_vehicle_protocol() -> None:
    from aerobridge.flight.api import Vehicle

    v: Vehicle = MavsdkVehicle(FlightConfig())  # mypy checks the protocol here
    for name in ("connect", "start_offboard", "set_velocity_body", "stop_offboard", "home"):
        assert callable(getattr(v, name))
