"""The missions' link adapter (``SessionLink``) over two real signed sessions on UDP: a receiver's
"not ready" reaches the EBS as a not-ready answer it may ask again after, not as an abort.
(More in test_link_mission_reasons.py.)"""

from __future__ import annotations

from aerobridge.clock import MonotonicClock
from aerobridge.geometry import GeoPoint
from aerobridge.missions.adapters import SessionLink
from aerobridge.missions.ports import (
    BatteryRequest,
    HandoffAbort,
    HandoffPrepare,
    HandoffReady,
)
from tests.link.link_harness import EBS_ID, RX_ID, next_inbound, session_pair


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
            await next_inbound(ebs, BatteryRequest)
            for attempt in range(2):
                await ebs.send(RX_ID, HandoffPrepare(7))
                got = await next_inbound(rx, HandoffPrepare)
                assert got.sender_id == EBS_ID
                await rx.send(EBS_ID, HandoffReady(7, False, "not holding steadily"))
                answer = await next_inbound(ebs, HandoffReady)
                assert isinstance(answer.message, HandoffReady) and not answer.message.ready
                assert not any(isinstance(i.message, HandoffAbort) for i in ebs.poll()), attempt
            await ebs.send(RX_ID, HandoffPrepare(7))
            await next_inbound(rx, HandoffPrepare)
            await rx.send(EBS_ID, HandoffReady(7, True))
            ready = await next_inbound(ebs, HandoffReady)
            assert isinstance(ready.message, HandoffReady) and ready.message.ready
        finally:
            await rx.close()
            await ebs.close()
