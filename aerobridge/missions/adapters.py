"""Thin adapters from the real modules to the missions' ports.

- ``SessionLink``: ``MissionLink`` over ``aerobridge.link.session.LinkSession`` (signed MAVLink 2
  TUNNEL frames, acked commands with retries, pings for liveness and clock offset).
- ``PayloadBoard``: ``PayloadPort`` over ``aerobridge.hw.client.PayloadClient``.
- ``LocalisedCamera``: ``PoseSource`` over a camera source (``async start/read/close``) and the
  vision ``BoardLocaliser`` (run in a worker thread so the control loop keeps its rate).
- ``MavsdkVehicle`` implements ``Vehicle`` and ``StatusTextSink`` as it is.

The link's wire messages and the missions' conversation messages differ in small ways, mapped
here: the wire has no wind or handoff side in a request (wind 0, the configured side), no
"not ready" answer (sent as an Abort with reason NOT_READY, read back as a not-ready answer: the
EBS may ask again), the receiver's slide travels as its
own SlideState message (folded into the next status here), and the open time is UNIX time on the
EBS's clock (converted with the offset the session measures by ping).
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Awaitable
from typing import Any, Protocol

from aerobridge.clock import Clock
from aerobridge.geometry import GeoPoint, HandoffSide
from aerobridge.hw.client import PayloadClient
from aerobridge.hw.errors import PayloadError
from aerobridge.hw.protocol import SlidePosition as BoardSlide
from aerobridge.link import messages as wire
from aerobridge.link.errors import LinkError
from aerobridge.link.session import Incoming, LinkSession, SystemWallClock, WallClock
from aerobridge.log import get_logger
from aerobridge.missions.ports import (
    BatteryRequest,
    EbsStatus,
    HandoffAbort,
    HandoffCommit,
    HandoffDone,
    HandoffPrepare,
    HandoffReady,
    HandoffReceived,
    Inbound,
    LinkDown,
    LinkMessage,
    PayloadFault,
    ReceiverStatus,
    RequestVerdict,
    SlideState,
    VisionUnavailable,
)
from aerobridge.vision.errors import VisionError
from aerobridge.vision.types import BoardPose, Frame

# --- link ------------------------------------------------------------------------------------

_REJECT_WORDS: tuple[tuple[str, wire.RejectReason], ...] = (
    ("fleet", wire.RejectReason.NOT_IN_FLEET),
    ("signed", wire.RejectReason.NOT_IN_FLEET),
    ("range", wire.RejectReason.OUT_OF_RANGE),
    ("magazine", wire.RejectReason.NO_BATTERY),
    ("battery", wire.RejectReason.BUSY),
    ("busy", wire.RejectReason.BUSY),
)
_ABORT_WORDS: tuple[tuple[str, wire.AbortReason], ...] = (
    ("stop requested", wire.AbortReason.OPERATOR),
    ("link lost", wire.AbortReason.PEER_LOST),
    ("payload", wire.AbortReason.SLIDE_FAULT),
    ("marker", wire.AbortReason.VISION_LOST),
    ("not ready", wire.AbortReason.POSITION),
    ("timeout", wire.AbortReason.TIMEOUT),
    ("took over", wire.AbortReason.TIMEOUT),
    ("IR", wire.AbortReason.BATTERY_NOT_RECEIVED),
)
_SLIDE_TO_WIRE = {
    SlideState.CLOSED: wire.SlidePosition.CLOSED,
    SlideState.OPENING: wire.SlidePosition.OPENING,
    SlideState.OPEN: wire.SlidePosition.OPEN,
    SlideState.CLOSING: wire.SlidePosition.CLOSING,
    SlideState.FAULT: wire.SlidePosition.FAULT,
}
_SLIDE_FROM_WIRE = {v: k for k, v in _SLIDE_TO_WIRE.items()}


def _pick(text: str, table: tuple[tuple[str, Any], ...], default: Any) -> Any:
    lower = text.lower()
    return next((reason for word, reason in table if word.lower() in lower), default)


class SessionLink:
    """``MissionLink`` over a started ``LinkSession``. Call ``start()`` once, ``close()`` at the
    end; received messages are buffered by a reader task until ``poll()``."""

    def __init__(
        self,
        session: LinkSession,
        clock: Clock,
        peer_lost_s: float,
        side: HandoffSide = "back",
        wall: WallClock | None = None,
    ) -> None:
        self.session = session
        self.clock = clock
        self.peer_lost_s = peer_lost_s
        self.side = side
        self.wall = wall or SystemWallClock()
        self.log: Any = get_logger("missions.link")
        self._inbox: list[Inbound] = []
        self._request_id: dict[int, int] = {}
        self._handoff_id: dict[int, int] = {}
        self._slide: dict[int, SlideState] = {}
        self._sent_slide: dict[int, SlideState] = {}
        self._watched: int | None = None
        self._tasks: set[asyncio.Task[Any]] = set()
        self._reader: asyncio.Task[None] | None = None

    async def start(self) -> None:
        self._reader = asyncio.get_running_loop().create_task(self._read(), name="missions.link")

    async def close(self) -> None:
        tasks = [*self._tasks, *([self._reader] if self._reader else [])]
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task

    def watch(self, peer_id: int) -> None:
        if self._watched != peer_id:
            self._watched = peer_id
            self.session.watch_peer(peer_id)

    async def _read(self) -> None:
        while True:
            try:
                event = await self.session.next_event()
            except LinkError as err:
                self.log.warning("link.reader_ended", error=str(err))
                return
            if isinstance(event, Incoming):
                msg = self._from_wire(event.src_sysid, event.message)
                if msg is not None:
                    self._inbox.append(Inbound(event.src_sysid, msg, self.clock.now(), True))

    def poll(self) -> list[Inbound]:
        items, self._inbox = self._inbox, []
        return items

    def peer_alive(self, peer_id: int) -> bool:
        age = self.session.health(peer_id).age_s
        return age is not None and age <= self.peer_lost_s

    def _command(self, peer_id: int, msg: wire.LinkMessage) -> None:
        async def run() -> None:
            try:
                await self.session.command(msg, peer_id)
            except LinkError as err:
                self.log.warning("link.command_failed", kind=type(msg).__name__, error=str(err))

        task = asyncio.get_running_loop().create_task(run())
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _send(self, peer_id: int, msg: wire.LinkMessage) -> None:
        try:
            await self.session.send(msg, peer_id)
        except LinkError as err:
            raise LinkDown(str(err)) from err

    async def send(self, peer_id: int, message: LinkMessage) -> None:
        self.watch(peer_id)
        rid = self._request_id.get(peer_id, 1)
        m = message
        if isinstance(m, BatteryRequest):
            self._request_id[peer_id] = m.request_id
            self._command(
                peer_id,
                wire.BatteryRequest(
                    request_id=m.request_id,
                    receiver_system_id=self.session.system_id,
                    lat_deg=m.position.lat_deg,
                    lon_deg=m.position.lon_deg,
                    alt_amsl_m=m.position.alt_amsl_m,
                    h_acc_m=m.h_acc_m,
                    v_acc_m=m.v_acc_m,
                    heading_deg=m.yaw_deg % 360.0,
                    battery_percent=m.battery_percent,
                    battery_voltage_v=0.0,
                ),
            )
        elif isinstance(m, RequestVerdict):
            if m.accepted:
                self._command(
                    peer_id, wire.RequestAccept(request_id=m.request_id, eta_s=min(m.eta_s, 3600.0))
                )
            else:
                reason = _pick(m.reason, _REJECT_WORDS, wire.RejectReason.OTHER)
                self._command(peer_id, wire.RequestReject(request_id=m.request_id, reason=reason))
        elif isinstance(m, ReceiverStatus):
            await self._send(
                peer_id,
                wire.ReceiverStatus(
                    request_id=rid,
                    lat_deg=m.position.lat_deg,
                    lon_deg=m.position.lon_deg,
                    alt_amsl_m=m.position.alt_amsl_m,
                    vn_m_s=m.velocity_ned_m_s[0],
                    ve_m_s=m.velocity_ned_m_s[1],
                    vd_m_s=m.velocity_ned_m_s[2],
                    heading_deg=m.yaw_deg % 360.0,
                    mode=(
                        wire.ReceiverMode.POSITION_LOCK
                        if m.holding
                        else wire.ReceiverMode.HOVER
                        if m.airborne
                        else wire.ReceiverMode.LANDING
                    ),
                ),
            )
            if self._sent_slide.get(peer_id) is not m.slide:
                self._sent_slide[peer_id] = m.slide
                self._command(
                    peer_id,
                    wire.SlideState(
                        request_id=rid,
                        side=wire.SlideSide.RECEIVER,
                        position=_SLIDE_TO_WIRE[m.slide],
                    ),
                )
        elif isinstance(m, EbsStatus):
            pass  # liveness comes from the session's pings to the watched peer
        elif isinstance(m, HandoffPrepare):
            self._handoff_id[peer_id] = m.handoff_id
            self._command(peer_id, wire.SyncPrepare(request_id=rid))
        elif isinstance(m, HandoffReady):
            if m.ready:
                self._command(peer_id, wire.SyncReady(request_id=rid))
            else:
                self._command(
                    peer_id, wire.Abort(request_id=rid, reason=wire.AbortReason.NOT_READY)
                )
        elif isinstance(m, HandoffCommit):
            open_at = self.wall.unix_s() + m.open_in_s
            self._command(peer_id, wire.SyncOpenAt(request_id=rid, open_at_unix_s=open_at))
        elif isinstance(m, HandoffReceived):
            self._command(peer_id, wire.BatteryReceived(request_id=rid))
        elif isinstance(m, HandoffAbort):
            reason = _pick(m.reason, _ABORT_WORDS, wire.AbortReason.OTHER)
            self._command(peer_id, wire.Abort(request_id=rid, reason=reason))
        elif isinstance(m, HandoffDone):
            self._command(peer_id, wire.Complete(request_id=rid))

    def _from_wire(self, peer_id: int, m: wire.LinkMessage) -> LinkMessage | None:
        hid = self._handoff_id.get(peer_id, self._request_id.get(peer_id, 1))
        if isinstance(m, wire.BatteryRequest):
            self._request_id[peer_id] = m.request_id
            return BatteryRequest(
                m.request_id,
                GeoPoint(m.lat_deg, m.lon_deg, m.alt_amsl_m),
                m.heading_deg,
                m.battery_percent,
                0.0,  # the wire carries no wind estimate
                self.side,
                m.h_acc_m,
                m.v_acc_m,
            )
        if isinstance(m, wire.RequestAccept):
            return RequestVerdict(m.request_id, True, "", m.eta_s)
        if isinstance(m, wire.RequestReject):
            return RequestVerdict(m.request_id, False, m.reason.name.lower())
        if isinstance(m, wire.SlideState):
            self._slide[peer_id] = _SLIDE_FROM_WIRE[m.position]
            return None
        if isinstance(m, wire.ReceiverStatus):
            return ReceiverStatus(
                GeoPoint(m.lat_deg, m.lon_deg, m.alt_amsl_m),
                (m.vn_m_s, m.ve_m_s, m.vd_m_s),
                m.heading_deg,
                m.mode is wire.ReceiverMode.POSITION_LOCK,
                self._slide.get(peer_id, SlideState.CLOSED),
                False,
                0.0,
                m.mode
                in (
                    wire.ReceiverMode.HOVER,
                    wire.ReceiverMode.POSITION_LOCK,
                    wire.ReceiverMode.MISSION,
                ),
            )
        if isinstance(m, wire.SyncPrepare):
            self._handoff_id[peer_id] = m.request_id
            return HandoffPrepare(m.request_id)
        if isinstance(m, wire.SyncReady):
            return HandoffReady(hid, True)
        if isinstance(m, wire.SyncOpenAt):
            offset = self.session.health(peer_id).clock_offset_s or 0.0
            open_in = m.open_at_unix_s - (self.wall.unix_s() + offset)
            return HandoffCommit(hid, max(0.0, open_in))
        if isinstance(m, wire.BatteryReceived):
            return HandoffReceived(hid)
        if isinstance(m, wire.Abort):
            if m.reason is wire.AbortReason.NOT_READY:
                return HandoffReady(hid, False, "not ready")
            return HandoffAbort(hid, m.reason.name.lower().replace("_", " "))
        if isinstance(m, wire.Complete):
            return HandoffDone(hid)
        return None


# --- payload ---------------------------------------------------------------------------------

_BOARD_SLIDE = {
    BoardSlide.CLOSED: SlideState.CLOSED,
    BoardSlide.OPENING: SlideState.OPENING,
    BoardSlide.OPEN: SlideState.OPEN,
    BoardSlide.CLOSING: SlideState.CLOSING,
    BoardSlide.STALLED: SlideState.FAULT,
    BoardSlide.UNKNOWN: SlideState.FAULT,  # not known closed is not closed
}


class PayloadBoard:
    """``PayloadPort`` over a connected ``PayloadClient``; its errors become ``PayloadFault``."""

    def __init__(self, client: PayloadClient) -> None:
        self.client = client

    async def _guard(self, what: str, op: Awaitable[None]) -> None:
        try:
            await op
        except PayloadError as err:
            raise PayloadFault(f"{what}: {err}") from err

    async def open_slide(self, timeout_s: float) -> None:
        await self._guard("open_slide", self.client.open_slide(timeout_s))

    async def close_slide(self, timeout_s: float) -> None:
        await self._guard("close_slide", self.client.close_slide(timeout_s))

    async def dispense(self, slot: int, timeout_s: float) -> None:
        await self._guard("dispense", self.client.dispense(slot, timeout_s))

    async def slots(self) -> tuple[bool, ...]:
        return self.client.slots()

    def slide_state(self) -> SlideState:
        return _BOARD_SLIDE[self.client.slide]

    def ir_blocked(self) -> bool:
        return self.client.ir_battery_present


# --- vision ----------------------------------------------------------------------------------


class FrameSource(Protocol):
    async def start(self) -> None: ...
    async def read(self) -> Frame: ...
    async def close(self) -> None: ...


class Localiser(Protocol):
    def process(self, frame: Frame) -> BoardPose | None: ...


# A frame whose grey levels spread less than this (standard deviation, 8-bit) shows nothing:
# a covered lens, a blinding sun, a black frame from a failing driver.
MIN_FRAME_CONTRAST = 6.0


def frame_usable(image: Any) -> bool:
    """Cheap (a 1/8 subsample) check that an image could show a board at all."""
    sub = image[::8, ::8]
    return bool(sub.size > 0 and float(sub.std()) >= MIN_FRAME_CONTRAST)


class LocalisedCamera:
    """``PoseSource``: frames from ``source`` through ``localiser``."""

    def __init__(self, source: FrameSource, localiser: Localiser) -> None:
        self.source = source
        self.localiser = localiser
        self._usable = 0
        self.localising = True

    def usable_frames(self) -> int:
        return self._usable

    def set_localising(self, on: bool) -> None:
        self.localising = on

    async def start(self) -> None:
        try:
            await self.source.start()
        except VisionError as err:
            raise VisionUnavailable(f"camera: {err}") from err

    async def next(self) -> BoardPose | None:
        try:
            frame = await self.source.read()
            if not self.localising:
                return None
            if frame_usable(frame.image):
                self._usable += 1
            return await asyncio.to_thread(self.localiser.process, frame)
        except VisionError as err:
            raise VisionUnavailable(f"vision: {err}") from err

    async def close(self) -> None:
        with contextlib.suppress(VisionError):
            await self.source.close()
