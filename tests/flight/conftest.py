"""Fixtures: a flight target (the simulated vehicle, or PX4 SITL when configured) and a
``MavsdkVehicle`` connected to it over real UDP.

``AEROBRIDGE_PX4_SITL_URL`` (e.g. ``udpin://0.0.0.0:14540``) adds a ``sitl`` run of every test
that takes ``target``; tests that need the simulator's truth or faults take ``sim_target``.
"""

from __future__ import annotations

import os
from collections.abc import AsyncIterator, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from aerobridge.config.flight import FlightConfig
from aerobridge.flight.mavsdk_vehicle import MavsdkVehicle
from aerobridge.log import configure_logging, read_flight_log
from aerobridge.sim.vehicle import DEFAULT_HOME, SimVehicle, SimVehicleParams
from tests.flight.flight_udp_tap import UdpTap, free_udp_port

SITL_URL_ENV = "AEROBRIDGE_PX4_SITL_URL"
TAKEOFF_ALT_M = 2.0

# PX4 parameter overrides that keep simulated flights short: RTL returns at the current
# altitude instead of climbing to 30 m.
FAST_PX4_PARAMS = {"RTL_RETURN_ALT": 2.0, "RTL_DESCEND_ALT": 2.0}


@dataclass
class Target:
    kind: str  # "sim" or "sitl"
    url: str
    sim: SimVehicle | None = None
    tap: UdpTap | None = None

    def require_sim(self) -> SimVehicle:
        if self.sim is None:
            pytest.skip("needs the simulator's truth or fault injection")
        return self.sim


async def start_sim(instance: int = 0, seed: int = 0) -> Target:
    mavsdk_port = free_udp_port()
    tap = UdpTap(sim_port=0, mavsdk_port=mavsdk_port)
    tap_port = await tap.open()
    sim = SimVehicle(
        instance=instance,
        home=DEFAULT_HOME,
        listen_port=0,
        target=("127.0.0.1", tap_port),
        params=SimVehicleParams(px4_params=FAST_PX4_PARAMS),
        seed=seed,
    )
    await sim.start()
    tap.sim_port = sim.listen_port
    return Target("sim", f"udpin://0.0.0.0:{mavsdk_port}", sim, tap)


async def stop_target(target: Target) -> None:
    if target.sim is not None:
        await target.sim.stop()
    if target.tap is not None:
        target.tap.close()


@pytest.fixture
def flight_log(tmp_path: Path) -> Iterator[Path]:
    """Route structlog to a JSON-lines flight log for this test (before vehicles are built)."""
    path = tmp_path / "flight.jsonl"
    writer = configure_logging("warning", flight_log=path)
    yield path
    if writer is not None:
        writer.close()


def events(path: Path, prefix: str = "flight.", vehicle: str | None = None) -> list[str]:
    return [
        e["event"]
        for e in read_flight_log(path)
        if str(e.get("event", "")).startswith(prefix)
        and (vehicle is None or e.get("vehicle") == vehicle)
    ]


def flight_cfg(**overrides: Any) -> FlightConfig:
    return FlightConfig(command_timeout_s=5.0, **overrides)


@pytest.fixture(params=["sim", pytest.param("sitl", marks=pytest.mark.sitl)])
async def target(request: pytest.FixtureRequest) -> AsyncIterator[Target]:
    if request.param == "sitl":
        url = os.environ.get(SITL_URL_ENV)
        if not url:
            pytest.skip(f"set {SITL_URL_ENV} to run against PX4 SITL")
        yield Target("sitl", url)
        return
    t = await start_sim()
    try:
        yield t
    finally:
        await stop_target(t)


@pytest.fixture
async def sim_target() -> AsyncIterator[Target]:
    t = await start_sim()
    try:
        yield t
    finally:
        await stop_target(t)


@pytest.fixture
async def vehicle(target: Target, flight_log: Path) -> AsyncIterator[MavsdkVehicle]:
    v = MavsdkVehicle(flight_cfg(), name="v0")
    await v.connect(target.url, 15.0)
    try:
        yield v
    finally:
        if target.kind == "sitl":
            await land_for_next_test(v)
        await v.close()


@pytest.fixture
async def flying(vehicle: MavsdkVehicle) -> MavsdkVehicle:
    await vehicle.wait_until_ready(30.0)
    await vehicle.arm()
    await vehicle.takeoff(TAKEOFF_ALT_M, 30.0)
    return vehicle


async def land_for_next_test(v: MavsdkVehicle) -> None:
    # One SITL instance serves every test in turn: leave it landed and disarmed.
    in_air = v.in_air()
    if v.is_connected() and in_air is not None and in_air.value:
        await v.land()
        await v.wait_landed(120.0)
