"""Typed outcomes and safe states: every phase ends in exactly one Outcome, every abort in a
named SafeState."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

from aerobridge.flight.errors import (
    CommandRejected,
    CommandTimeout,
    ConnectionLost,
    FlightError,
    OffboardDeactivated,
    StaleTelemetry,
)
from aerobridge.link.messages import AbortReason
from aerobridge.missions.ports import LinkDown, PayloadFault, Reason


class Outcome(str, enum.Enum):
    SUCCESS = "success"
    REJECTED = "rejected"  # a check or a peer said no, a device refused or failed
    INTERRUPTED = "interrupted"  # stop requested, link or vehicle lost, battery low
    TIMEOUT = "timeout"  # a deadline on the injected clock passed (marker not regained, ...)
    DEACTIVATED = "deactivated"  # the autopilot left offboard (failsafe, pilot): stop commanding
    LOST = "lost"  # the marker went out of view: the runner may recover (re-acquire) or abort


class SafeState(str, enum.Enum):
    LANDED = "landed"  # on the ground, disarmed (or never took off)
    RETURNING = "returning"  # backed off, slides closed, return-to-launch commanded
    HOLDING_CLEAR = "holding_clear"  # backed off outside the keep-out, slides closed, holding
    HOLDING = "holding"  # receiver: holding position with its slide closed
    AUTOPILOT = "autopilot"  # we stopped commanding; the autopilot's own failsafe flies


# The abort code a reason given as plain text gets from its outcome: a phase's reason is what the
# EBS tells the receiver when it aborts, and the outcome is the one typed fact every phase gives.
_OUTCOME_ABORT = {
    Outcome.TIMEOUT: AbortReason.TIMEOUT,
    Outcome.DEACTIVATED: AbortReason.AUTOPILOT,
    Outcome.LOST: AbortReason.VISION_LOST,
}


@dataclass(frozen=True)
class PhaseResult:
    outcome: Outcome
    reason: str = ""  # always a ``Reason`` once built: a typed one is kept as given

    def __post_init__(self) -> None:
        if self.reason and not isinstance(self.reason, Reason):
            code = _OUTCOME_ABORT.get(self.outcome, AbortReason.OTHER)
            object.__setattr__(self, "reason", Reason(self.reason, code))

    @property
    def ok(self) -> bool:
        return self.outcome is Outcome.SUCCESS


SUCCESS = PhaseResult(Outcome.SUCCESS)


@dataclass(frozen=True)
class MissionResult:
    completed: bool
    safe_state: SafeState
    reason: str = ""
    phases: list[tuple[str, Outcome]] = field(default_factory=list)


def result_from_error(err: BaseException) -> PhaseResult:
    """The outcome an I/O error means for the phase it interrupted (with its abort code)."""
    if isinstance(err, OffboardDeactivated):
        return _result(Outcome.DEACTIVATED, f"offboard deactivated: {err}", AbortReason.AUTOPILOT)
    if isinstance(err, (ConnectionLost, StaleTelemetry)):
        return _result(Outcome.INTERRUPTED, f"vehicle connection lost: {err}", AbortReason.VEHICLE)
    if isinstance(err, CommandRejected):
        return _result(Outcome.REJECTED, f"vehicle rejected {err}", AbortReason.VEHICLE)
    if isinstance(err, CommandTimeout):
        return _result(Outcome.TIMEOUT, f"vehicle command timed out: {err}", AbortReason.VEHICLE)
    if isinstance(err, FlightError):
        return _result(Outcome.INTERRUPTED, f"vehicle error: {err}", AbortReason.VEHICLE)
    if isinstance(err, PayloadFault):
        return _result(Outcome.REJECTED, f"payload fault: {err}", AbortReason.PAYLOAD_FAULT)
    if isinstance(err, LinkDown):
        return _result(Outcome.INTERRUPTED, f"link lost: {err}", AbortReason.PEER_LOST)
    raise err


def _result(outcome: Outcome, text: str, code: AbortReason) -> PhaseResult:
    return PhaseResult(outcome, Reason(text, code))
