"""A UDP relay between the simulated autopilot and MAVSDK that records what MAVSDK sends.

The sim sends to the tap's port; the tap forwards to MAVSDK's ``udpin`` port. MAVSDK answers the
address it heard from (the tap), and the tap forwards that to the sim while decoding it with
pymavlink, so tests can assert on the wire (setpoints, STATUSTEXT), not on our own bookkeeping.
"""

from __future__ import annotations

import asyncio
import socket
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Seen:
    t_s: float
    msg: Any


@dataclass
class UdpTap(asyncio.DatagramProtocol):
    sim_port: int
    mavsdk_port: int
    messages: list[Seen] = field(default_factory=list)
    _transport: asyncio.DatagramTransport | None = None
    _parser: Any = None
    _arrived: asyncio.Event = field(default_factory=asyncio.Event)

    async def open(self) -> int:
        """Bind on a free port and return it (give it to the sim as its target)."""
        loop = asyncio.get_running_loop()
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        transport, _ = await loop.create_datagram_endpoint(
            lambda: self, local_addr=("127.0.0.1", 0)
        )
        self._transport = transport
        return int(transport.get_extra_info("sockname")[1])

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        assert self._transport is not None
        if int(addr[1]) == self.mavsdk_port:
            self._transport.sendto(data, ("127.0.0.1", self.sim_port))
            now = asyncio.get_running_loop().time()
            for msg in self._parser.parse_buffer(data) or []:
                self.messages.append(Seen(now, msg))
            self._arrived.set()
            self._arrived = asyncio.Event()
        else:
            self._transport.sendto(data, ("127.0.0.1", self.mavsdk_port))

    def of_type(self, name: str, since_s: float = float("-inf")) -> list[Any]:
        return [s.msg for s in self.messages if s.msg.get_type() == name and s.t_s >= since_s]

    async def wait_for(self, name: str, timeout_s: float, since_s: float = float("-inf")) -> Any:
        """The first ``name`` message from MAVSDK at or after ``since_s`` (loop time)."""

        async def first() -> Any:
            while True:
                found = self.of_type(name, since_s)
                if found:
                    return found[0]
                await self._arrived.wait()

        return await asyncio.wait_for(first(), timeout_s)
