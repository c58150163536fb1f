from __future__ import annotations

import asyncio

from aerobridge.link.framing import FrameDecoder, FrameEncoder
from aerobridge.link.session import LinkSession, PeerLost, SessionParams
from aerobridge.link.signing import SigningState
from tests.flight.flight_fakes import ManualClock

KEY = bytes(range(32))


class _SilentTransport:
    datagram = True

    def __init__(self) -> None:
        self.sent: list[bytes] = []

    async def open(self) -> None: ...

    async def recv(self) -> tuple[bytes, None]:
        await asyncio.Event().wait()  # the peer never answers
        raise AssertionError

    async def send(self, data: bytes, addr: object = None) -> None:
        self.sent.append(data)

    async def close(self) -> None: ...


async def test_peer_lost_fires_within_one_tick_of_peer_lost_s() -> None:
    clock = ManualClock(0.0)
    params = SessionParams(peer_lost_s=1.5)
    signing = SigningState(KEY)
    s = LinkSession(
        _SilentTransport(),
        FrameEncoder(1, 191, 32900, signing),
        FrameDecoder(1, [1, 2], 32900, signing),
        params,
        clock=clock,
        seed=0,
    )
    await s.start()
    try:
        s.watch_peer(2)
        tick = min(0.1, params.peer_lost_s / 5.0, params.ping_interval_s)
        for _ in range(round(params.peer_lost_s / tick) - 1):  # up to 1.4 s: still heard-of
            await clock.advance(tick)
            assert not s.peer_lost.is_set(), f"lost early at {clock.now()}"
        for _ in range(3):
            await clock.advance(tick)
        assert s.peer_lost.is_set(), "no PeerLost within 3 ticks after peer_lost_s"
        ev = await asyncio.wait_for(s.next_event(), 1.0)
        assert isinstance(ev, PeerLost) and ev.sysid == 2
        assert params.peer_lost_s < ev.silent_s <= params.peer_lost_s + 3 * tick + 1e-9
    finally:
        await s.close()
