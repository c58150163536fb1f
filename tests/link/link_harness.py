"""Two signed link sessions (EBS system 1, receiver system 2) over a lossy network: real UDP
sockets through a seeded relay (``udp``), or the in-memory network (``memory``). The contract
tests run one body over both (``NETWORKS``)."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass

from aerobridge.clock import MonotonicClock
from aerobridge.config.link import LinkConfig
from aerobridge.link.lossy_relay import LossyRelay, free_udp_port
from aerobridge.link.memory import MemoryNetwork
from aerobridge.link.session import LinkSession, WallClock
from aerobridge.link.signing import SigningState
from aerobridge.link.transport import Transport, UdpTransport
from aerobridge.missions.adapters import SessionLink
from aerobridge.missions.ports import Inbound

KEY = bytes(range(32))
EBS_ID = 1
RX_ID = 2
NETWORKS = ("memory", "udp")


def fast_config(**overrides: object) -> LinkConfig:
    """Short timings so conversations finish in a second or two (generous for shared CPUs)."""
    base: dict[str, object] = {
        "fleet_system_ids": [EBS_ID, RX_ID],
        "peer_lost_s": 1.5,
        "ping_interval_s": 0.1,
        "ack_timeout_s": 0.05,
        "retry_max_interval_s": 0.2,
        "command_deadline_s": 3.0,
        "verify_timeout_s": 5.0,
        "handoff_timeout_s": 30.0,
        "open_lead_s": 0.3,
        "battery_timeout_s": 3.0,
        "status_rate_hz": 10.0,
    }
    base.update(overrides)
    return LinkConfig.model_validate(base)


@dataclass
class Pair:
    ebs: LinkSession
    rx: LinkSession
    cfg: LinkConfig
    kind: str
    relay: LossyRelay | None = None
    net: MemoryNetwork | None = None

    @property
    def udp(self) -> LossyRelay:
        """The UDP relay (``kind`` "udp" only)."""
        assert self.relay is not None, "not a UDP pair"
        return self.relay

    def blackout(self, on: bool) -> None:
        if self.relay is not None:
            self.relay.blackout = on
        if self.net is not None:
            self.net.blackout = on

    @property
    def dropped(self) -> int:
        return self.relay.dropped if self.relay is not None else self.net.dropped if self.net else 0

    def captured_from_rx(self) -> list[bytes]:
        """Every datagram the receiver sent (what an eavesdropper recorded)."""
        if self.relay is not None:
            return list(self.relay.seen)  # both directions; the EBS drops its own as echoes
        assert self.net is not None
        return [data for src, data in self.net.seen if src == "rx"]

    def inject_to_ebs(self, data: bytes) -> None:
        """An attacker re-sending ``data`` to the EBS."""
        if self.relay is not None:
            self.relay.inject(data, self.relay.a)
        else:
            assert self.net is not None
            self.net.inject(data, "ebs")


@asynccontextmanager
async def session_pair(
    seed: int,
    loss: float = 0.2,
    duplicate: float = 0.1,
    max_delay_s: float = 0.03,
    cfg: LinkConfig | None = None,
    rx_key: bytes = KEY,
    rx_wall: WallClock | None = None,
    kind: str = "udp",
) -> AsyncIterator[Pair]:
    cfg = cfg or fast_config()
    t_ebs: Transport
    t_rx: Transport
    relay: LossyRelay | None = None
    net: MemoryNetwork | None = None
    if kind == "udp":
        port_ebs, port_rx = free_udp_port(), free_udp_port()
        relay = LossyRelay(
            ("127.0.0.1", port_ebs), ("127.0.0.1", port_rx), seed, loss, duplicate, max_delay_s
        )
        relay_addr = await relay.start()
        t_ebs = UdpTransport(("127.0.0.1", port_ebs), relay_addr)
        t_rx = UdpTransport(("127.0.0.1", port_rx), relay_addr)
    elif kind == "memory":
        net = MemoryNetwork(MonotonicClock(), 0.002, loss, duplicate, max_delay_s, seed)
        t_ebs, t_rx = net.transport("ebs", peer="rx"), net.transport("rx", peer="ebs")
    else:
        raise ValueError(kind)
    ebs = LinkSession.from_config(cfg, EBS_ID, t_ebs, SigningState(KEY), seed=seed)
    rx = LinkSession.from_config(
        cfg, RX_ID, t_rx, SigningState(rx_key), wall=rx_wall, seed=seed + 1000
    )
    await ebs.start()
    await rx.start()
    try:
        yield Pair(ebs, rx, cfg, kind, relay, net)
    finally:
        await rx.close()
        await ebs.close()
        if relay is not None:
            relay.close()


async def next_inbound(link: SessionLink, kind: type, timeout_s: float = 5.0) -> Inbound:
    """The next message of ``kind`` the missions' link delivers (others are skipped)."""

    async def wait() -> Inbound:
        while True:
            for inbound in link.poll():
                if isinstance(inbound.message, kind):
                    return inbound
            await asyncio.sleep(0.01)

    return await asyncio.wait_for(wait(), timeout_s)
