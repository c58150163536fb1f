"""The handoff conversation on both sides through a lossy loopback: completes or ends cleanly."""

from __future__ import annotations

import asyncio

import pytest

from aerobridge.clock import MonotonicClock
from aerobridge.link.conversation import (
    Aborted,
    Completed,
    EbsConversation,
    HandoffEnded,
    HandoffOutcome,
    LinkLost,
    ReceiverConversation,
    Rejected,
    StatusSample,
)
from aerobridge.link.messages import (
    AbortReason,
    BatteryRequest,
    LinkMessage,
    RejectReason,
    RequestAccept,
    RequestReject,
    SlidePosition,
)
from aerobridge.link.session import Incoming, SystemWallClock
from aerobridge.link.standins import StaticReceiverPorts, run_responder
from tests.link.link_harness import EBS_ID, RX_ID, Pair, session_pair

WAIT_S = 60.0


def _request(rid: int = 77, sysid: int = RX_ID) -> BatteryRequest:
    return BatteryRequest(
        request_id=rid,
        receiver_system_id=sysid,
        lat_deg=47.397742,
        lon_deg=8.545594,
        alt_amsl_m=498.0,
        h_acc_m=0.8,
        v_acc_m=1.2,
        heading_deg=90.0,
        battery_percent=14.0,
        battery_voltage_v=14.1,
    )


def _ports(ready: bool = True, battery_arrives: bool = True) -> StaticReceiverPorts:
    sample = StatusSample(lat_deg=47.397742, lon_deg=8.545594, alt_amsl_m=498.0)
    return StaticReceiverPorts(
        sample,
        MonotonicClock(),
        SystemWallClock(),
        battery_delay_s=0.05,
        ready=ready,
        battery_arrives=battery_arrives,
    )


async def _both(
    p: Pair, ports: StaticReceiverPorts, request: BatteryRequest | None = None
) -> tuple[HandoffOutcome, HandoffOutcome]:
    async with EbsConversation(p.ebs, p.cfg) as ebs:
        rx = ReceiverConversation(p.rx, p.cfg, ports, EBS_ID)
        ebs_outcomes, rx_outcome = await asyncio.wait_for(
            asyncio.gather(run_responder(ebs, MonotonicClock()), rx.run(request or _request())),
            WAIT_S,
        )
    return ebs_outcomes[0], rx_outcome


@pytest.mark.parametrize("seed", [11, 12, 13, 14])
async def test_handoff_completes_through_20_percent_loss(seed: int) -> None:
    async with session_pair(seed, loss=0.2, duplicate=0.1, max_delay_s=0.03) as p:
        ports = _ports()
        ebs_outcome, rx_outcome = await _both(p, ports)
        assert ebs_outcome == Completed(77)
        assert rx_outcome == Completed(77)
        assert ports.slide_log == ["open", "close"]  # opened exactly once, closed at the end
        assert p.relay.dropped > 0


async def test_status_stream_reaches_the_ebs() -> None:
    async with session_pair(21, loss=0.0, duplicate=0.0) as p, EbsConversation(p.ebs, p.cfg) as ebs:
        rx = ReceiverConversation(p.rx, p.cfg, _ports(), EBS_ID)
        rx_task = asyncio.create_task(rx.run(_request()))
        req = await asyncio.wait_for(ebs.next_request(), WAIT_S)
        assert req.src_sysid == RX_ID and req.request.request_id == 77
        assert req.request.lat_deg == pytest.approx(47.397742, abs=1e-7)
        handoff = await ebs.accept(req, eta_s=12.0)
        # the receiver now streams its status
        await asyncio.wait_for(handoff.status_received.wait(), WAIT_S)
        assert handoff.latest_status is not None
        assert handoff.latest_status.lat_deg == pytest.approx(47.397742, abs=1e-7)
        await handoff.abort(AbortReason.OPERATOR)
        outcome = await asyncio.wait_for(rx_task, WAIT_S)
        assert outcome == Aborted(77, AbortReason.OPERATOR, by_peer=True)


async def test_rejected_request() -> None:
    async with session_pair(22) as p, EbsConversation(p.ebs, p.cfg) as ebs:
        rx = ReceiverConversation(p.rx, p.cfg, _ports(), EBS_ID)
        rx_task = asyncio.create_task(rx.run(_request()))
        req = await asyncio.wait_for(ebs.next_request(), WAIT_S)
        assert await ebs.reject(req, RejectReason.NO_BATTERY) == Rejected(
            77, RejectReason.NO_BATTERY
        )
        assert await asyncio.wait_for(rx_task, WAIT_S) == Rejected(77, RejectReason.NO_BATTERY)


async def test_receiver_not_ready_aborts_both_sides_and_never_opens() -> None:
    async with session_pair(23) as p:
        ports = _ports(ready=False)
        ebs_outcome, rx_outcome = await _both(p, ports)
        assert rx_outcome == Aborted(77, AbortReason.POSITION, by_peer=False)
        assert ebs_outcome == Aborted(77, AbortReason.POSITION, by_peer=True)
        assert ports.slide_log == []


async def test_battery_not_seen_aborts_and_closes_the_slide() -> None:
    async with session_pair(24) as p:
        p.cfg.battery_timeout_s = 0.3
        ports = _ports(battery_arrives=False)
        ebs_outcome, rx_outcome = await _both(p, ports)
        assert rx_outcome == Aborted(77, AbortReason.BATTERY_NOT_RECEIVED, by_peer=False)
        assert ebs_outcome == Aborted(77, AbortReason.BATTERY_NOT_RECEIVED, by_peer=True)
        assert ports.slide_log == ["open", "close"]


class _SkewedWall:
    def __init__(self, offset_s: float) -> None:
        self.offset_s = offset_s

    def unix_s(self) -> float:
        return SystemWallClock().unix_s() + self.offset_s


async def test_clock_skew_refuses_to_open() -> None:
    async with session_pair(25, rx_wall=_SkewedWall(2.0)) as p:
        ports = _ports()
        ebs_outcome, rx_outcome = await _both(p, ports)
        assert rx_outcome == Aborted(77, AbortReason.CLOCK_SKEW, by_peer=False)
        assert isinstance(ebs_outcome, Aborted) and ebs_outcome.reason == AbortReason.CLOCK_SKEW
        assert ports.slide_log == []


async def test_link_loss_mid_handoff_ends_both_sides_and_closes_the_slide() -> None:
    async with session_pair(26, loss=0.0, duplicate=0.0) as p, EbsConversation(p.ebs, p.cfg) as ebs:
        ports = _ports()
        rx = ReceiverConversation(p.rx, p.cfg, ports, EBS_ID)
        rx_task = asyncio.create_task(rx.run(_request()))
        req = await asyncio.wait_for(ebs.next_request(), WAIT_S)
        handoff = await ebs.accept(req, eta_s=1.0)
        open_at = await handoff.commit_open()
        await asyncio.sleep(max(0.0, open_at - SystemWallClock().unix_s()))
        await handoff.report_slide(SlidePosition.OPEN)
        p.relay.blackout = True  # the radio dies with both slides open
        with pytest.raises(HandoffEnded) as ended:
            await handoff.wait_received(timeout_s=WAIT_S)
        assert isinstance(ended.value.outcome, LinkLost)
        rx_outcome = await asyncio.wait_for(rx_task, WAIT_S)
        assert isinstance(rx_outcome, LinkLost)
        assert ports.slide_log[-1] == "close"


async def test_second_request_while_busy_is_rejected_without_reaching_the_mission() -> None:
    async with session_pair(27, loss=0.0, duplicate=0.0) as p, EbsConversation(p.ebs, p.cfg) as ebs:
        await p.rx.command(_request(rid=1), EBS_ID)
        req = await asyncio.wait_for(ebs.next_request(), WAIT_S)
        handoff = await ebs.accept(req, eta_s=1.0)
        await p.rx.command(_request(rid=2), EBS_ID)
        replies: list[LinkMessage] = []
        while len(replies) < 2:
            event = await asyncio.wait_for(p.rx.next_event(), WAIT_S)
            if isinstance(event, Incoming):
                replies.append(event.message)
        assert replies[0] == RequestAccept(request_id=1, eta_s=1.0)
        assert replies[1] == RequestReject(request_id=2, reason=RejectReason.BUSY)
        assert ebs._requests.empty()
        await handoff.abort(AbortReason.OPERATOR)


async def test_request_claiming_another_system_is_rejected() -> None:
    async with session_pair(28, loss=0.0, duplicate=0.0) as p, EbsConversation(p.ebs, p.cfg):
        rx = ReceiverConversation(p.rx, p.cfg, _ports(), EBS_ID)
        outcome = await asyncio.wait_for(rx.run(_request(sysid=1)), WAIT_S)
        assert outcome == Rejected(77, RejectReason.OTHER)
