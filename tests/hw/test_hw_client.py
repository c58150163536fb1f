"""PayloadClient against the simulated board over socket:// and a pty: cycle, safety, faults.

Board and driver share a 10x clock, so every duration asserted here is board seconds.
"""

from __future__ import annotations

import asyncio

import pytest

from aerobridge.hw.client import PayloadClient
from aerobridge.hw.errors import (
    BatteryNotArrived,
    BoardReset,
    BoardSilent,
    DispenseFailed,
    SafetyInterlock,
    SlideJammed,
)
from aerobridge.hw.events import (
    BatteryDispensed,
    BoardBooted,
    BoardSilenced,
    EventStream,
    LinkLost,
    LinkRestored,
    PayloadEvent,
    SlideChanged,
)
from aerobridge.hw.protocol import Role, SlidePosition
from aerobridge.sim.payload_board import link_boards

from .conftest import BoardFactory, fast_cfg

pytestmark = pytest.mark.timeout(60)
WAIT_S = 20.0  # wall-clock cap on any single await; generous for a loaded 2-core machine


async def wait_for_event(
    stream: EventStream, kind: type, timeout_s: float = WAIT_S
) -> PayloadEvent:
    async def _next() -> PayloadEvent:
        async for ev in stream:
            if isinstance(ev, kind):
                return ev
        raise AssertionError("stream ended")

    return await asyncio.wait_for(_next(), timeout_s)


def slide_of(client: PayloadClient) -> SlidePosition:
    return client.slide  # a call, so the type checker does not keep an earlier narrowing


async def run_cycle(ebs: PayloadClient, rx: PayloadClient, slot: int = 0) -> None:
    await asyncio.gather(ebs.open_slide(), rx.open_slide())
    await ebs.dispense(slot)
    await rx.wait_battery_arrived(timeout_s=3.0)
    await asyncio.gather(ebs.close_slide(), rx.close_slide())


async def test_full_handoff_cycle_both_roles(make_pair: BoardFactory) -> None:
    ebs_board, ebs = await make_pair("ebs")
    rx_board, rx = await make_pair("receiver")
    link_boards(ebs_board, rx_board)
    assert ebs.info is not None and ebs.info.role is Role.EBS and ebs.info.slot_count == 3
    assert rx.info is not None and rx.info.role is Role.RECEIVER
    assert ebs.slots() == (True, True, True) and not rx.ir_battery_present
    events = ebs.events()
    t0 = ebs.clock.now()
    await asyncio.wait_for(run_cycle(ebs, rx), WAIT_S)
    cycle_s = ebs.clock.now() - t0
    assert 4.0 <= cycle_s <= 6.5, cycle_s  # the paper's ~5 s, plus protocol round trips
    assert ebs.slots() == (False, True, True)
    assert rx.ir_battery_present
    assert ebs.slide is SlidePosition.CLOSED and rx.slide is SlidePosition.CLOSED
    seen = events.drain()
    slides = [e.position for e in seen if isinstance(e, SlideChanged)]
    assert slides == [
        SlidePosition.OPENING,
        SlidePosition.OPEN,
        SlidePosition.CLOSING,
        SlidePosition.CLOSED,
    ]
    assert [e.slot for e in seen if isinstance(e, BatteryDispensed)] == [0]
    assert ebs.decoder.counters.errors == 0


async def test_dispense_refused_unless_open_and_loaded(make_pair: BoardFactory) -> None:
    board, ebs = await make_pair("ebs", loaded_slots=(1, 2))
    with pytest.raises(SafetyInterlock, match="not OPEN"):
        await ebs.dispense(1)
    assert board.model.phys_mask == 0b110  # the board was never asked to move a battery
    await ebs.open_slide()
    with pytest.raises(SafetyInterlock, match="no battery"):
        await ebs.dispense(0)
    with pytest.raises(SafetyInterlock, match="no slot"):
        await ebs.dispense(3)
    await ebs.dispense(2)
    assert board.model.phys_mask == 0b010
    await ebs.close_slide()
    _, rx = await make_pair("receiver")
    with pytest.raises(SafetyInterlock):
        await rx.dispense(0)


async def test_slide_jam_is_slide_jammed_within_deadline_then_closes(
    make_pair: BoardFactory,
) -> None:
    _, ebs = await make_pair("ebs", faults=("slide_jam",))
    t0 = ebs.clock.now()
    with pytest.raises(SlideJammed) as info:
        await asyncio.wait_for(ebs.open_slide(timeout_s=3.0), WAIT_S)
    assert ebs.clock.now() - t0 <= 3.0 + ebs.cfg.response_timeout_s
    assert info.value.position == "STALLED"
    assert ebs.slide is SlidePosition.STALLED  # reported
    await asyncio.wait_for(ebs.close_slide(), WAIT_S)  # closing is always allowed
    assert slide_of(ebs) is SlidePosition.CLOSED


async def test_ir_stuck_is_dispense_failed_within_deadline(make_pair: BoardFactory) -> None:
    board, ebs = await make_pair("ebs")
    await ebs.open_slide()
    board.inject("ir_stuck")
    t0 = ebs.clock.now()
    with pytest.raises(DispenseFailed):
        await asyncio.wait_for(ebs.dispense(0, timeout_s=1.0), WAIT_S)
    assert ebs.clock.now() - t0 <= 1.0 + 3 * ebs.cfg.response_timeout_s
    await ebs.close_slide()
    assert ebs.slide is SlidePosition.CLOSED


async def test_receiver_ir_stuck_is_battery_not_arrived(make_pair: BoardFactory) -> None:
    ebs_board, ebs = await make_pair("ebs")
    rx_board, rx = await make_pair("receiver", faults=("ir_stuck",))
    link_boards(ebs_board, rx_board)
    await asyncio.gather(ebs.open_slide(), rx.open_slide())
    await ebs.dispense(1)
    with pytest.raises(BatteryNotArrived):
        await rx.wait_battery_arrived(timeout_s=2.0)
    await asyncio.gather(ebs.close_slide(), rx.close_slide())


@pytest.mark.parametrize("fault", ["drop_bytes:0.01", "corrupt_bytes:0.01"])
async def test_cycle_survives_dropped_and_corrupted_bytes(
    make_pair: BoardFactory, fault: str
) -> None:
    ebs_board, ebs = await make_pair("ebs", faults=(fault,), seed=7)
    rx_board, rx = await make_pair("receiver", faults=(fault,), seed=8)
    link_boards(ebs_board, rx_board)
    for slot in (0, 1):  # two cycles: enough frames for the seeded faults to bite
        await asyncio.wait_for(run_cycle(ebs, rx, slot), WAIT_S)
        rx_board.model.phys_mask = 0  # the receiver swapped its battery in
        await asyncio.wait_for(rx.wait_until(lambda: not rx.ir_battery_present, 2.0), WAIT_S)
    assert ebs.slots() == (False, False, True)  # no double dispense despite resends
    mangled = sum(b.bytes_dropped + b.bytes_corrupted for b in (ebs_board, rx_board))
    assert mangled > 0


async def test_board_reset_is_board_reset_and_slide_reported_closed(
    make_pair: BoardFactory,
) -> None:
    _, ebs = await make_pair("ebs", faults=("board_reset",))
    events = ebs.events()
    with pytest.raises(BoardReset):
        await asyncio.wait_for(ebs.open_slide(), WAIT_S)
    booted = await wait_for_event(events, BoardBooted)
    assert isinstance(booted, BoardBooted)
    assert ebs.resets == 1
    # The firmware homes the slide after a reset; the driver sees it arrive closed.
    assert await ebs.wait_until(lambda: ebs.slide is SlidePosition.CLOSED, 3.0)
    await ebs.open_slide()  # and the board works again


async def test_no_answer_at_connect_is_board_silent(make_pair: BoardFactory) -> None:
    _, client = await make_pair("ebs", faults=("no_answer",), connect=False)
    with pytest.raises(BoardSilent):
        await asyncio.wait_for(client.connect(), WAIT_S)


async def test_board_going_silent_fails_the_operation_in_time(make_pair: BoardFactory) -> None:
    board, ebs = await make_pair("ebs")
    events = ebs.events()
    await ebs.open_slide()
    board.inject("no_answer")
    t0 = ebs.clock.now()
    with pytest.raises(BoardSilent):
        await asyncio.wait_for(ebs.close_slide(timeout_s=3.0), WAIT_S)
    # Noticed within the silence timeout (plus one heartbeat), not at the 3 s travel deadline.
    assert ebs.clock.now() - t0 <= ebs.cfg.silence_timeout_s + 3 * ebs.cfg.heartbeat_period_s
    assert isinstance(await wait_for_event(events, BoardSilenced), BoardSilenced)
    board.clear_fault("no_answer")
    await asyncio.wait_for(ebs.close_slide(), WAIT_S)
    assert ebs.slide is SlidePosition.CLOSED and not ebs.silent


async def test_unplug_reconnects_and_reports_the_gap(make_pair: BoardFactory, backend: str) -> None:
    if backend != "tcp":
        pytest.skip("a pty cannot be unplugged and replugged under the same path")
    board, ebs = await make_pair("ebs")
    events = ebs.events()
    board.unplug(duration_s=0.5)
    assert isinstance(await wait_for_event(events, LinkLost), LinkLost)
    restored = await wait_for_event(events, LinkRestored)
    assert isinstance(restored, LinkRestored) and restored.gap_s > 0.0
    status = await ebs.status()
    assert status.slide is SlidePosition.CLOSED


async def test_unplug_during_open_still_completes(make_pair: BoardFactory, backend: str) -> None:
    if backend != "tcp":
        pytest.skip("a pty cannot be unplugged and replugged under the same path")
    _, ebs = await make_pair("ebs", faults=("unplug",))
    events = ebs.events()
    await asyncio.wait_for(ebs.open_slide(timeout_s=3.0), WAIT_S)
    seen = events.drain()
    assert any(isinstance(e, LinkLost) for e in seen)
    assert any(isinstance(e, LinkRestored) for e in seen)
    assert ebs.slide is SlidePosition.OPEN


async def test_loop_url_nobody_answers_is_board_silent() -> None:
    # loop:// echoes our own requests back: valid frames, but no board behind them.
    client = PayloadClient(fast_cfg(retries=1), url="loop://")
    with pytest.raises(BoardSilent):
        await asyncio.wait_for(client.connect(), WAIT_S)
    assert client.decoder.counters.frames >= 1


async def test_board_failsafe_folds_the_slide_when_the_host_dies(make_pair: BoardFactory) -> None:
    board, ebs = await make_pair("ebs", cfg=fast_cfg(board_failsafe_s=1.0))
    await ebs.open_slide()
    # Heartbeats keep the failsafe quiet while the host lives...
    assert not await ebs.wait_until(lambda: ebs.slide is not SlidePosition.OPEN, 2.0)
    await ebs.close()
    # ...and once it is gone the board folds the slide in by itself.
    for _ in range(400):
        if board.model.position is SlidePosition.CLOSED:
            break
        await board.clock.sleep(0.05)
    assert board.model.position is SlidePosition.CLOSED
