"""The missions' link adapter (``SessionLink``) over two real signed sessions on UDP: a receiver's
"not ready" reaches the EBS as a not-ready answer it may ask again after, not as an abort.
(More in test_link_mission_reasons.py.)"""

from __future__ import annotations

import asyncio

from aerobridge.clock import MonotonicClock
from aerobridge.geometry import GeoPoint
from aerobridge.missions.adapters import SessionLink
from aerobridge.missions.ports import (
    BatteryRequest,
    HandoffAbort,
    HandoffPrepare,
    HandoffReady,
    Inbound,
)
from tests.link.link_harness import EBS_ID, RX_ID, session_pair


async def _next(link: SessionLink, kind: type, timeout_s: float = 5.0) -> Inbound:
    async def wait() -> Inbound:
        while True:
            for inbound in link.poll():
                if isinstance(inbound.message, kind):
                    return inbound
            await asyncio.sleep(0.01)

    return await asyncio.wait_for(wait(), timeout_s)


async def test_not_ready_is_an_answer_and_a_second_prepare_goes_through() -> None:
    async with session_pair(seed=5, loss=0.1, duplicate=0.05) as pair:
        clock = MonotonicClock()
        ebs = SessionLink(pair.ebs, clock, peer_lost_s=pair.cfg.peer_lost_s)
        rx = SessionLink(pair.rx, clock, peer_lost_s=pair.cfg.peer_lost_s)
        await ebs.start()
        await rx.start()
        try:
            # the request binds its id on both sides: nothing else counts before it
            await rx.send(EBS_ID, BatteryRequest(7, GeoPoint(47.4, 8.5, 488.0), 0.0, 20.0, 1.0))
            await _next(ebs, BatteryRequest)
            for attempt in range(2):
                await ebs.send(RX_ID, HandoffPrepare(7))
                got = await _next(rx, HandoffPrepare)
                assert got.sender_id == EBS_ID
                await rx.send(EBS_ID, HandoffReady(7, False, "not holding steadily"))
                answer = await _next(ebs, HandoffReady)
                assert isinstance(answer.message, HandoffReady) and not answer.message.ready
                assert not any(isinstance(i.message, HandoffAbort) for i in ebs.poll()), attempt
            await ebs.send(RX_ID, HandoffPrepare(7))
            await _next(rx, HandoffPrepare)
            await rx.send(EBS_ID, HandoffReady(7, True))
            ready = await _next(ebs, HandoffReady)
            assert isinstance(ready.message, HandoffReady) and ready.message.ready
        finally:
            await rx.close()
            await ebs.close()
