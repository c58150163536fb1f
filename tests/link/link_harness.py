"""Two signed link sessions (EBS system 1, receiver system 2) through a seeded lossy relay."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass

from aerobridge.config.link import LinkConfig
from aerobridge.link.session import LinkSession, WallClock
from aerobridge.link.signing import SigningState
from aerobridge.link.transport import UdpTransport
from tests.link.lossy_relay import LossyRelay, free_udp_port

KEY = bytes(range(32))
EBS_ID = 1
RX_ID = 2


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
    relay: LossyRelay
    cfg: LinkConfig


@asynccontextmanager
async def session_pair(
    seed: int,
    loss: float = 0.2,
    duplicate: float = 0.1,
    max_delay_s: float = 0.03,
    cfg: LinkConfig | None = None,
    rx_key: bytes = KEY,
    rx_wall: WallClock | None = None,
) -> AsyncIterator[Pair]:
    cfg = cfg or fast_config()
    port_ebs, port_rx = free_udp_port(), free_udp_port()
    relay = LossyRelay(
        ("127.0.0.1", port_ebs), ("127.0.0.1", port_rx), seed, loss, duplicate, max_delay_s
    )
    relay_addr = await relay.start()
    ebs = LinkSession.from_config(
        cfg,
        EBS_ID,
        UdpTransport(("127.0.0.1", port_ebs), relay_addr),
        SigningState(KEY),
        seed=seed,
    )
    rx = LinkSession.from_config(
        cfg,
        RX_ID,
        UdpTransport(("127.0.0.1", port_rx), relay_addr),
        SigningState(rx_key),
        wall=rx_wall,
        seed=seed + 1000,
    )
    await ebs.start()
    await rx.start()
    try:
        yield Pair(ebs, rx, relay, cfg)
    finally:
        await rx.close()
        await ebs.close()
        relay.close()
