"""What the missions need from the outside world, and nothing more.

- Vehicle: ``aerobridge.flight.api.Vehicle`` as it is, plus ``StatusTextSink`` for the ground
  station (the flight layer's ``send_status_text``).
- Vision: ``PoseSource``, a stream of ``BoardPose`` (None for a processed frame with no board).
- Link: ``MissionLink``, typed conversation messages (below) to and from a peer by system id;
  received messages are polled, so a phase step never blocks on the radio.
- Payload: ``PayloadPort``, the slide, the magazine dispenser, the IR beam.

The message types are this package's own; ``adapters`` maps them to the link layer's wire messages.
Their reasons are the link's enums (``Reason``: text for people, a typed code for the wire).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Protocol, TypeVar, Union

from aerobridge.flight.types import StatusSeverity
from aerobridge.geometry import GeoPoint, HandoffSide
from aerobridge.link.messages import AbortReason, NotReadyReason, RejectReason
from aerobridge.vision.types import BoardPose


class SlideState(str, enum.Enum):
    CLOSED = "closed"
    OPENING = "opening"
    OPEN = "open"
    CLOSING = "closing"
    FAULT = "fault"


class PayloadFault(Exception):
    """The payload board failed an operation (jam, timeout, no battery in the slot)."""


class LinkDown(Exception):
    """The link could not send (transport closed)."""


class VisionUnavailable(Exception):
    """The camera or the localiser stopped delivering frames."""


# --- reasons ----------------------------------------------------------------------------------

ReasonCode = RejectReason | AbortReason | NotReadyReason
_Code = TypeVar("_Code", RejectReason, AbortReason, NotReadyReason)


class Reason(str):
    """A reason's text (logs, results, the operator) that carries its typed code (the wire).

    The missions pass reasons along as text (``PhaseResult.reason``, ``verify_request``'s answer)
    through code that only logs or forwards them; a ``str`` that keeps its code lets the code
    arrive at the link unchanged, so nothing reads the words back. Set it where the decision is
    made. Text built from it (an f-string) is plain text again: it has no code.
    """

    code: ReasonCode

    def __new__(cls, text: str, code: ReasonCode) -> Reason:
        self = super().__new__(cls, text)
        self.code = code
        return self

    def __getnewargs__(self) -> tuple[str, ReasonCode]:  # type: ignore[override]
        # copy/deepcopy/pickle rebuild through __new__, which needs the code too
        return str(self), self.code


def reason_code(reason: str, kind: type[_Code], untyped: _Code) -> _Code:
    """``reason``'s typed code if it carries one of ``kind``; else ``untyped`` (OTHER): a plain
    text is an unknown reason, never one guessed from its words."""
    code = getattr(reason, "code", None)
    return code if isinstance(code, kind) else untyped


# --- the conversation -------------------------------------------------------------------------


@dataclass(frozen=True)
class BatteryRequest:
    """Receiver -> EBS: please bring a battery here."""

    request_id: int
    position: GeoPoint
    yaw_deg: float
    battery_percent: float
    wind_m_s: float
    side: HandoffSide = "back"
    h_acc_m: float = 0.7  # the receiver's GPS accuracy, 1 sigma
    v_acc_m: float = 0.5
    airborne: bool = True  # the receiver is armed and in the air ...
    holding: bool = True  # ... and holding position (the EBS serves nobody else)


@dataclass(frozen=True)
class RequestVerdict:
    """EBS -> receiver: accepted (with an ETA) or rejected with a reason."""

    request_id: int
    accepted: bool
    reason: str = ""  # a ``Reason`` with a ``RejectReason`` where the EBS decided it
    eta_s: float = 0.0

    @property
    def code(self) -> RejectReason | None:
        """Why it was rejected (None when accepted)."""
        return None if self.accepted else reason_code(self.reason, RejectReason, RejectReason.OTHER)


@dataclass(frozen=True)
class ReceiverStatus:
    """Receiver -> EBS, streamed while served."""

    position: GeoPoint
    velocity_ned_m_s: tuple[float, float, float]
    yaw_deg: float
    holding: bool
    slide: SlideState
    ir_blocked: bool
    battery_percent: float
    airborne: bool = True  # armed and in the air


@dataclass(frozen=True)
class EbsStatus:
    """EBS -> receiver heartbeat while serving it: what the EBS is doing."""

    phase: str
    request_id: int


@dataclass(frozen=True)
class HandoffPrepare:
    """Phase one of the commit: are you ready (holding steadily, slide closed, IR clear)?"""

    handoff_id: int


@dataclass(frozen=True)
class HandoffReady:
    handoff_id: int
    ready: bool
    reason: str = ""  # a ``Reason`` with a ``NotReadyReason`` where the receiver decided it

    @property
    def not_ready(self) -> NotReadyReason:
        """Why not ready (NONE when ready)."""
        if self.ready:
            return NotReadyReason.NONE
        return reason_code(self.reason, NotReadyReason, NotReadyReason.OTHER)


@dataclass(frozen=True)
class HandoffCommit:
    """Phase two: both open their slides ``open_in_s`` after this message is sent. Link latency
    (milliseconds) is the error in the agreed time; the slides take about a second to travel."""

    handoff_id: int
    open_in_s: float


@dataclass(frozen=True)
class HandoffReceived:
    """Receiver -> EBS: the IR beam saw the battery arrive."""

    handoff_id: int


@dataclass(frozen=True)
class HandoffAbort:
    handoff_id: int
    reason: str  # a ``Reason`` with an ``AbortReason`` (``PhaseResult`` gives each one)

    @property
    def code(self) -> AbortReason:
        return reason_code(self.reason, AbortReason, AbortReason.OTHER)


@dataclass(frozen=True)
class HandoffDone:
    """EBS -> receiver: slides closed on both sides, the EBS has backed off; you may resume."""

    handoff_id: int


LinkMessage = Union[  # noqa: UP007  (a runtime alias; X | Y of dataclasses is fine too)
    BatteryRequest,
    RequestVerdict,
    ReceiverStatus,
    EbsStatus,
    HandoffPrepare,
    HandoffReady,
    HandoffCommit,
    HandoffReceived,
    HandoffAbort,
    HandoffDone,
]


@dataclass(frozen=True)
class Inbound:
    sender_id: int
    message: LinkMessage
    t_rx_s: float
    authenticated: bool  # the link layer verified the fleet signature


class MissionLink(Protocol):
    async def send(self, peer_id: int, message: LinkMessage) -> None:
        """Send (best effort; the conversation has its own timeouts). Raises LinkDown."""
        ...

    def poll(self) -> list[Inbound]:
        """Everything received since the last poll, oldest first."""
        ...

    def peer_alive(self, peer_id: int) -> bool:
        """Heard from ``peer_id`` within the link's peer-lost time."""
        ...

    def peer_silent_s(self, peer_id: int) -> float | None:
        """Seconds since ``peer_id`` was last heard (None: never)."""
        ...

    def resume(self, peer_id: int, request_id: int) -> None:
        """Take up the conversation with ``peer_id`` about its request ``request_id`` without
        having heard it (a restarted EBS, from its journal): what is sent is bound to it."""
        ...


# --- payload, vision, ground station -----------------------------------------------------------


class PayloadPort(Protocol):
    async def open_slide(self, timeout_s: float) -> None: ...
    async def close_slide(self, timeout_s: float) -> None: ...
    async def dispense(self, slot: int, timeout_s: float) -> None:
        """Release the battery in ``slot`` down the open slide. Raises PayloadFault."""
        ...

    async def slots(self) -> tuple[bool, ...]:
        """Per magazine slot: a charged battery is present (empty tuple on a receiver)."""
        ...

    def slide_state(self) -> SlideState: ...
    def ir_blocked(self) -> bool:
        """The receiver's arrival beam is interrupted (a battery is in the slide)."""
        ...


class PoseSource(Protocol):
    async def start(self) -> None: ...
    async def next(self) -> BoardPose | None:
        """The next processed frame's board pose, or None when no board was found in it."""
        ...

    def usable_frames(self) -> int:
        """Frames processed so far whose image could have shown the board (exposed, with
        contrast): a covered or blinded lens does not count. The search rules out only what
        usable frames saw."""
        ...

    def set_localising(self, on: bool) -> None:
        """Off: frames are read (the camera keeps streaming) but not searched for the board,
        and ``next`` returns None (the EBS in transit: a third of its CPU)."""
        ...

    async def close(self) -> None: ...


class StatusTextSink(Protocol):
    """The ground-station text channel (``MavsdkVehicle.send_status_text``: MAVLink STATUSTEXT)."""

    async def send_status_text(self, text: str, severity: StatusSeverity = ...) -> None: ...
