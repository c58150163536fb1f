"""The batteries in the world: each dispensed battery slides (``handoff_physics``) from the EBS's
slide toward the receiver's, and lands there only while the capture envelope holds; else it falls.

``BatteryHandoff`` is stepped with the world (or, with external vehicles, by
``run_handoff_physics`` from their reported poses). It keeps the ledger that every run checks:
the EBS magazine + batteries on the receiver + dropped + still sliding = the magazine at start.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from aerobridge.log import get_logger
from aerobridge.sim import handoff_physics as hp

_log = get_logger("sim.battery")


class BoardLike(Protocol):
    """What the world needs of a sim payload board (``SimPayloadBoard`` satisfies it)."""

    @property
    def slide_open(self) -> bool: ...

    def deliver_battery(self, delay_s: float = 0.0) -> None: ...


class PoseLike(Protocol):
    @property
    def p_ned_m(self) -> Any: ...
    @property
    def roll_deg(self) -> float: ...
    @property
    def pitch_deg(self) -> float: ...
    @property
    def yaw_deg(self) -> float: ...


def as_pose(p: PoseLike) -> hp.Pose:
    return hp.Pose(
        np.asarray(p.p_ned_m, dtype=np.float64),
        float(p.roll_deg),
        float(p.pitch_deg),
        float(p.yaw_deg),
    )


@dataclass
class BatteryLedger:
    """What happened to the batteries, as the world saw it."""

    start: int
    dispensed: int = 0
    arrived: int = 0  # reached the receiver slide's stop (the IR's position)
    dropped: int = 0
    drops: list[dict[str, Any]] = field(default_factory=list)

    @property
    def in_transit(self) -> int:
        return self.dispensed - self.arrived - self.dropped


@dataclass(frozen=True)
class HandoffPhysicsParams:
    geometry: hp.SlideGeometry = field(default_factory=hp.nominal_geometry)
    envelope: hp.CaptureEnvelope = field(default_factory=hp.CaptureEnvelope.derived)
    battery: hp.BatterySpec = field(default_factory=hp.BatterySpec)


class BatteryHandoff:
    """Joins an EBS board and a receiver board through the slide physics."""

    def __init__(
        self,
        ebs_board: BoardLike,
        receiver_board: BoardLike,
        start_batteries: int,
        params: HandoffPhysicsParams | None = None,
        on_event: Callable[[str, dict[str, Any]], None] | None = None,
    ) -> None:
        self.ebs_board = ebs_board
        self.receiver_board = receiver_board
        self.params = params or HandoffPhysicsParams()
        self.ledger = BatteryLedger(start=start_batteries)
        self.on_event = on_event
        self._pending: list[int] = []  # dispensed slots not yet stepped
        self._transits: list[tuple[int, hp.TransitState]] = []
        self.t_s = 0.0
        self.last_error: hp.JunctionError | None = None

    # -- hooks -------------------------------------------------------------------------------

    def on_dispensed(self, slot: int, _board_now_s: float) -> None:
        """The EBS board's servo pushed the battery of ``slot`` out onto its slide."""
        self.ledger.dispensed += 1
        self._pending.append(slot)
        # Both slides' true state at the push: the fault suite's "no dispense onto a closed
        # slide" invariant is judged on this, not on what the apps reported.
        self._note(
            "world.battery.dispensed",
            slot=slot,
            ebs_slide_open=bool(self.ebs_board.slide_open),
            receiver_slide_open=bool(self.receiver_board.slide_open),
        )

    def _note(self, event: str, **fields: Any) -> None:
        _log.info("sim." + event.removeprefix("world."), **fields)
        if self.on_event is not None:
            self.on_event(event, fields)

    # -- stepping ----------------------------------------------------------------------------

    def junction(self, ebs: PoseLike, receiver: PoseLike) -> hp.JunctionError:
        return hp.junction_error(as_pose(ebs), as_pose(receiver), self.params.geometry)

    def step(self, dt_s: float, ebs: PoseLike | None, receiver: PoseLike | None) -> None:
        """Advance every battery on the slides by ``dt_s`` with both vehicles' true poses."""
        self.t_s += dt_s
        for slot in self._pending:
            self._transits.append((slot, hp.TransitState(self.t_s)))
        self._pending.clear()
        if not self._transits:
            return
        if ebs is None or receiver is None:
            # No pose for a vehicle (external vehicle silent): nothing holds the battery.
            for slot, _state in self._transits:
                self._drop(slot, "no_pose", None)
            self._transits.clear()
            return
        pe, pr = as_pose(ebs), as_pose(receiver)
        p = self.params
        keep: list[tuple[int, hp.TransitState]] = []
        for slot, state in self._transits:
            new, event, why, err = hp.step_transit(
                state,
                dt_s,
                pe,
                pr,
                p.geometry,
                p.envelope,
                p.battery,
                self.ebs_board.slide_open,
                self.receiver_board.slide_open,
            )
            self.last_error = err
            if event == "dropped":
                self._drop(slot, why or "envelope", err)
                continue
            if event == "crossing":
                self._note("world.battery.crossing", slot=slot, junction=err.as_dict())
            elif event == "captured":
                self._note("world.battery.captured", slot=slot, junction=err.as_dict())
            elif event == "arrived":
                self.ledger.arrived += 1
                self.receiver_board.deliver_battery(0.0)
                self._note(
                    "world.battery.arrived",
                    slot=slot,
                    slide_s=round(self.t_s - new.t_start_s, 3),
                )
                continue
            keep.append((slot, new))
        self._transits = keep

    def _drop(self, slot: int, why: str, err: hp.JunctionError | None) -> None:
        self.ledger.dropped += 1
        record: dict[str, Any] = {"slot": slot, "reason": why}
        if err is not None:
            record["junction"] = err.as_dict()
        self.ledger.drops.append(record)
        _log.warning("sim.battery.dropped", **record)
        if self.on_event is not None:
            self.on_event("world.battery.dropped", record)


def conservation(
    ledger: BatteryLedger, magazine_now: int, receiver_now: int, lost_at_receiver: int
) -> dict[str, Any]:
    """The run's battery account. ``lost_at_receiver``: batteries that reached the receiver's
    stop but found its slide closed or its bay full (the board model drops those)."""
    dropped = ledger.dropped + lost_at_receiver
    # Arrived at the stop but not yet taken in by the receiver board's next tick: still sliding.
    at_board = max(0, ledger.arrived - receiver_now - lost_at_receiver)
    in_transit = ledger.in_transit + at_board
    total = magazine_now + receiver_now + dropped + in_transit
    return {
        "start": ledger.start,
        "dispensed": ledger.dispensed,
        "received": receiver_now,
        "dropped": dropped,
        "in_transit": in_transit,
        "magazine": magazine_now,
        "conserved": total == ledger.start and ledger.start - magazine_now == ledger.dispensed,
        "drops": list(ledger.drops),
    }


async def run_handoff_physics(
    handoff: BatteryHandoff,
    poses: Callable[[], tuple[PoseLike, PoseLike] | None],
    stop: asyncio.Event,
    rate_hz: float = 100.0,
) -> None:
    """Step ``handoff`` in real time from ``poses()`` (external vehicles: no world to step it)."""
    period = 1.0 / rate_hz
    last = time.monotonic()
    while not stop.is_set():
        await asyncio.sleep(period)
        now = time.monotonic()
        both = poses()
        handoff.step(now - last, *(both if both is not None else (None, None)))
        last = now
