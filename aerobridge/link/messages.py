"""The link's messages as typed, validated models.

Every field has a range; non-finite numbers are refused, so a decoded message that reaches a
mission is always physically plausible. ``COMMAND`` messages are acknowledged and retried by the
session; the others (status stream, ping/pong, ack) are fire-and-forget.
"""

from __future__ import annotations

import enum
from typing import ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field

PROTOCOL_VERSION = 1

RequestId = int  # 1..2**32-1, chosen by the receiver


class Urgency(enum.IntEnum):
    ROUTINE = 0
    LOW = 1
    CRITICAL = 2


class RejectReason(enum.IntEnum):
    BUSY = 1
    NO_BATTERY = 2
    OUT_OF_RANGE = 3
    POSITION_UNCERTAIN = 4
    NOT_IN_FLEET = 5
    OTHER = 255


class AbortReason(enum.IntEnum):
    OPERATOR = 1
    PEER_LOST = 2
    SLIDE_FAULT = 3
    VISION_LOST = 4
    POSITION = 5
    TIMEOUT = 6
    CLOCK_SKEW = 7
    BATTERY_NOT_RECEIVED = 8
    PROTOCOL = 9
    OTHER = 255


class ReceiverMode(enum.IntEnum):
    UNKNOWN = 0
    HOVER = 1
    POSITION_LOCK = 2
    MISSION = 3
    LANDING = 4
    OTHER = 255


class SlideSide(enum.IntEnum):
    EBS = 1
    RECEIVER = 2


class SlidePosition(enum.IntEnum):
    CLOSED = 0
    OPENING = 1
    OPEN = 2
    CLOSING = 3
    FAULT = 4


_Lat = Field(ge=-90.0, le=90.0)
_Lon = Field(ge=-180.0, le=180.0)
_AltAmsl = Field(ge=-500.0, le=10_000.0)
_Heading = Field(ge=0.0, lt=360.0)
_ReqId = Field(ge=1, le=2**32 - 1)
_Speed = Field(ge=-100.0, le=100.0)


class LinkMessage(BaseModel):
    """Base of every message: a protocol version and, per class, a wire kind."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    KIND: ClassVar[int]
    COMMAND: ClassVar[bool] = True

    version: Literal[1] = 1  # == PROTOCOL_VERSION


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


class BatteryRequest(LinkMessage):
    """Receiver -> EBS: I need a battery, here I am."""

    KIND: ClassVar[int] = 10
    request_id: RequestId = _ReqId
    receiver_system_id: int = Field(ge=1, le=255)
    lat_deg: float = _Lat
    lon_deg: float = _Lon
    alt_amsl_m: float = _AltAmsl
    h_acc_m: float = Field(ge=0.0, le=1000.0, description="Horizontal position accuracy (1 sigma)")
    v_acc_m: float = Field(ge=0.0, le=1000.0, description="Vertical position accuracy (1 sigma)")
    heading_deg: float = _Heading
    battery_percent: float = Field(ge=0.0, le=100.0)
    battery_voltage_v: float = Field(ge=0.0, le=100.0)
    urgency: Urgency = Urgency.LOW


class RequestAccept(LinkMessage):
    """EBS -> receiver: verified, coming; hold position."""

    KIND: ClassVar[int] = 11
    request_id: RequestId = _ReqId
    eta_s: float = Field(ge=0.0, le=3600.0)


class RequestReject(LinkMessage):
    KIND: ClassVar[int] = 12
    request_id: RequestId = _ReqId
    reason: RejectReason


class ReceiverStatus(LinkMessage):
    """Receiver -> EBS at 5-10 Hz while a handoff is active (not acknowledged)."""

    KIND: ClassVar[int] = 13
    COMMAND: ClassVar[bool] = False
    request_id: RequestId = _ReqId
    lat_deg: float = _Lat
    lon_deg: float = _Lon
    alt_amsl_m: float = _AltAmsl
    vn_m_s: float = _Speed
    ve_m_s: float = _Speed
    vd_m_s: float = _Speed
    heading_deg: float = _Heading
    mode: ReceiverMode = ReceiverMode.UNKNOWN


class SyncPrepare(LinkMessage):
    """EBS -> receiver, phase 1 of the slide commit: get ready to open."""

    KIND: ClassVar[int] = 20
    request_id: RequestId = _ReqId


class SyncReady(LinkMessage):
    """Receiver -> EBS: ready to open (slide free, position locked)."""

    KIND: ClassVar[int] = 21
    request_id: RequestId = _ReqId


class SyncOpenAt(LinkMessage):
    """EBS -> receiver, phase 2: both open at this UNIX time (EBS clock)."""

    KIND: ClassVar[int] = 22
    request_id: RequestId = _ReqId
    open_at_unix_s: float = Field(ge=1.6e9, le=1e10)


class SlideState(LinkMessage):
    KIND: ClassVar[int] = 23
    request_id: RequestId = _ReqId
    side: SlideSide
    position: SlidePosition


class BatteryReceived(LinkMessage):
    """Receiver -> EBS: the IR sensor confirms a battery on board."""

    KIND: ClassVar[int] = 24
    request_id: RequestId = _ReqId


class Abort(LinkMessage):
    """Either side: stop the handoff, close the slide."""

    KIND: ClassVar[int] = 30
    request_id: RequestId = _ReqId
    reason: AbortReason


class Complete(LinkMessage):
    """EBS -> receiver: transfer done, slides closing, EBS leaving."""

    KIND: ClassVar[int] = 31
    request_id: RequestId = _ReqId


ALL_MESSAGES: tuple[type[LinkMessage], ...] = (
    Ack,
    Ping,
    Pong,
    BatteryRequest,
    RequestAccept,
    RequestReject,
    ReceiverStatus,
    SyncPrepare,
    SyncReady,
    SyncOpenAt,
    SlideState,
    BatteryReceived,
    Abort,
    Complete,
)
