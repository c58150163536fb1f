#!/usr/bin/env python3
"""Setpoint cost of the flight layer: ``MavsdkVehicle.set_velocity_body`` against plain MAVSDK
``OffboardAsync.set_velocity_body`` (the baseline), measured in the same run.

Each runs against its own simulated PX4 (``aerobridge.sim.vehicle``) over real UDP, through a
relay that timestamps every SET_POSITION_TARGET_LOCAL_NED MAVSDK puts on the wire. Each setpoint
carries a unique forward speed, so a wire copy is matched to its call (MAVSDK's own 20 Hz
re-sends of the same value are ignored). Reported: the awaited call time and call-to-wire time.

    .venv/bin/python scripts/bench_flight.py --count 300 --rate-hz 50
"""

from __future__ import annotations

import argparse
import asyncio
import socket
import statistics
from collections.abc import Awaitable, Callable
from typing import Any

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityBodyYawspeed
from pymavlink.dialects.v20 import common as mavlink

from aerobridge.config.flight import FlightConfig
from aerobridge.flight.mavsdk_vehicle import MavsdkVehicle
from aerobridge.flight.types import VelocityBody
from aerobridge.log import configure_logging
from aerobridge.sim.vehicle import SimVehicle


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Relay(asyncio.DatagramProtocol):
    """sim <-> MAVSDK relay; records the first wire time of each setpoint's forward speed."""

    def __init__(self, mavsdk_port: int) -> None:
        self.mavsdk_port = mavsdk_port
        self.sim_port = 0
        self.first_seen: dict[int, float] = {}
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._transport: Any = None

    async def open(self) -> int:
        loop = asyncio.get_running_loop()
        self._transport, _ = await loop.create_datagram_endpoint(
            lambda: self, local_addr=("127.0.0.1", 0)
        )
        return int(self._transport.get_extra_info("sockname")[1])

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        now = asyncio.get_running_loop().time()
        if int(addr[1]) != self.mavsdk_port:
            self._transport.sendto(data, ("127.0.0.1", self.mavsdk_port))
            return
        self._transport.sendto(data, ("127.0.0.1", self.sim_port))
        for msg in self._parser.parse_buffer(data) or []:
            if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                self.first_seen.setdefault(round(msg.vx * 1000), now)

    def close(self) -> None:
        self._transport.close()


async def start_sim() -> tuple[SimVehicle, Relay, str]:
    mavsdk_port = _free_udp_port()
    relay = Relay(mavsdk_port)
    relay_port = await relay.open()
    sim = SimVehicle(instance=0, listen_port=0, target=("127.0.0.1", relay_port))
    await sim.start()
    relay.sim_port = sim.listen_port
    return sim, relay, f"udpin://0.0.0.0:{mavsdk_port}"


async def measure(
    send: Callable[[float], Awaitable[None]], relay: Relay, count: int, rate_hz: float
) -> tuple[list[float], list[float]]:
    loop = asyncio.get_running_loop()
    call_s, wire_s, started = [], [], {}
    for i in range(1, count + 1):
        t0 = loop.time()
        started[i] = t0
        await send(i / 1000.0)  # forward speed i mm/s identifies this setpoint on the wire
        call_s.append(loop.time() - t0)
        await asyncio.sleep(1.0 / rate_hz)  # pacing, as a control loop would
    await asyncio.sleep(0.2)
    for i, t0 in started.items():
        if i in relay.first_seen:
            wire_s.append(relay.first_seen[i] - t0)
    return call_s, wire_s


async def bench_baseline(count: int, rate_hz: float) -> tuple[list[float], list[float]]:
    sim, relay, url = await start_sim()
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
    try:
        await mavsdk.add_any_connection(url)
        system = await mavsdk.first_autopilot(timeout_s=15.0)
        assert system is not None, "no autopilot"
        offboard = OffboardAsync(system)

        async def send(forward_m_s: float) -> None:
            await offboard.set_velocity_body(VelocityBodyYawspeed(forward_m_s, 0.0, 0.0, 0.0))

        result = await measure(send, relay, count, rate_hz)
        offboard.destroy()
        return result
    finally:
        mavsdk.destroy()
        await sim.stop()
        relay.close()


async def bench_flight_layer(count: int, rate_hz: float) -> tuple[list[float], list[float]]:
    sim, relay, url = await start_sim()
    vehicle = MavsdkVehicle(FlightConfig(), name="bench")
    try:
        await vehicle.connect(url, 15.0)
        await vehicle.wait_until_ready(30.0)
        await vehicle.start_offboard(VelocityBody())

        async def send(forward_m_s: float) -> None:
            await vehicle.set_velocity_body(VelocityBody(forward_m_s=forward_m_s))

        return await measure(send, relay, count, rate_hz)
    finally:
        await vehicle.close()
        await sim.stop()
        relay.close()


def row(name: str, call_s: list[float], wire_s: list[float], count: int) -> str:
    def ms(xs: list[float], q: float) -> str:
        if not xs:
            return "-"
        xs = sorted(xs)
        return f"{1e3 * xs[min(len(xs) - 1, int(q * len(xs)))]:.3f}"

    return (
        f"{name:<34} {ms(call_s, 0.5):>9} {ms(call_s, 0.95):>9} "
        f"{ms(wire_s, 0.5):>9} {ms(wire_s, 0.95):>9} {len(wire_s):>5}/{count}"
    )


async def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=300)
    parser.add_argument("--rate-hz", type=float, default=50.0)
    args = parser.parse_args()
    configure_logging("error")
    base = await bench_baseline(args.count, args.rate_hz)
    ours = await bench_flight_layer(args.count, args.rate_hz)
    print(f"setpoints: {args.count} at {args.rate_hz:g} Hz, one simulated PX4 each, real UDP")
    print(f"{'':<34} {'call p50':>9} {'call p95':>9} {'wire p50':>9} {'wire p95':>9} {'seen':>9}")
    print(f"{'':<34} {'(ms)':>9} {'(ms)':>9} {'(ms)':>9} {'(ms)':>9}")
    print(row("baseline: OffboardAsync (MAVSDK)", *base, args.count))
    print(row("MavsdkVehicle.set_velocity_body", *ours, args.count))
    overhead = statistics.median(ours[0]) - statistics.median(base[0])
    print(f"median call overhead of the flight layer: {1e3 * overhead:+.3f} ms")


if __name__ == "__main__":
    asyncio.run(main())
