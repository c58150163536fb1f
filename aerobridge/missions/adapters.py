"""Thin adapters from the real modules to the missions' ports.

- ``SessionLink``: ``MissionLink`` over ``aerobridge.link.session.LinkSession`` (signed MAVLink 2
  TUNNEL frames, acked commands with retries, pings for liveness and clock offset).
- ``PayloadBoard``: ``PayloadPort`` over ``aerobridge.hw.client.PayloadClient``.
- ``LocalisedCamera``: ``PoseSource`` over a camera source (``async start/read/close``) and the
  vision ``BoardLocaliser`` (run in a worker thread so the control loop keeps its rate).
- ``MavsdkVehicle`` implements ``Vehicle`` and ``StatusTextSink`` as it is.

The link's wire messages and the missions' conversation messages differ in small ways, mapped
here: reasons are the link's enums on both sides (``ports.Reason`` carries the code the mission
decided; nothing reads words back), a not-ready answer is ``HandoffReady(ready=False,
not_ready)``, the receiver's slide also travels as its own SlideState message (folded into its
status on the EBS), and the open time is UNIX time on the EBS's clock (converted with the offset
the session measures by ping, refused here when past or too far ahead, as the receiver's protocol
object does). Conversation messages count only for the request id bound to their sender.

(Over our usual 400 lines with ``SessionLink``: it is transitional, deleted when the missions
call ``link.endpoint.LinkEndpoint`` directly - docs/link.md, "For the missions".)
"""

from __future__ import annotations

import asyncio
import contextlib
import enum
from collections import Counter
from collections.abc import Awaitable
from typing import Any, Protocol

from aerobridge.clock import Clock
from aerobridge.config.link import LinkConfig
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
    Reason,
    ReceiverStatus,
    RequestVerdict,
    SlideState,
    VisionUnavailable,
)
from aerobridge.tasks import cancel_and_wait
from aerobridge.vision.errors import VisionError
from aerobridge.vision.types import BoardPose, Frame

# --- link ------------------------------------------------------------------------------------

_SLIDE_TO_WIRE = {
    SlideState.CLOSED: wire.SlidePosition.CLOSED,
    SlideState.OPENING: wire.SlidePosition.OPENING,
    SlideState.OPEN: wire.SlidePosition.OPEN,
    SlideState.CLOSING: wire.SlidePosition.CLOSING,
    SlideState.FAULT: wire.SlidePosition.FAULT,
}
_SLIDE_FROM_WIRE = {v: k for k, v in _SLIDE_TO_WIRE.items()}


def _text(code: enum.Enum) -> str:
    """A received code's text for the mission's logs (``EBS_BATTERY_LOW``: "ebs battery low")."""
    return code.name.lower().replace("_", " ")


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
        link_cfg: LinkConfig | None = None,
    ) -> None:
        self.session = session
        self.clock = clock
        self.peer_lost_s = peer_lost_s
        self.side = side
        self.wall = wall or SystemWallClock()
        self.cfg = link_cfg or LinkConfig()  # the open-time bounds
        self.log: Any = get_logger("missions.link")
        self.ignored: Counter[str] = Counter()
        self._inbox: list[Inbound] = []
        self._request_id: dict[int, int] = {}  # per peer: the request id of its conversation
        self._served: set[int] = set()  # peers whose request we received (we are their EBS)
        self._handoff_id: dict[int, int] = {}
        self._slide: dict[int, SlideState] = {}
        self._sent_slide: dict[int, SlideState] = {}
        self._watched: int | None = None
        self._tasks: set[asyncio.Task[Any]] = set()
        self._reader: asyncio.Task[None] | None = None

    async def start(self) -> None:
        self._reader = asyncio.get_running_loop().create_task(self._read(), name="missions.link")

    async def close(self) -> None:
        await cancel_and_wait([*self._tasks, *([self._reader] if self._reader else [])])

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

    def resume(self, peer_id: int, request_id: int) -> None:
        self.watch(peer_id)
        self._request_id[peer_id] = request_id

    def peer_alive(self, peer_id: int) -> bool:
        age = self.peer_silent_s(peer_id)
        return age is not None and age <= self.peer_lost_s

    def peer_silent_s(self, peer_id: int) -> float | None:
        return self.session.health(peer_id).age_s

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
            self._command(peer_id, self._request_to_wire(m))
        elif isinstance(m, RequestVerdict):
            if m.accepted:
                self._command(
                    peer_id, wire.RequestAccept(request_id=m.request_id, eta_s=min(m.eta_s, 3600.0))
                )
            else:
                reason = m.code or wire.RejectReason.OTHER
                self._command(peer_id, wire.RequestReject(request_id=m.request_id, reason=reason))
        elif isinstance(m, ReceiverStatus):
            await self._send(peer_id, _status_to_wire(rid, m))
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
            self._command(peer_id, wire.HandoffPrepare(request_id=rid))
        elif isinstance(m, HandoffReady):
            self._command(
                peer_id,
                wire.HandoffReady(request_id=rid, ready=m.ready, not_ready=m.not_ready),
            )
        elif isinstance(m, HandoffCommit):
            open_at = self.wall.unix_s() + m.open_in_s
            self._command(peer_id, wire.HandoffCommit(request_id=rid, open_at_unix_s=open_at))
        elif isinstance(m, HandoffReceived):
            self._command(peer_id, wire.HandoffReceived(request_id=rid))
        elif isinstance(m, HandoffAbort):
            self._command(peer_id, wire.HandoffAbort(request_id=rid, reason=m.code))
        elif isinstance(m, HandoffDone):
            self._command(peer_id, wire.HandoffDone(request_id=rid))

    def _request_to_wire(self, m: BatteryRequest) -> wire.BatteryRequest:
        return wire.BatteryRequest(
            request_id=m.request_id,
            receiver_system_id=self.session.system_id,
            lat_deg=m.position.lat_deg,
            lon_deg=m.position.lon_deg,
            alt_amsl_m=m.position.alt_amsl_m,
            h_acc_m=m.h_acc_m,
            v_acc_m=m.v_acc_m,
            heading_deg=m.yaw_deg % 360.0,
            battery_percent=m.battery_percent,
            battery_voltage_v=0.0,  # the mission's request has no voltage
            wind_m_s=min(m.wind_m_s, 50.0),
            side=m.side,
        )

    def _bound(self, peer_id: int, m: wire.LinkMessage) -> bool:
        """Is ``m`` part of the conversation with ``peer_id``? A request (re)binds it; any
        other conversation message must carry the bound request id (a status may come first)."""
        if not isinstance(m, wire.ConversationMessage) or isinstance(m, wire.BatteryRequest):
            return True
        bound = self._request_id.get(peer_id)
        if bound is None:
            return isinstance(m, wire.ReceiverStatus)
        return m.request_id == bound

    def _from_wire(self, peer_id: int, m: wire.LinkMessage) -> LinkMessage | None:
        if not self._bound(peer_id, m):
            self.ignored["other_request"] += 1
            return None
        hid = self._handoff_id.get(peer_id, self._request_id.get(peer_id, 1))
        if isinstance(m, wire.BatteryRequest):
            self._request_id[peer_id] = m.request_id
            self._served.add(peer_id)
            return BatteryRequest(
                m.request_id,
                GeoPoint(m.lat_deg, m.lon_deg, m.alt_amsl_m),
                m.heading_deg,
                m.battery_percent,
                m.wind_m_s,
                m.side,
                m.h_acc_m,
                m.v_acc_m,
            )
        if isinstance(m, wire.RequestAccept):
            return RequestVerdict(m.request_id, True, "", m.eta_s)
        if isinstance(m, wire.RequestReject):
            return RequestVerdict(m.request_id, False, Reason(_text(m.reason), m.reason))
        if isinstance(m, wire.SlideState):
            # Only a receiver we serve reports a slide we use, and only its own.
            if peer_id in self._served and m.side is wire.SlideSide.RECEIVER:
                self._slide[peer_id] = _SLIDE_FROM_WIRE.get(m.position, SlideState.FAULT)
            else:
                self.ignored["wrong_side"] += 1
            return None
        if isinstance(m, wire.ReceiverStatus):
            slide = _SLIDE_FROM_WIRE.get(m.slide, SlideState.CLOSED)
            return _status_from_wire(m, self._slide.get(peer_id, slide))
        if isinstance(m, wire.HandoffPrepare):
            self._handoff_id[peer_id] = m.request_id
            return HandoffPrepare(m.request_id)
        if isinstance(m, wire.HandoffReady):
            if m.ready:
                return HandoffReady(hid, True)
            return HandoffReady(hid, False, Reason(_text(m.not_ready), m.not_ready))
        if isinstance(m, wire.HandoffCommit):
            return self._commit_from_wire(peer_id, m, hid)
        if isinstance(m, wire.HandoffReceived):
            return HandoffReceived(hid)
        if isinstance(m, wire.HandoffAbort):
            return HandoffAbort(hid, Reason(_text(m.reason), m.reason))
        if isinstance(m, wire.HandoffDone):
            return HandoffDone(hid)
        return None

    def _commit_from_wire(
        self, peer_id: int, m: wire.HandoffCommit, hid: int
    ) -> HandoffCommit | HandoffAbort:
        """The open time on our clock, or (past by more than the allowed skew, or further ahead
        than ``max_open_ahead_s``) an abort: an open time 30 s past must not mean "open now"."""
        offset = self.session.health(peer_id).clock_offset_s or 0.0
        open_in = m.open_at_unix_s - (self.wall.unix_s() + offset)
        if -self.cfg.max_clock_skew_s <= open_in <= self.cfg.max_open_ahead_s:
            return HandoffCommit(hid, max(0.0, open_in))
        code = wire.AbortReason.OPEN_TIME_INVALID
        self.log.warning("link.commit_refused", sysid=peer_id, open_in_s=round(open_in, 3))
        self._command(peer_id, wire.HandoffAbort(request_id=m.request_id, reason=code))
        return HandoffAbort(hid, Reason(f"open time invalid ({open_in:+.1f} s)", code))


def _status_to_wire(rid: int, m: ReceiverStatus) -> wire.ReceiverStatus:
    return wire.ReceiverStatus(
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
        battery_percent=m.battery_percent,
        slide=_SLIDE_TO_WIRE[m.slide],
        ir_blocked=m.ir_blocked,
    )


def _status_from_wire(m: wire.ReceiverStatus, slide: SlideState) -> ReceiverStatus:
    return ReceiverStatus(
        GeoPoint(m.lat_deg, m.lon_deg, m.alt_amsl_m),
        (m.vn_m_s, m.ve_m_s, m.vd_m_s),
        m.heading_deg,
        m.mode is wire.ReceiverMode.POSITION_LOCK,
        slide,
        m.ir_blocked,
        m.battery_percent,
        m.mode
        in (wire.ReceiverMode.HOVER, wire.ReceiverMode.POSITION_LOCK, wire.ReceiverMode.MISSION),
    )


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
