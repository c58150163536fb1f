"""The simulated board's behaviour in pure board time (no I/O): timings, interlocks, faults."""

from __future__ import annotations

import pytest

from aerobridge.hw.protocol import (
    DispensedEvent,
    DispenseRequest,
    FaultCode,
    FaultEvent,
    Frame,
    Limits,
    MotionRequest,
    MsgType,
    Result,
    Role,
    SlideEvent,
    SlidePosition,
    split_response,
)
from aerobridge.sim.payload_model import FaultPlan, PayloadBoardModel

DT = 0.01
HEARTBEAT_S = 0.2


class Bench:
    """Two boards joined like link_boards does, stepped on one simulated timeline."""

    def __init__(self, ebs_faults: tuple[str, ...] = (), slide_down_s: float = 1.0) -> None:
        self.t = 0.0
        self.ebs = PayloadBoardModel(Role.EBS, seed=3, faults=FaultPlan.parse(ebs_faults))
        self.rx = PayloadBoardModel(Role.RECEIVER, seed=4)
        self.ebs.on_dispensed = lambda _slot, now: self.rx.incoming_battery(now + slide_down_s)
        self.events: list[tuple[float, str, Frame]] = []
        self._seq = 0
        # A live host heartbeats (the driver every 0.2 s); False: the host hung.
        self.host_alive = True
        self._next_heartbeat_s = HEARTBEAT_S

    def send(self, board: PayloadBoardModel, kind: MsgType, payload: bytes = b"") -> Result:
        self._seq += 1
        out = board.handle(Frame(kind, self._seq & 0xFF, payload), self.t)
        assert out, "board did not answer"
        self._log(board, out[1:])
        return split_response(out[0])[0]

    def run_until(self, cond: object, limit_s: float = 10.0) -> float:
        assert callable(cond)
        end = self.t + limit_s
        while not cond():
            assert self.t < end, "condition not met in time"
            self.t += DT
            beat = self.host_alive and self.t >= self._next_heartbeat_s
            if beat:
                self._next_heartbeat_s += HEARTBEAT_S
            for board in (self.ebs, self.rx):
                if beat:
                    self._seq += 1
                    board.handle(Frame(MsgType.HEARTBEAT, self._seq & 0xFF), self.t)
                self._log(board, board.advance(self.t))
        return self.t

    def _log(self, board: PayloadBoardModel, frames: list[Frame]) -> None:
        name = "ebs" if board is self.ebs else "rx"
        self.events += [(self.t, name, f) for f in frames]

    def kinds(self, name: str) -> list[MsgType]:
        return [MsgType(f.msg_type) for _, n, f in self.events if n == name]


def open_req() -> bytes:
    return MotionRequest(3000).pack()


def test_full_handoff_cycle_takes_about_five_seconds_of_board_time() -> None:
    b = Bench()
    assert b.send(b.ebs, MsgType.OPEN_SLIDE, open_req()) is Result.OK
    assert b.send(b.rx, MsgType.OPEN_SLIDE, open_req()) is Result.OK
    t_open = b.run_until(lambda: b.ebs.slide_open and b.rx.slide_open)
    assert 1.3 <= t_open <= 1.7  # slide travel ~1.5 s
    assert b.send(b.ebs, MsgType.DISPENSE, DispenseRequest(0, 3000).pack()) is Result.OK
    b.run_until(lambda: b.rx.ir_mask & 1)
    t_arrived = b.t
    assert b.ebs.ir_mask == 0b110  # slot 0 emptied, debounced
    b.send(b.ebs, MsgType.CLOSE_SLIDE, open_req())
    b.send(b.rx, MsgType.CLOSE_SLIDE, open_req())
    t_closed = b.run_until(
        lambda: b.ebs.position is SlidePosition.CLOSED and b.rx.position is SlidePosition.CLOSED
    )
    assert 1.3 <= t_arrived - t_open <= 1.7  # dispense and slide-down ~1.5 s
    assert 4.0 <= t_closed <= 5.5  # the paper: about 5 s open-handoff-close
    assert MsgType.EV_DISPENSED in b.kinds("ebs")
    assert b.rx.batteries_lost == 0


def test_dispense_refused_on_closed_slide_and_empty_slot_and_receiver() -> None:
    b = Bench()
    assert b.send(b.ebs, MsgType.DISPENSE, DispenseRequest(0, 3000).pack()) is (
        Result.SLIDE_NOT_OPEN
    )
    assert b.ebs.phys_mask == 0b111  # nothing moved
    b.send(b.ebs, MsgType.OPEN_SLIDE, open_req())
    b.run_until(lambda: b.ebs.slide_open)
    assert b.send(b.ebs, MsgType.DISPENSE, DispenseRequest(5, 3000).pack()) is Result.BAD_SLOT
    b.ebs.phys_mask = 0b110
    b.run_until(lambda: b.ebs.ir_mask == 0b110)
    assert b.send(b.ebs, MsgType.DISPENSE, DispenseRequest(0, 3000).pack()) is Result.SLOT_EMPTY
    assert b.send(b.rx, MsgType.DISPENSE, DispenseRequest(0, 3000).pack()) is Result.UNSUPPORTED


def test_resent_dispense_with_same_seq_is_not_executed_twice() -> None:
    b = Bench()
    b.send(b.ebs, MsgType.OPEN_SLIDE, open_req())
    b.run_until(lambda: b.ebs.slide_open)
    req = Frame(MsgType.DISPENSE, 200, DispenseRequest(1, 3000).pack())
    first = b.ebs.handle(req, b.t)
    b.run_until(lambda: not b.ebs.phys_mask & 0b010)
    again = b.ebs.handle(req, b.t)  # the ack was lost: the host resends
    assert again == first[:1]
    b.run_until(lambda: MsgType.EV_DISPENSED in b.kinds("ebs"))
    b.t += 2.0
    b.ebs.advance(b.t)
    assert b.ebs.phys_mask == 0b101  # exactly one battery left


def test_battery_is_lost_when_receiver_slide_is_closed() -> None:
    b = Bench()
    b.send(b.ebs, MsgType.OPEN_SLIDE, open_req())
    b.run_until(lambda: b.ebs.slide_open)
    b.send(b.ebs, MsgType.DISPENSE, DispenseRequest(2, 3000).pack())
    b.run_until(lambda: b.rx.batteries_lost == 1, limit_s=3.0)
    assert b.rx.ir_mask == 0


def test_slide_jam_reports_stall_then_close_works() -> None:
    b = Bench(ebs_faults=("slide_jam",))
    b.send(b.ebs, MsgType.OPEN_SLIDE, open_req())
    t_stall = b.run_until(lambda: b.ebs.position is SlidePosition.STALLED)
    assert t_stall < 1.5  # reported before the travel would have ended
    faults = [
        FaultEvent.unpack(f.payload) for _, _, f in b.events if f.msg_type == MsgType.EV_FAULT
    ]
    assert faults == [FaultEvent(FaultCode.SLIDE_STALL)]
    assert b.send(b.ebs, MsgType.CLOSE_SLIDE, open_req()) is Result.OK
    b.run_until(lambda: b.ebs.position is SlidePosition.CLOSED)
    assert b.ebs.fault is FaultCode.NONE


def test_ir_stuck_makes_dispense_a_timeout_fault() -> None:
    b = Bench(ebs_faults=("ir_stuck",))
    b.send(b.ebs, MsgType.OPEN_SLIDE, open_req())
    b.run_until(lambda: b.ebs.slide_open)
    b.send(b.ebs, MsgType.DISPENSE, DispenseRequest(0, 1000).pack())
    b.run_until(lambda: b.ebs.fault is FaultCode.DISPENSE_TIMEOUT, limit_s=1.5)
    fault = [f for _, _, f in b.events if f.msg_type == MsgType.EV_FAULT][-1]
    assert FaultEvent.unpack(fault.payload) == FaultEvent(FaultCode.DISPENSE_TIMEOUT, 0)
    assert not any(f.msg_type == MsgType.EV_DISPENSED for _, _, f in b.events)


def test_a_battery_stuck_in_its_slot_never_leaves_and_times_out() -> None:
    """Unlike ``ir_stuck`` (a sensor that lies), the battery itself stays: the world gets no
    battery and the slot still holds one."""
    b = Bench(ebs_faults=("battery_stuck",))
    left: list[int] = []
    b.ebs.on_dispensed = lambda slot, _now: left.append(slot)
    full = b.ebs.phys_mask
    b.send(b.ebs, MsgType.OPEN_SLIDE, open_req())
    b.run_until(lambda: b.ebs.slide_open)
    b.send(b.ebs, MsgType.DISPENSE, DispenseRequest(0, 1000).pack())
    b.run_until(lambda: b.ebs.fault is FaultCode.DISPENSE_TIMEOUT, limit_s=1.5)
    assert left == []
    assert b.ebs.phys_mask == full and b.ebs.ir_mask & 1
    assert not any(f.msg_type == MsgType.EV_DISPENSED for _, _, f in b.events)


def test_board_reset_goes_silent_then_boots_and_homes_closed() -> None:
    b = Bench(ebs_faults=("board_reset",))
    b.send(b.ebs, MsgType.OPEN_SLIDE, open_req())
    old_boot = b.ebs.boot_id
    b.run_until(lambda: b.ebs.offline)
    assert b.ebs.handle(Frame(MsgType.STATUS, 99), b.t) == []  # rebooting: no answer
    b.run_until(lambda: not b.ebs.offline)
    assert b.ebs.boot_id != old_boot
    assert MsgType.EV_BOOT in b.kinds("ebs")
    b.run_until(lambda: b.ebs.position is SlidePosition.CLOSED)


def test_host_silence_failsafe_closes_the_slide() -> None:
    b = Bench()
    b.send(b.ebs, MsgType.SET_LIMITS, Limits(4000, 3000, 500).pack())
    b.send(b.ebs, MsgType.OPEN_SLIDE, open_req())
    b.host_alive = False
    b.run_until(lambda: b.ebs.fault is FaultCode.HOST_SILENT)
    b.run_until(lambda: b.ebs.position is SlidePosition.CLOSED)
    slides = [
        SlideEvent.unpack(f.payload).position
        for _, n, f in b.events
        if n == "ebs" and f.msg_type == MsgType.EV_SLIDE
    ]
    assert slides[-2:] == [SlidePosition.CLOSING, SlidePosition.CLOSED]


def test_open_when_already_open_reports_open_again() -> None:
    b = Bench()
    b.send(b.ebs, MsgType.OPEN_SLIDE, open_req())
    b.run_until(lambda: b.ebs.slide_open)
    out = b.ebs.handle(Frame(MsgType.OPEN_SLIDE, 250, open_req()), b.t)
    assert SlideEvent.unpack(out[1].payload).position is SlidePosition.OPEN
    assert DispensedEvent.unpack(b"\x02").slot == 2


# --- issue 13: no battery leaves once the slide moves; failsafe on from boot ------------------


def fault_events(b: Bench, since: int = 0) -> list[FaultEvent]:
    return [
        FaultEvent.unpack(f.payload)
        for _, n, f in b.events[since:]
        if n == "ebs" and f.msg_type == MsgType.EV_FAULT
    ]


def watch_releases(b: Bench) -> list[SlidePosition]:
    """The EBS slide position at every moment a battery physically leaves the magazine."""
    seen: list[SlidePosition] = []
    hook = b.ebs.on_dispensed

    def on_dispensed(slot: int, now: float) -> None:
        seen.append(b.ebs.position)
        if hook is not None:
            hook(slot, now)

    b.ebs.on_dispensed = on_dispensed
    return seen


def open_ebs(b: Bench) -> None:
    assert b.send(b.ebs, MsgType.OPEN_SLIDE, open_req()) is Result.OK
    b.run_until(lambda: b.ebs.slide_open)


def test_close_20_ms_after_dispense_ends_it_and_the_battery_stays() -> None:
    b = Bench()
    releases = watch_releases(b)
    open_ebs(b)
    assert b.send(b.ebs, MsgType.DISPENSE, DispenseRequest(0, 3000).pack()) is Result.OK
    start = b.t
    b.run_until(lambda: b.t >= start + 0.02)
    mark = len(b.events)
    assert b.send(b.ebs, MsgType.CLOSE_SLIDE, open_req()) is Result.OK
    assert b.ebs.dispensing is None  # ended with the close, not later
    assert fault_events(b, mark) == [FaultEvent(FaultCode.DISPENSE_ABORTED, 0)]
    b.run_until(lambda: b.ebs.position is SlidePosition.CLOSED)
    b.run_until(lambda: b.t >= start + 3.0)  # well past the servo stroke and the deadline
    assert MsgType.EV_DISPENSED not in b.kinds("ebs")
    assert b.ebs.phys_mask == 0b111 and b.ebs.ir_mask == 0b111
    assert releases == [] and b.rx.batteries_lost == 0


def close_during_dispense_after(delay_s: float) -> tuple[Bench, list[SlidePosition]]:
    b = Bench()
    releases = watch_releases(b)
    open_ebs(b)
    b.send(b.ebs, MsgType.DISPENSE, DispenseRequest(1, 3000).pack())
    start = b.t
    b.run_until(lambda: b.t >= start + delay_s)
    b.send(b.ebs, MsgType.CLOSE_SLIDE, open_req())
    b.run_until(lambda: b.ebs.position is SlidePosition.CLOSED)
    return b, releases


def test_battery_only_ever_leaves_onto_a_fully_open_slide() -> None:
    # Close at every moment of a dispense, 10 ms apart: a battery either left while the slide was
    # still OPEN (before the close) or it stays; never while CLOSING.
    outcomes = set()
    for delay_ms in range(0, 500, 10):
        b, releases = close_during_dispense_after(delay_ms / 1000.0)
        assert all(p is SlidePosition.OPEN for p in releases), (delay_ms, releases)
        dispensed = MsgType.EV_DISPENSED in b.kinds("ebs")
        aborted = FaultEvent(FaultCode.DISPENSE_ABORTED, 1) in fault_events(b)
        assert dispensed != aborted, delay_ms  # exactly one ending
        assert bool(b.ebs.phys_mask & 0b010) == (releases == [])
        outcomes.add((dispensed, releases == []))
    # Both endings occur across the sweep (early closes keep the battery, late ones come after
    # it left): the sweep is not vacuous.
    assert (False, True) in outcomes and (True, False) in outcomes


def test_host_silence_fold_ends_a_running_dispense() -> None:
    b = Bench()
    releases = watch_releases(b)
    # 0.3 s: longer than the heartbeat period, shorter than the 0.4 s servo stroke.
    b.send(b.ebs, MsgType.SET_LIMITS, Limits(4000, 3000, 300).pack())
    open_ebs(b)
    mark = len(b.events)
    b.send(b.ebs, MsgType.DISPENSE, DispenseRequest(2, 3000).pack())
    b.host_alive = False  # the host hangs right after the DISPENSE
    b.run_until(lambda: b.ebs.position is SlidePosition.CLOSED)
    assert fault_events(b, mark) == [
        FaultEvent(FaultCode.DISPENSE_ABORTED, 2),
        FaultEvent(FaultCode.HOST_SILENT),
    ]
    assert releases == [] and b.ebs.phys_mask == 0b111
    assert MsgType.EV_DISPENSED not in b.kinds("ebs")


def test_abort_dispense_stops_the_pusher_and_leaves_the_slide_open() -> None:
    b = Bench()
    releases = watch_releases(b)
    open_ebs(b)
    b.send(b.ebs, MsgType.DISPENSE, DispenseRequest(0, 3000).pack())
    mark = len(b.events)
    assert b.send(b.ebs, MsgType.ABORT_DISPENSE) is Result.OK
    assert fault_events(b, mark) == [FaultEvent(FaultCode.DISPENSE_ABORTED, 0)]
    start = b.t
    b.run_until(lambda: b.t >= start + 1.0)
    assert releases == [] and b.ebs.phys_mask == 0b111 and b.ebs.slide_open
    mark = len(b.events)
    assert b.send(b.ebs, MsgType.ABORT_DISPENSE) is Result.OK  # nothing running: still OK
    assert fault_events(b, mark) == []
    assert b.send(b.rx, MsgType.ABORT_DISPENSE) is Result.UNSUPPORTED
    assert b.send(b.ebs, MsgType.DISPENSE, DispenseRequest(0, 3000).pack()) is Result.OK
    b.run_until(lambda: MsgType.EV_DISPENSED in b.kinds("ebs"))
    assert releases == [SlidePosition.OPEN]


def test_failsafe_is_on_from_boot_and_again_after_a_reset() -> None:
    b = Bench()
    open_ebs(b)
    b.host_alive = False  # no host ever sent SET_LIMITS
    t_silent = b.t
    b.run_until(lambda: b.ebs.fault is FaultCode.HOST_SILENT, limit_s=5.0)
    assert b.t - t_silent <= 2.0 + 2 * DT  # the default, 2 s
    b.run_until(lambda: b.ebs.position is SlidePosition.CLOSED)
    # A host turns it off; a reset brings the default back (the host must restore its own).
    b.host_alive = True
    b.send(b.ebs, MsgType.SET_LIMITS, Limits(4000, 3000, 0).pack())
    b.ebs.reset(b.t)
    b.run_until(lambda: not b.ebs.offline)
    assert b.ebs.limits.host_silence_ms == 2000
    open_ebs(b)
    b.host_alive = False
    b.run_until(lambda: b.ebs.fault is FaultCode.HOST_SILENT, limit_s=5.0)


@pytest.mark.parametrize("rate", ["1.5", "2", "nan", "inf", "-0.1", "lots", ""])
def test_byte_fault_rate_must_be_a_probability(rate: str) -> None:
    spec = f"corrupt_bytes:{rate}" if rate else "corrupt_bytes:"
    if rate == "":
        assert FaultPlan.parse([spec]).byte_rate == FaultPlan.byte_rate  # no value: default
        return
    with pytest.raises(ValueError, match="corrupt_bytes"):
        FaultPlan.parse([spec])


def test_byte_fault_rate_bounds_are_inclusive() -> None:
    assert FaultPlan.parse(["drop_bytes:0"]).byte_rate == 0.0
    assert FaultPlan.parse(["drop_bytes:1"]).byte_rate == 1.0
