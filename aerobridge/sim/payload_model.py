"""The simulated payload board's behaviour: a pure state machine driven by frames and time.

No I/O and no clock of its own: ``handle(frame, now_s)`` answers a request, ``advance(now_s)``
moves the slide, the servo and the IR debounce forward and returns the events that became due.
The server in ``payload_board`` feeds it bytes and time; tests drive it directly to time a whole
handoff cycle in board time.

Safety rule shared with the firmware (``start_motion``): any slide motion -- a CLOSE, the
host-silence fold, the homing after a reset -- and ABORT_DISPENSE first end a running dispense as
a DISPENSE_ABORTED fault with the pusher back at rest, so no battery leaves its slot once the
slide has started to move.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from aerobridge.hw.protocol import (
    BootEvent,
    BootReason,
    DispensedEvent,
    DispenseRequest,
    FaultCode,
    FaultEvent,
    Frame,
    FrameError,
    Identity,
    IrEvent,
    Limits,
    MotionRequest,
    MsgType,
    Result,
    Role,
    Sensors,
    SlideEvent,
    SlidePosition,
    Status,
    response,
)

FIRMWARE_VERSION = (1, 1, 0)
# Limits after every boot, as firmware/aerobridge_payload/config.h: the host-silence failsafe is
# on before any host speaks, so a board that reset in flight folds its slide even if the host
# never restores its own limits.
DEFAULT_LIMITS = Limits(slide_travel_ms=4000, dispense_ms=3000, host_silence_ms=2000)

FAULT_NAMES = frozenset(
    {
        "slide_jam",
        "ir_stuck",
        "battery_stuck",  # the servo pushes, the battery stays in its slot (wedged, swollen)
        "drop_bytes",
        "corrupt_bytes",
        "board_reset",
        "no_answer",
        "unplug",
    }
)


@dataclass(frozen=True)
class BoardTiming:
    """Mechanism timings (defaults: the paper's ~5 s open-handoff-close cycle)."""

    slide_travel_s: float = 1.5
    servo_push_s: float = 0.4  # servo stroke until the battery clears the slot's IR beam
    ir_debounce_s: float = 0.05
    stall_detect_s: float = 0.2  # motor current high and no end switch for this long
    reset_silence_s: float = 0.3  # bootloader time after a reset, board answers nothing
    jitter_frac: float = 0.05  # seeded spread of travel times


@dataclass(frozen=True)
class FaultPlan:
    """Faults armed on a board: by name, with a byte rate for the stream faults."""

    names: frozenset[str] = frozenset()
    byte_rate: float = 0.02

    @classmethod
    def parse(cls, specs: Iterable[str]) -> FaultPlan:
        """``["slide_jam", "corrupt_bytes:0.05"]`` -> a plan; unknown names raise ValueError."""
        names: set[str] = set()
        rate = cls.byte_rate
        for spec in specs:
            name, _, value = spec.partition(":")
            if name not in FAULT_NAMES:
                raise ValueError(f"unknown fault {name!r}; known: {', '.join(sorted(FAULT_NAMES))}")
            names.add(name)
            if value:
                rate = parse_rate(name, value)
        return cls(frozenset(names), rate)


def parse_rate(name: str, text: str) -> float:
    """A byte fault's rate: a probability per byte, so finite and within 0..1 (ValueError)."""
    try:
        rate = float(text)
    except ValueError:
        raise ValueError(f"fault {name}: rate {text!r} is not a number") from None
    if not math.isfinite(rate) or not 0.0 <= rate <= 1.0:
        raise ValueError(f"fault {name}: rate {text!r} must be from 0 to 1")
    return rate


DispenseHook = Callable[[int, float], None]
_EventBody = SlideEvent | IrEvent | FaultEvent | DispensedEvent | BootEvent


class PayloadBoardModel:
    """One payload board (EBS: slide, 3-slot magazine, servo; receiver: slide, arrival IR)."""

    # Firmware state, (re)initialised by _boot.
    boot_id: int
    position: SlidePosition
    ir_mask: int
    fault: FaultCode
    limits: Limits
    _boot_s: float
    _last_t: float
    _last_host_s: float
    _rebooting_until: float | None
    _reset_at_s: float | None
    _event_seq: int
    _last: dict[int, tuple[int, Frame]]
    _dispensing: tuple[int, float, float] | None
    _stall_since: float | None
    _jam_this_motion: bool
    _travel_s: float
    _direction: int
    _motion_deadline_s: float
    _ir_candidate: int
    _ir_candidate_since: float

    def __init__(
        self,
        role: Role,
        *,
        seed: int = 0,
        timing: BoardTiming | None = None,
        faults: FaultPlan | None = None,
        loaded_slots: Iterable[int] | None = None,
        now_s: float = 0.0,
    ) -> None:
        self.role = role
        self.timing = timing or BoardTiming()
        self.faults = faults or FaultPlan()
        self.slot_count = 3 if role is Role.EBS else 1
        self._rng = random.Random(seed)
        if loaded_slots is None:
            loaded_slots = range(self.slot_count) if role is Role.EBS else ()
        # Physical truth (what is really there) vs what the firmware believes (debounced IR).
        self.slide_x = 0.0  # 0 closed .. 1 open
        self.phys_mask = _mask(loaded_slots)
        self.on_dispensed: DispenseHook | None = None
        self.batteries_lost = 0
        self._armed = set(self.faults.names)
        self.ir_stuck = "ir_stuck" in self._armed
        self.no_answer = "no_answer" in self._armed
        self._incoming: list[float] = []
        self._boot(now_s, BootReason.POWER_ON, home=False)

    # --- state visible to the world ------------------------------------------------------

    @property
    def slide_open(self) -> bool:
        return self.position is SlidePosition.OPEN

    @property
    def dispensing(self) -> int | None:
        """The slot being dispensed (pusher out, battery not yet reported gone), or None."""
        return None if self._dispensing is None else self._dispensing[0]

    @property
    def offline(self) -> bool:
        """True while the board answers nothing (rebooting or the no_answer fault)."""
        return self.no_answer or self._rebooting_until is not None

    def inject(self, name: str, now_s: float) -> None:
        """Trigger a fault now (``slide_jam``/``board_reset`` arm for the next motion)."""
        if name not in FAULT_NAMES:
            raise ValueError(f"unknown fault {name!r}")
        if name == "ir_stuck":
            self.ir_stuck = True
        elif name == "no_answer":
            self.no_answer = True
        elif name == "board_reset" and self._direction != 0:
            self.reset(now_s)
        else:
            self._armed.add(name)

    def clear_fault(self, name: str) -> None:
        self._armed.discard(name)
        if name == "ir_stuck":
            self.ir_stuck = False
        if name == "no_answer":
            self.no_answer = False

    def armed(self, name: str) -> bool:
        return name in self._armed

    def incoming_battery(self, arrive_at_s: float) -> None:
        """Receiver: a battery reaches the end of the EBS slide at ``arrive_at_s``; it lands
        only if this board's slide is open then, else it falls (counted in batteries_lost)."""
        self._incoming.append(arrive_at_s)

    def reset(self, now_s: float) -> None:
        """Board reset (brownout): silent for a moment, then boots and homes the slide closed."""
        self._armed.discard("board_reset")
        self._direction = 0
        self._rebooting_until = now_s + self.timing.reset_silence_s

    # --- protocol ------------------------------------------------------------------------

    def handle(self, frame: Frame, now_s: float) -> list[Frame]:
        """Answer one request; returns the response (and any immediate events)."""
        if self.offline or not frame.msg_type < 0x40:
            return []
        self._last_host_s = now_s
        cached = self._last.get(frame.msg_type)
        if cached is not None and cached[0] == frame.seq:
            # A retry of the last request of this type: answer again, do not act twice.
            return [cached[1]]
        try:
            resp, events = self._execute(frame, now_s)
        except FrameError:
            resp, events = response(frame, Result.BAD_REQUEST), []
        if frame.msg_type == MsgType.IDENTIFY:
            self._last.clear()  # IDENTIFY opens a session: a new host may reuse old seqs
        else:
            self._last[frame.msg_type] = (frame.seq, resp)
        return [resp, *events]

    def _execute(self, frame: Frame, now_s: float) -> tuple[Frame, list[Frame]]:
        kind = frame.msg_type
        if kind == MsgType.IDENTIFY:
            major, minor, patch = FIRMWARE_VERSION
            ident = Identity(major, minor, patch, self.role, self.slot_count, self.boot_id)
            return response(frame, Result.OK, ident.pack()), []
        if kind in (MsgType.STATUS, MsgType.HEARTBEAT):
            return response(frame, Result.OK, self.status(now_s).pack()), []
        if kind == MsgType.READ_SENSORS:
            return response(frame, Result.OK, self.sensors().pack()), []
        if kind == MsgType.SET_LIMITS:
            limits = Limits.unpack(frame.payload)
            if min(limits.slide_travel_ms, limits.dispense_ms) == 0:
                return response(frame, Result.BAD_REQUEST), []
            self.limits = limits
            return response(frame, Result.OK), []
        if kind == MsgType.OPEN_SLIDE:
            return self._start_motion(frame, +1, MotionRequest.unpack(frame.payload), now_s)
        if kind == MsgType.CLOSE_SLIDE:
            return self._start_motion(frame, -1, MotionRequest.unpack(frame.payload), now_s)
        if kind == MsgType.DISPENSE:
            return self._dispense(frame, DispenseRequest.unpack(frame.payload), now_s)
        if kind == MsgType.ABORT_DISPENSE:
            if self.role is not Role.EBS:
                return response(frame, Result.UNSUPPORTED), []
            # OK whether or not a dispense was running: the host may resend it blindly.
            return response(frame, Result.OK), self._abort_dispense()
        return response(frame, Result.UNSUPPORTED), []

    def _start_motion(
        self, frame: Frame, direction: int, req: MotionRequest, now_s: float
    ) -> tuple[Frame, list[Frame]]:
        target = SlidePosition.OPEN if direction > 0 else SlidePosition.CLOSED
        if self.position is target and self._direction == 0:
            # Already there: say so again, so a waiting host completes without a timeout.
            return response(frame, Result.OK), [self._event(MsgType.EV_SLIDE, SlideEvent(target))]
        deadline_ms = req.deadline_ms or self.limits.slide_travel_ms
        events = self._begin_motion(direction, min(deadline_ms, self.limits.slide_travel_ms), now_s)
        self.fault = FaultCode.NONE
        self._jam_this_motion = direction > 0 and "slide_jam" in self._armed
        if self._jam_this_motion:
            self._armed.discard("slide_jam")
        if "board_reset" in self._armed:
            self._reset_at_s = now_s + self._travel_s / 2.0
        return response(frame, Result.OK), events

    def _begin_motion(self, direction: int, limit_ms: int, now_s: float) -> list[Frame]:
        """Start the motor; a running dispense ends first (the firmware's ``start_motion``)."""
        events = self._abort_dispense()
        self._direction = direction
        self._motion_deadline_s = now_s + limit_ms / 1000.0
        self._stall_since = None
        self._jam_this_motion = False
        self.position = SlidePosition.OPENING if direction > 0 else SlidePosition.CLOSING
        events.append(self._event(MsgType.EV_SLIDE, SlideEvent(self.position)))
        return events

    def _abort_dispense(self) -> list[Frame]:
        """Pusher back to rest before the battery left: it stays in its slot."""
        if self._dispensing is None:
            return []
        slot = self._dispensing[0]
        self._dispensing = None
        self.fault = FaultCode.DISPENSE_ABORTED
        return [self._event(MsgType.EV_FAULT, FaultEvent(FaultCode.DISPENSE_ABORTED, slot))]

    def _dispense(
        self, frame: Frame, req: DispenseRequest, now_s: float
    ) -> tuple[Frame, list[Frame]]:
        if self.role is not Role.EBS:
            return response(frame, Result.UNSUPPORTED), []
        if not 0 <= req.slot < self.slot_count:
            return response(frame, Result.BAD_SLOT), []
        if self.position is not SlidePosition.OPEN:
            return response(frame, Result.SLIDE_NOT_OPEN), []
        if not self.ir_mask & (1 << req.slot):
            return response(frame, Result.SLOT_EMPTY), []
        if self._dispensing is not None:
            return response(frame, Result.BUSY), []
        deadline_ms = req.deadline_ms or self.limits.dispense_ms
        self._dispensing = (req.slot, now_s + self.timing.servo_push_s, now_s + deadline_ms / 1e3)
        return response(frame, Result.OK), []

    # --- time ----------------------------------------------------------------------------

    def advance(self, now_s: float) -> list[Frame]:
        """Move the mechanism to ``now_s``; returns the events that happened (in order)."""
        events: list[Frame] = []
        if self._rebooting_until is not None:
            if now_s < self._rebooting_until:
                self._last_t = now_s
                return []
            self._boot(now_s, BootReason.BROWNOUT, home=True)
            events.append(
                self._event(MsgType.EV_BOOT, BootEvent(self.boot_id, BootReason.BROWNOUT))
            )
            events.append(self._event(MsgType.EV_SLIDE, SlideEvent(self.position)))
        if self._reset_at_s is not None and now_s >= self._reset_at_s:
            self._reset_at_s = None
            self.reset(now_s)
            return events
        dt = max(0.0, now_s - self._last_t)
        self._last_t = now_s
        events += self._advance_slide(now_s, dt)
        self._advance_dispense(now_s, events)
        self._advance_incoming(now_s)
        self._advance_ir(now_s, events)
        self._check_host_silence(now_s, events)
        return [] if self.no_answer else events

    def _advance_slide(self, now_s: float, dt: float) -> list[Frame]:
        if self._direction == 0:
            return []
        if self._jam_this_motion and self.slide_x >= 0.5:
            # Jammed: the motor pulls stall current, the end switch never closes.
            self._stall_since = self._stall_since if self._stall_since is not None else now_s
            if now_s - self._stall_since >= self.timing.stall_detect_s:
                return self._stop_faulted(FaultCode.SLIDE_STALL)
            return []
        self.slide_x = min(1.0, max(0.0, self.slide_x + self._direction * dt / self._travel_s))
        if (self._direction > 0 and self.slide_x >= 1.0) or (
            self._direction < 0 and self.slide_x <= 0.0
        ):
            self.position = SlidePosition.OPEN if self._direction > 0 else SlidePosition.CLOSED
            self._direction = 0
            return [self._event(MsgType.EV_SLIDE, SlideEvent(self.position))]
        if now_s >= self._motion_deadline_s:
            return self._stop_faulted(FaultCode.SLIDE_TIMEOUT)
        return []

    def _stop_faulted(self, code: FaultCode) -> list[Frame]:
        self._direction = 0
        self._jam_this_motion = False
        self.fault = code
        self.position = SlidePosition.STALLED
        return [
            self._event(MsgType.EV_FAULT, FaultEvent(code)),
            self._event(MsgType.EV_SLIDE, SlideEvent(SlidePosition.STALLED)),
        ]

    def _advance_dispense(self, now_s: float, events: list[Frame]) -> None:
        if self._dispensing is None:
            return
        if self.position is not SlidePosition.OPEN:
            # Unreachable through the protocol (every motion aborts first); kept as the last
            # line of the rule that nothing leaves onto a slide that is not fully open.
            events += self._abort_dispense()
            return
        slot, push_done_s, deadline_s = self._dispensing
        bit = 1 << slot
        if now_s >= push_done_s and self.phys_mask & bit and "battery_stuck" not in self._armed:
            self.phys_mask &= ~bit
            if self.on_dispensed is not None:
                self.on_dispensed(slot, now_s)
        if not self.ir_mask & bit and not self.phys_mask & bit:
            self._dispensing = None
            events.append(self._event(MsgType.EV_DISPENSED, DispensedEvent(slot)))
        elif now_s >= deadline_s:
            # The servo ran but the beam still sees a battery: stuck battery or stuck sensor.
            self._dispensing = None
            self.fault = FaultCode.DISPENSE_TIMEOUT
            events.append(self._event(MsgType.EV_FAULT, FaultEvent(self.fault, slot)))

    def _advance_incoming(self, now_s: float) -> None:
        due = [t for t in self._incoming if t <= now_s]
        if not due:
            return
        self._incoming = [t for t in self._incoming if t > now_s]
        for _ in due:
            if self.position is SlidePosition.OPEN and not self.phys_mask & 1:
                self.phys_mask |= 1
            else:
                self.batteries_lost += 1

    def _advance_ir(self, now_s: float, events: list[Frame]) -> None:
        if self.ir_stuck:
            return
        if self.phys_mask != self._ir_candidate:
            self._ir_candidate = self.phys_mask
            self._ir_candidate_since = now_s
        if (
            self._ir_candidate != self.ir_mask
            and now_s - self._ir_candidate_since >= self.timing.ir_debounce_s
        ):
            self.ir_mask = self._ir_candidate
            events.append(self._event(MsgType.EV_IR, IrEvent(self.ir_mask)))

    def _check_host_silence(self, now_s: float, events: list[Frame]) -> None:
        silence_ms = self.limits.host_silence_ms
        if silence_ms == 0 or now_s - self._last_host_s < silence_ms / 1000.0:
            return
        if self.position in (SlidePosition.CLOSED, SlidePosition.CLOSING):
            return
        # Failsafe: the companion computer is gone, fold the slide in rather than fly it open
        # (and stop a dispense it left running).
        events += self._abort_dispense()
        self.fault = FaultCode.HOST_SILENT
        events.append(self._event(MsgType.EV_FAULT, FaultEvent(FaultCode.HOST_SILENT)))
        events += self._begin_motion(-1, self.limits.slide_travel_ms, now_s)

    # --- helpers -------------------------------------------------------------------------

    def status(self, now_s: float) -> Status:
        return Status(
            role=self.role,
            slide=self.position,
            ir_mask=self.ir_mask,
            fault=self.fault,
            busy=self._direction != 0 or self._dispensing is not None,
            boot_id=self.boot_id,
            uptime_ms=int(max(0.0, now_s - self._boot_s) * 1000) & 0xFFFFFFFF,
        )

    def sensors(self) -> Sensors:
        stalled = self._stall_since is not None and self._direction != 0
        current_ma = 1800 if stalled else (350 if self._direction != 0 else 5)
        return Sensors(self.ir_mask, self.slide_x >= 1.0, self.slide_x <= 0.0, current_ma)

    def _event(self, kind: MsgType, body: _EventBody) -> Frame:
        self._event_seq = (self._event_seq + 1) & 0xFF
        return Frame(kind, self._event_seq, body.pack())

    def _boot(self, now_s: float, reason: BootReason, *, home: bool) -> None:
        del reason
        self.boot_id = self._rng.randrange(1, 0x10000)
        self._boot_s = now_s
        self._last_t = now_s
        self._last_host_s = now_s
        self._rebooting_until = None
        self._reset_at_s = None
        self._event_seq = 0
        self._last = {}
        self._dispensing = None
        self._stall_since = None
        self._jam_this_motion = False
        self.limits = DEFAULT_LIMITS
        self.fault = FaultCode.NONE
        jitter = 1.0 + self._rng.uniform(-1.0, 1.0) * self.timing.jitter_frac
        self._travel_s = self.timing.slide_travel_s * jitter
        # The firmware reads the IR beams at boot; after a reset it homes the slide closed.
        if not (home and self.ir_stuck):
            self.ir_mask = self.phys_mask
        self._ir_candidate = self.phys_mask
        self._ir_candidate_since = now_s
        if home and self.slide_x > 0.0:
            self._direction = -1
            self._motion_deadline_s = now_s + self.limits.slide_travel_ms / 1000.0
            self.position = SlidePosition.CLOSING
        else:
            self._direction = 0
            self._motion_deadline_s = now_s
            self.position = SlidePosition.CLOSED if self.slide_x <= 0.0 else SlidePosition.UNKNOWN


def _mask(slots: Iterable[int]) -> int:
    out = 0
    for slot in slots:
        out |= 1 << slot
    return out
