"""The simulated board's behaviour in pure board time (no I/O): timings, interlocks, faults."""

from __future__ import annotations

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


class Bench:
    """Two boards joined like link_boards does, stepped on one simulated timeline."""

    def __init__(self, ebs_faults: tuple[str, ...] = (), slide_down_s: float = 1.0) -> None:
        self.t = 0.0
        self.ebs = PayloadBoardModel(Role.EBS, seed=3, faults=FaultPlan.parse(ebs_faults))
        self.rx = PayloadBoardModel(Role.RECEIVER, seed=4)
        self.ebs.on_dispensed = lambda _slot, now: self.rx.incoming_battery(now + slide_down_s)
        self.events: list[tuple[float, str, Frame]] = []
        self._seq = 0

    def send(self, board: PayloadBoardModel, kind: MsgType, payload: bytes = b"") -> Result:
        self._seq += 1
        out = board.handle(Frame(kind, self._seq, payload), self.t)
        assert out, "board did not answer"
        self._log(board, out[1:])
        return split_response(out[0])[0]

    def run_until(self, cond: object, limit_s: float = 10.0) -> float:
        assert callable(cond)
        end = self.t + limit_s
        while not cond():
            assert self.t < end, "condition not met in time"
            self.t += DT
            for board in (self.ebs, self.rx):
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
