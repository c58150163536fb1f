"""A UDP relay between the two companion computers' link sockets, for link faults in simulation.

Each app sends its link datagrams to its own relay port; the relay forwards them to the other
app with the scenario's packet loss and latency, or drops everything while the link is "lost".
The apps cannot tell it from a radio: they see real datagrams on real sockets.
"""

from __future__ import annotations

import asyncio
import random
from dataclasses import dataclass, field
from typing import cast

Address = tuple[str, int]


@dataclass
class RelayStats:
    forwarded: int = 0
    dropped: int = 0
    by_direction: dict[str, int] = field(default_factory=dict)


class _Side(asyncio.DatagramProtocol):
    def __init__(self, relay: LinkRelay, name: str) -> None:
        self.relay, self.name = relay, name
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: Address) -> None:
        self.relay._on_datagram(self.name, data, addr)


class LinkRelay:
    """Relay between app A at ``a_addr`` and app B at ``b_addr``: A sends to ``port_for_a``
    (and hears B from there), B sends to ``port_for_b``."""

    def __init__(self, a_addr: Address, b_addr: Address, seed: int = 0) -> None:
        self.addr = {"a": a_addr, "b": b_addr}
        self.packet_loss = 0.0
        self.latency_s = 0.0
        self.cut = False
        self.stats = RelayStats()
        self._rng = random.Random(seed)
        self._sides: dict[str, _Side] = {}

    async def start(self, host: str = "127.0.0.1") -> tuple[int, int]:
        loop = asyncio.get_running_loop()
        for name in ("a", "b"):
            transport, proto = await loop.create_datagram_endpoint(
                lambda n=name: _Side(self, n),  # type: ignore[misc]
                local_addr=(host, 0),
            )
            proto.transport = transport
            self._sides[name] = proto
        return self.port_for_a, self.port_for_b

    def _port(self, name: str) -> int:
        t = self._sides[name].transport
        assert t is not None
        return int(t.get_extra_info("sockname")[1])

    @property
    def port_for_a(self) -> int:
        """Where app A sends (its peer address)."""
        return self._port("a")

    @property
    def port_for_b(self) -> int:
        return self._port("b")

    def _on_datagram(self, side: str, data: bytes, _addr: Address) -> None:
        # From A (arrived on side a) to B, sent from side b so B's replies come back to side b.
        other = "b" if side == "a" else "a"
        direction = f"{side}->{other}"
        if self.cut or self._rng.random() < self.packet_loss:
            self.stats.dropped += 1
            return
        self.stats.forwarded += 1
        self.stats.by_direction[direction] = self.stats.by_direction.get(direction, 0) + 1
        out = self._sides[other].transport
        if out is None:
            return
        target = self.addr[other]
        if self.latency_s > 0:
            asyncio.get_running_loop().call_later(self.latency_s, out.sendto, data, target)
        else:
            out.sendto(data, target)

    def close(self) -> None:
        for side in self._sides.values():
            if side.transport is not None:
                side.transport.close()
        self._sides.clear()
