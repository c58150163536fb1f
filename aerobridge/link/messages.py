"""The link's messages: the one vocabulary of the handoff conversation, as typed, validated models.

Every field has a range; non-finite numbers are refused, so a decoded message that reaches a
mission is always physically plausible. ``COMMAND`` messages are acknowledged and retried by the
session; the others (status streams, ping/pong, ack) are fire-and-forget. Every conversation
message carries the receiver's random ``request_id``; the session adds its sender's system id.

Everything one side decides on travels on the wire: the request carries the receiver's GPS
accuracy, battery, wind estimate and handoff side; the receiver's status its velocity (NED), yaw
rate, GPS accuracy, battery, slide and IR beam; the EBS's status its activity, slide and battery.
Reasons are enums, never text.
"""

from __future__ import annotations

import enum
from typing import ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from aerobridge.geometry import HandoffSide

PROTOCOL_VERSION = 2

RequestId = int  # 1..2**32-1, random per request, chosen by the receiver

# The wire order of geometry.HandoffSide (a u8 index).
HANDOFF_SIDES: tuple[HandoffSide, ...] = ("back", "front", "left", "right")


class Urgency(enum.IntEnum):
    ROUTINE = 0
    LOW = 1
    CRITICAL = 2


class RejectReason(enum.IntEnum):
    BUSY = 1  # serving (or promised to) another receiver
    NO_BATTERY = 2  # no charged battery left in the magazine (or the sortie's budget)
    OUT_OF_RANGE = 3
    POSITION_UNCERTAIN = 4  # the request's GPS accuracy is too poor to plan on
    NOT_IN_FLEET = 5
    SENDER_MISMATCH = 6  # receiver_system_id is not the sender's system id
    EBS_BATTERY_LOW = 7  # the EBS could not fly there, hand over and get home
    WIND_TOO_STRONG = 8
    EBS_NOT_READY = 9  # no position yet, or no decision within the verify time
    OTHER = 255


class AbortReason(enum.IntEnum):
    OPERATOR = 1  # stop requested (signal, operator)
    PEER_LOST = 2
    SLIDE_FAULT = 3
    VISION_LOST = 4  # the EBS lost the receiver's marker
    POSITION = 5  # not in position / not holding steadily
    TIMEOUT = 6
    CLOCK_SKEW = 7  # clocks too far apart to agree on an open time
    BATTERY_NOT_RECEIVED = 8  # slides open, no battery seen by the IR beam in time
    PROTOCOL = 9  # a message out of order or inconsistent
    OPEN_TIME_INVALID = 10  # the agreed open time is already past or too far ahead
    PAYLOAD_FAULT = 11  # dispenser jam, magazine fault
    AUTOPILOT = 12  # the autopilot left offboard (failsafe, pilot took over)
    SAFETY = 13  # the safety envelope (keep-out, lock lost) ended the handoff
    NOT_READY = 14  # the receiver answered not ready
    VEHICLE = 15  # the sender's own vehicle failed: a command refused or timed out, link lost
    OTHER = 255


class NotReadyReason(enum.IntEnum):
    NONE = 0  # ready
    NOT_STEADY = 1
    SLIDE_NOT_CLOSED = 2
    IR_BLOCKED = 3
    NO_TELEMETRY = 4
    OTHER = 255


class ReceiverMode(enum.IntEnum):
    UNKNOWN = 0
    HOVER = 1
    POSITION_LOCK = 2  # holding steadily: ready to be served
    MISSION = 3
    LANDING = 4
    OTHER = 255


class EbsActivity(enum.IntEnum):
    """What the EBS is doing for this request (its mission's phases)."""

    QUEUED = 0
    TAKEOFF = 1
    TRANSIT = 2
    DESCEND = 3
    ACQUIRE = 4
    LOCK = 5
    HANDOFF = 6
    BACK_OFF = 7
    RETURN = 8
    OTHER = 255


class SlideSide(enum.IntEnum):
    EBS = 1
    RECEIVER = 2


class SlidePosition(enum.IntEnum):
    CLOSED = 0
    OPENING = 1
    OPEN = 2
    CLOSING = 3
    FAULT = 4  # stalled, timed out: not known closed is not closed
    UNKNOWN = 5


_Lat = Field(ge=-90.0, le=90.0)
_Lon = Field(ge=-180.0, le=180.0)
_AltAmsl = Field(ge=-500.0, le=10_000.0)
_Heading = Field(ge=0.0, lt=360.0)
_ReqId = Field(ge=1, le=2**32 - 1)
_Speed = Field(ge=-100.0, le=100.0)
_Accuracy = Field(ge=0.0, le=1000.0)
_Percent = Field(ge=0.0, le=100.0)


class LinkMessage(BaseModel):
    """Base of every message: a protocol version and, per class, a wire kind."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    KIND: ClassVar[int]
    COMMAND: ClassVar[bool] = True

    version: Literal[2] = 2  # == PROTOCOL_VERSION


class Ack(LinkMessage):
    """Session-level acknowledgement of a command's message id."""

    KIND: ClassVar[int] = 0
    COMMAND: ClassVar[bool] = False
    acked_msg_id: int = Field(ge=0, le=2**32 - 1)


class Ping(LinkMessage):
    KIND: ClassVar[int] = 1
    COMMAND: ClassVar[bool] = False
    t_wall_s: float = Field(ge=0.0, le=1e10, description="Sender's UNIX time")


class Pong(LinkMessage):
    KIND: ClassVar[int] = 2
    COMMAND: ClassVar[bool] = False
    ping_t_wall_s: float = Field(ge=0.0, le=1e10, description="The ping's t_wall_s, echoed")
    t_wall_s: float = Field(ge=0.0, le=1e10, description="Responder's UNIX time")


class ConversationMessage(LinkMessage):
    """A message of one handoff conversation: bound to the receiver's random request id."""

    request_id: RequestId = _ReqId


class BatteryRequest(ConversationMessage):
    """Receiver -> EBS: I need a battery, here I am."""

    KIND: ClassVar[int] = 10
    receiver_system_id: int = Field(ge=1, le=255, description="Must be the sender's system id")
    lat_deg: float = _Lat
    lon_deg: float = _Lon
    alt_amsl_m: float = _AltAmsl
    h_acc_m: float = Field(ge=0.0, le=1000.0, description="Horizontal position accuracy (1 sigma)")
    v_acc_m: float = Field(ge=0.0, le=1000.0, description="Vertical position accuracy (1 sigma)")
    heading_deg: float = _Heading
    battery_percent: float = _Percent
    battery_voltage_v: float = Field(ge=0.0, le=100.0)
    urgency: Urgency = Urgency.LOW
    # TRANSITIONAL defaults (wind, side): only for missions/adapters.py, which builds this
    # message without them until the missions speak this vocabulary; the protocol objects
    # (receiver_protocol.RequestInfo) always set both.
    wind_m_s: float = Field(0.0, ge=0.0, le=50.0, description="Receiver's wind estimate")
    side: HandoffSide = Field("back", description="Which side of the receiver to serve")


class RequestAccept(ConversationMessage):
    """EBS -> receiver: verified, coming; hold position."""

    KIND: ClassVar[int] = 11
    eta_s: float = Field(ge=0.0, le=3600.0)


class RequestReject(ConversationMessage):
    KIND: ClassVar[int] = 12
    reason: RejectReason


class ReceiverStatus(ConversationMessage):
    """Receiver -> EBS while a request is accepted, 5-20 Hz (not acknowledged): its velocity
    feeds the EBS's lock law, a moving receiver is followed."""

    KIND: ClassVar[int] = 13
    COMMAND: ClassVar[bool] = False
    lat_deg: float = _Lat
    lon_deg: float = _Lon
    alt_amsl_m: float = _AltAmsl
    vn_m_s: float = _Speed
    ve_m_s: float = _Speed
    vd_m_s: float = _Speed
    heading_deg: float = _Heading
    mode: ReceiverMode = ReceiverMode.UNKNOWN
    # TRANSITIONAL defaults (below): only for missions/adapters.py; receiver_protocol's
    # StatusSample sets every one.
    h_acc_m: float = Field(0.0, ge=0.0, le=1000.0)
    v_acc_m: float = Field(0.0, ge=0.0, le=1000.0)
    yaw_rate_deg_s: float = Field(0.0, ge=-720.0, le=720.0)
    battery_percent: float = Field(0.0, ge=0.0, le=100.0)
    slide: SlidePosition = SlidePosition.UNKNOWN
    ir_blocked: bool = False


class EbsStatus(ConversationMessage):
    """EBS -> receiver while serving it, 1-2 Hz (not acknowledged)."""

    KIND: ClassVar[int] = 14
    COMMAND: ClassVar[bool] = False
    activity: EbsActivity
    slide: SlidePosition
    battery_percent: float = _Percent
    eta_s: float = Field(ge=0.0, le=3600.0, description="Until the handoff pose (0: there)")


class HandoffPrepare(ConversationMessage):
    """EBS -> receiver, phase 1 of the slide commit: are you ready to open?"""

    KIND: ClassVar[int] = 20


class HandoffReady(ConversationMessage):
    """Receiver -> EBS: ready to open (holding steadily, slide closed, IR clear), or why not."""

    KIND: ClassVar[int] = 21
    ready: bool = True
    not_ready: NotReadyReason = NotReadyReason.NONE

    @model_validator(mode="after")
    def _consistent(self) -> HandoffReady:
        if self.ready != (self.not_ready is NotReadyReason.NONE):
            raise ValueError("ready is true exactly when not_ready is NONE")
        return self


class HandoffCommit(ConversationMessage):
    """EBS -> receiver, phase 2: both open their slides at this UNIX time (the EBS's clock)."""

    KIND: ClassVar[int] = 22
    open_at_unix_s: float = Field(ge=1.6e9, le=1e10)


class SlideState(ConversationMessage):
    """Either side: my slide's position (``side`` must be the sender's own)."""

    KIND: ClassVar[int] = 23
    side: SlideSide
    position: SlidePosition


class HandoffReceived(ConversationMessage):
    """Receiver -> EBS: the IR beam confirms a battery on board."""

    KIND: ClassVar[int] = 24


class HandoffAbort(ConversationMessage):
    """Either side: stop the handoff, close the slide."""

    KIND: ClassVar[int] = 30
    reason: AbortReason


class HandoffDone(ConversationMessage):
    """EBS -> receiver: transfer done, slides closing, EBS leaving; you may resume."""

    KIND: ClassVar[int] = 31


ALL_MESSAGES: tuple[type[LinkMessage], ...] = (
    Ack,
    Ping,
    Pong,
    BatteryRequest,
    RequestAccept,
    RequestReject,
    ReceiverStatus,
    EbsStatus,
    HandoffPrepare,
    HandoffReady,
    HandoffCommit,
    SlideState,
    HandoffReceived,
    HandoffAbort,
    HandoffDone,
)
