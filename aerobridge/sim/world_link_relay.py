"""A UDP relay between the two companion computers' link sockets, for link faults in simulation.

Each app sends its link datagrams to its own relay port; the relay forwards them to the other
app with the scenario's packet loss and latency, or drops everything while the link is "lost".
The apps cannot tell it from a radio: they see real datagrams on real sockets.

It is also the adversary on that radio (``start_attack``): a flood into one app, sent from the
port that app hears its peer on (a spoofed source address: the worst case, the app cannot filter
it by address), of four kinds in turn: line garbage, the peer's genuine frames stripped of their
signature, with one signature byte flipped, and re-sent verbatim (a replay of a recent frame, or
of one of the conversation's first: the request itself, replayed after a restart).
What was injected is counted per kind (``RelayStats.injected``) so the suite can hold the app's
own reject counts against it.
"""

from __future__ import annotations

import asyncio
import random
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import cast

from pymavlink.dialects.v20 import common as mavlink2

Address = tuple[str, int]
# What each injected kind must be refused as by the app's link (``link.framing`` reasons).
ATTACK_REJECT_REASON = {
    "garbage": "malformed",
    "unsigned": "unsigned",
    "bad_signature": "bad_signature",
    "replay": "replay",
}
ATTACK_KINDS = tuple(ATTACK_REJECT_REASON)
_SIGNATURE_LEN = 13
_RECENT_FRAMES = 64  # genuine frames kept per direction, to replay or forge from
_FIRST_FRAMES = 8  # and the first ones (the request), which the recent ones soon push out


def unsigned_copy(frame: bytes) -> bytes | None:
    """The same TUNNEL message as a genuine signed frame, re-packed without a signature (what a
    sender without the key can send). None if ``frame`` is not a parsable MAVLink 2 frame."""
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    try:
        msgs = parser.parse_buffer(frame) or []
    except Exception:  # pymavlink raises its own and struct errors on odd bytes
        return None
    for m in msgs:
        if m.get_msgId() == mavlink2.MAVLINK_MSG_ID_TUNNEL:
            hdr = m.get_header()
            mav = mavlink2.MAVLink(None, srcSystem=hdr.srcSystem, srcComponent=hdr.srcComponent)
            out = mav.tunnel_encode(
                m.target_system,
                m.target_component,
                m.payload_type,
                m.payload_length,
                m.payload,
            )
            return bytes(out.pack(mav))
    return None


@dataclass
class RelayStats:
    forwarded: int = 0
    dropped: int = 0
    by_direction: dict[str, int] = field(default_factory=dict)
    # Attack datagrams sent, by the side of the app they were sent to ("a" / "b") and kind.
    injected: dict[str, Counter[str]] = field(default_factory=dict)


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
        # Genuine frames as forwarded, by the side they were sent to.
        self._recent: dict[str, deque[bytes]] = {
            "a": deque(maxlen=_RECENT_FRAMES),
            "b": deque(maxlen=_RECENT_FRAMES),
        }
        self._first: dict[str, list[bytes]] = {"a": [], "b": []}
        self._attacks: dict[str, asyncio.Task[None]] = {}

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
        self._recent[other].append(data)
        if len(self._first[other]) < _FIRST_FRAMES:
            self._first[other].append(data)
        out = self._sides[other].transport
        if out is None:
            return
        target = self.addr[other]
        if self.latency_s > 0:
            asyncio.get_running_loop().call_later(self.latency_s, out.sendto, data, target)
        else:
            out.sendto(data, target)

    def attack_datagram(self, side: str, kind: str) -> bytes | None:
        """One attack datagram of ``kind`` for the app on ``side``, forged from the genuine
        frames it was last sent (None while there is nothing to forge from)."""
        if kind == "garbage":
            return self._rng.randbytes(self._rng.randint(1, 280))
        recent = self._recent[side]
        if not recent:
            return None
        genuine = recent[self._rng.randrange(len(recent))]
        if kind == "replay":
            first = self._first[side]
            return first[self._rng.randrange(len(first))] if self._rng.random() < 0.5 else genuine
        if len(genuine) <= _SIGNATURE_LEN + 12:
            return None
        if kind == "bad_signature":
            return genuine[:-1] + bytes([genuine[-1] ^ 0x5A])
        if kind == "unsigned":
            return unsigned_copy(genuine)
        raise ValueError(f"unknown attack kind {kind!r}")

    def start_attack(self, side: str, rate_hz: float) -> None:
        """Flood the app on ``side`` ("a" or "b") at ``rate_hz``, the kinds in turn, until
        ``stop_attack``."""
        self.stop_attack(side)
        self.stats.injected.setdefault(side, Counter())
        self._attacks[side] = asyncio.get_running_loop().create_task(
            self._flood(side, rate_hz), name=f"link-attack-{side}"
        )

    def stop_attack(self, side: str | None = None) -> None:
        for name in [side] if side is not None else list(self._attacks):
            task = self._attacks.pop(name, None)
            if task is not None:
                task.cancel()

    async def _flood(self, side: str, rate_hz: float) -> None:
        period = 1.0 / rate_hz
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        i = 0
        while True:
            # Bursts that catch up with the schedule: a busy host still sends rate_hz on average.
            while next_t <= loop.time():
                kind = ATTACK_KINDS[i % len(ATTACK_KINDS)]
                i += 1
                next_t += period
                data = self.attack_datagram(side, kind)
                out = self._sides[side].transport if side in self._sides else None
                if data is not None and out is not None:
                    out.sendto(data, self.addr[side])
                    self.stats.injected[side][kind] += 1
            await asyncio.sleep(max(0.0, next_t - loop.time()))

    def close(self) -> None:
        self.stop_attack()
        for side in self._sides.values():
            if side.transport is not None:
                side.transport.close()
        self._sides.clear()
