"""The missions' link adapter (``SessionLink``) over two real signed sessions on UDP: reasons
travel as the link's typed enums, set where the mission decides them (never read back from the
text), and every field the other side decides on reaches it.

On the old adapter a low EBS battery reached the receiver as BUSY (the word "battery"), and
"receiver did not answer PREPARE", "no answer from the EBS" and "vehicle command timed out" all
became OTHER; wind and side were not sent, the receiver's battery and IR beam read back as 0 and
False, and a receiver could report the EBS's slide as its own.
"""

from __future__ import annotations

import asyncio
import copy
import pickle
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import numpy as np
import pytest

from aerobridge.clock import MonotonicClock
from aerobridge.config.mission import VerificationConfig
from aerobridge.flight.errors import CommandTimeout
from aerobridge.geometry import GeoPoint
from aerobridge.link import messages as wire
from aerobridge.link.messages import AbortReason, NotReadyReason, RejectReason
from aerobridge.missions.adapters import SessionLink
from aerobridge.missions.outcomes import Outcome, PhaseResult, result_from_error
from aerobridge.missions.ports import (
    BatteryRequest,
    HandoffAbort,
    HandoffCommit,
    HandoffReady,
    LinkMessage,
    Reason,
    ReceiverStatus,
    RequestVerdict,
    SlideState,
)
from aerobridge.missions.receiver import NO_ANSWER, not_ready_reason
from aerobridge.missions.verification import EbsCapacity, verify_request
from tests.link.link_harness import EBS_ID, RX_ID, Pair, next_inbound, session_pair

HERE = GeoPoint(47.397742, 8.545594, 488.0)


@asynccontextmanager
async def _links(seed: int) -> AsyncIterator[tuple[SessionLink, SessionLink, Pair]]:
    async with session_pair(seed=seed, loss=0.1, duplicate=0.05) as pair:
        clock = MonotonicClock()
        ebs = SessionLink(pair.ebs, clock, peer_lost_s=pair.cfg.peer_lost_s)
        rx = SessionLink(pair.rx, clock, peer_lost_s=pair.cfg.peer_lost_s, side="front")
        await ebs.start()
        await rx.start()
        try:
            yield ebs, rx, pair
        finally:
            await rx.close()
            await ebs.close()


async def _request(ebs: SessionLink, rx: SessionLink, rid: int = 41) -> None:
    """The receiver's request reaches the EBS (binds the request id on both adapters)."""
    await rx.send(EBS_ID, BatteryRequest(rid, HERE, 90.0, 20.0, 3.0))
    await next_inbound(ebs, BatteryRequest)


def _low_battery_refusal() -> str:
    """What the EBS's verification answers with 20 % left for a 1 km round trip."""
    far = np.array([1000.0, 0.0, 0.0])
    capacity = EbsCapacity(20.0, np.zeros(3), np.zeros(3), batteries_free=2)
    refusal = verify_request(RX_ID, True, [RX_ID], far, 0.0, capacity, VerificationConfig())
    assert refusal is not None and "battery" in refusal
    return refusal


async def test_a_low_ebs_battery_reaches_the_receiver_as_its_own_reason_not_busy() -> None:
    async with _links(61) as (ebs, rx, _):
        await _request(ebs, rx)
        await ebs.send(RX_ID, RequestVerdict(41, False, _low_battery_refusal()))
        verdict = (await next_inbound(rx, RequestVerdict)).message
        assert isinstance(verdict, RequestVerdict) and not verdict.accepted
        assert verdict.code is RejectReason.EBS_BATTERY_LOW


async def test_timeouts_of_different_causes_stay_distinct_on_the_wire() -> None:
    causes = {
        # ebs_handoff: the receiver never answered the EBS's PREPARE
        "prepare": PhaseResult(Outcome.TIMEOUT, "receiver did not answer PREPARE").reason,
        # receiver: the EBS never answered the request
        "no_answer": PhaseResult(Outcome.TIMEOUT, NO_ANSWER).reason,
        # either: the own autopilot did not complete a command
        "vehicle": result_from_error(CommandTimeout("goto: no ack")).reason,
    }
    got: dict[str, AbortReason] = {}
    async with _links(62) as (ebs, rx, _):
        await _request(ebs, rx)
        for name, reason in causes.items():
            await ebs.send(RX_ID, HandoffAbort(1, reason))
            abort = (await next_inbound(rx, HandoffAbort)).message
            assert isinstance(abort, HandoffAbort)
            got[name] = abort.code
    assert got == {
        "prepare": AbortReason.TIMEOUT,
        "no_answer": AbortReason.PEER_LOST,
        "vehicle": AbortReason.VEHICLE,
    }


async def test_a_not_ready_answer_carries_its_typed_reason() -> None:
    async with _links(63) as (ebs, rx, _):
        await _request(ebs, rx)
        why = not_ready_reason(steady=True, closed=True)  # the IR beam is blocked
        await rx.send(EBS_ID, HandoffReady(1, False, why))
        answer = (await next_inbound(ebs, HandoffReady)).message
        assert isinstance(answer, HandoffReady) and not answer.ready
        assert answer.not_ready is NotReadyReason.IR_BLOCKED


def test_a_reason_given_as_plain_text_is_other_never_a_guess() -> None:
    # "battery" in the text used to make it BUSY
    assert RequestVerdict(1, False, "EBS battery 20 % < 40 % needed").code is RejectReason.OTHER
    assert HandoffAbort(1, "link lost").code is AbortReason.OTHER
    assert HandoffReady(1, False, "IR blocked").not_ready is NotReadyReason.OTHER
    assert RequestVerdict(1, True).code is None and HandoffReady(1, True).not_ready.value == 0
    typed = Reason("wind 9.0 m/s > 4.0 m/s", RejectReason.WIND_TOO_STRONG)
    assert typed == "wind 9.0 m/s > 4.0 m/s" and f"{typed}" == typed  # still text for the logs


async def test_wind_side_battery_and_ir_reach_the_ebs() -> None:
    async with _links(64) as (ebs, rx, _):
        await rx.send(EBS_ID, BatteryRequest(42, HERE, 90.0, 20.0, 9.5, "left", 1.2, 2.5))
        req = (await next_inbound(ebs, BatteryRequest)).message
        assert isinstance(req, BatteryRequest)
        assert req.side == "left"  # float32 on the wire:
        assert (req.wind_m_s, req.h_acc_m, req.v_acc_m) == pytest.approx((9.5, 1.2, 2.5), 1e-6)
        status = ReceiverStatus(HERE, (0.1, 0.0, 0.0), 90.0, True, SlideState.OPEN, True, 18.0)
        await rx.send(EBS_ID, status)
        seen = await next_inbound(ebs, ReceiverStatus)
        got = seen.message
        assert isinstance(got, ReceiverStatus)
        assert got.ir_blocked and got.battery_percent == pytest.approx(18.0)


async def test_a_receiver_cannot_report_the_ebs_slide_as_its_own() -> None:
    async with _links(65) as (ebs, rx, pair):
        await _request(ebs, rx)
        claim = wire.SlideState(
            request_id=41, side=wire.SlideSide.EBS, position=wire.SlidePosition.OPEN
        )
        await pair.rx.command(claim, EBS_ID)
        status = ReceiverStatus(HERE, (0.0, 0.0, 0.0), 90.0, True, SlideState.CLOSED, False, 50.0)
        await rx.send(EBS_ID, status)
        got = (await next_inbound(ebs, ReceiverStatus)).message
        assert isinstance(got, ReceiverStatus) and got.slide is SlideState.CLOSED


async def test_messages_for_another_request_do_not_reach_the_mission() -> None:
    async with _links(66) as (ebs, rx, pair):
        await _request(ebs, rx)
        stray = wire.HandoffAbort(request_id=999, reason=AbortReason.OPERATOR)
        await pair.ebs.command(stray, RX_ID)
        await ebs.send(RX_ID, HandoffAbort(1, Reason("stop", AbortReason.OPERATOR)))  # barrier
        got: list[LinkMessage] = []
        abort = await next_inbound(rx, HandoffAbort)
        got.append(abort.message)
        await asyncio.sleep(0.2)
        got += [i.message for i in rx.poll() if isinstance(i.message, HandoffAbort)]
        assert [m.code for m in got if isinstance(m, HandoffAbort)] == [AbortReason.OPERATOR]


async def test_an_open_time_in_the_past_or_far_ahead_is_refused_not_open_now() -> None:
    """A ``HandoffCommit`` 30 s in the past used to become "open now"; 3000 s ahead, an open in
    50 minutes. Both are refused: the mission gets an abort and the EBS is told why."""
    async with _links(67) as (ebs, rx, pair):
        await _request(ebs, rx)
        for offset_s in (-30.0, 3000.0):
            at = pair.ebs.wall.unix_s() + offset_s
            await pair.ebs.command(wire.HandoffCommit(request_id=41, open_at_unix_s=at), RX_ID)
            got = (await next_inbound(rx, HandoffAbort)).message
            assert isinstance(got, HandoffAbort) and got.code is AbortReason.OPEN_TIME_INVALID
            told = (await next_inbound(ebs, HandoffAbort)).message
            assert isinstance(told, HandoffAbort) and told.code is AbortReason.OPEN_TIME_INVALID
            assert not any(isinstance(i.message, HandoffCommit) for i in rx.poll())
        await ebs.send(RX_ID, HandoffCommit(1, 1.0))  # a good one still goes through
        ok = (await next_inbound(rx, HandoffCommit)).message
        assert isinstance(ok, HandoffCommit) and 0.0 < ok.open_in_s <= 1.0


def test_a_reason_keeps_its_code_through_copies() -> None:
    reason = Reason("no charged battery left in the magazine", RejectReason.NO_BATTERY)
    for clone in (copy.copy(reason), copy.deepcopy(reason), pickle.loads(pickle.dumps(reason))):
        assert clone == reason and isinstance(clone, Reason)
        assert clone.code is RejectReason.NO_BATTERY
    result = copy.deepcopy(PhaseResult(Outcome.LOST, "marker lost before lock"))
    assert HandoffAbort(1, result.reason).code is AbortReason.VISION_LOST


async def test_a_restarted_ebs_reaches_the_receiver_only_once_it_resumes_the_request() -> None:
    """A restarted EBS has a fresh adapter that never heard the request: what it sends is bound
    to no request and the receiver drops it, unless it resumes the request its journal names."""
    async with _links(67) as (ebs, rx, pair):
        await _request(ebs, rx, rid=77)
        again = SessionLink(pair.ebs, MonotonicClock(), peer_lost_s=pair.cfg.peer_lost_s)
        await again.start()
        try:
            stop = Reason("application restarted in flight", AbortReason.VEHICLE)
            await again.send(RX_ID, HandoffAbort(1, stop))  # bound to no request: dropped
            again.resume(RX_ID, 77)
            await again.send(RX_ID, HandoffAbort(1, stop))
            abort = (await next_inbound(rx, HandoffAbort)).message
            assert isinstance(abort, HandoffAbort) and abort.code is AbortReason.VEHICLE
            await asyncio.sleep(0.2)
            later = [i.message for i in rx.poll() if isinstance(i.message, HandoffAbort)]
            assert later == []  # the unbound one never arrived
            assert rx.ignored["other_request"] >= 1
        finally:
            await again.close()
